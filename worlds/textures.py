"""Procedural surface textures: what makes "wood", "marble" or "glass" visible in a rendered image.

Every material word the generator may say (`catalog.MATERIALS`) gets a tileable pattern, generated with
numpy from a seed at build time (nothing is downloaded or shipped), tinted by the entity's colour name so that
colour stays the dominant cue, and turned into a SAPIEN `RenderMaterial` (base-colour texture plus roughness,
metallic and specular). ManiSkill's sensor cameras use SAPIEN's "minimal" shader pack: one forward pass that
samples base colour, roughness, metallic, normal and emission textures and lights them with the directional
lights, the ambient light and the environment map; it has no transparent pass and no refraction, so glass is
rendered as a pale, bright, glossy tint with streaks (see `glass` below and worlds/README.md).

Scale: one texture tile covers `TILE_METRES[material]` metres of surface (meshes get metric UVs from
`worlds.visuals`), chosen so that the pattern is coarse enough to survive a 256 px head camera two metres away
(a pixel there covers about 1 cm): wood rings a few centimetres apart, marble veins across a table top,
fabric checks of about 2 cm, printed lines about 1 cm apart on paper.

Cost: a tile is `SIZE` pixels square; generating one (material, colour) pair takes a few milliseconds and is
done once per process (`functools.cache`); arrays go to the renderer directly (no file is written).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from plugins.files import cache_root
from worlds import catalog

SIZE = 256
TEXTURE_SEED = 0  # the project's textures; tests pass others to check determinism

# Metres of surface one tile covers (objects use half of it, see `visuals.OBJECT_TILE_FACTOR`).
TILE_METRES: dict[str, float] = {
    "wood": 0.5, "metal": 0.6, "plastic": 0.5, "fabric": 0.24, "ceramic": 0.5, "glass": 0.4,
    "marble": 0.9, "leather": 0.35, "paper": 0.2, "plaster": 1.0,
}
WALL_FINISH = "plaster"  # painted walls: a texture of its own, not a material the generator names

# Base-colour alpha: glass lets what was drawn behind it show through (blended in the single forward pass;
# the composite then mixes the pixel with the black background by its alpha, so glass also darkens a little).
ALPHA: dict[str, float] = {"glass": 0.55}


def is_translucent(material: str) -> bool:
    return ALPHA.get(material, 1.0) < 1.0


@dataclass(frozen=True)
class Finish:
    """How a material's surface reflects: the shader's roughness, metallic and specular (Fresnel at normal
    incidence, times 0.08 in the shader), and emission as a fraction of the base colour (glass glows a
    little so that it reads as bright and thin rather than as painted)."""

    roughness: float
    metallic: float
    specular: float
    emission: float = 0.0


FINISHES: dict[str, Finish] = {
    "wood": Finish(0.55, 0.0, 0.35),
    "metal": Finish(0.22, 0.85, 0.5),
    "plastic": Finish(0.55, 0.0, 0.3),
    "fabric": Finish(1.0, 0.0, 0.0),
    "ceramic": Finish(0.08, 0.0, 1.0),
    "glass": Finish(0.04, 0.05, 1.0, emission=0.18),
    "marble": Finish(0.15, 0.0, 0.8),
    "leather": Finish(0.45, 0.0, 0.5),
    "paper": Finish(1.0, 0.0, 0.0),
    "plaster": Finish(0.9, 0.0, 0.1),
}


def _rng(material: str, seed: int) -> np.random.Generator:
    digest = hashlib.sha256(f"fetchcarry-texture:{material}:{seed}".encode()).digest()
    return np.random.default_rng(int.from_bytes(digest[:8], "little"))


def _noise(rng: np.random.Generator, cells: float, stretch: tuple[float, float] = (1.0, 1.0),
           n: int = SIZE) -> np.ndarray:
    """Tileable smooth noise, zero mean and unit std: white noise low-passed in Fourier space (periodic by
    construction). `cells` = about how many blobs across the tile; `stretch` (x, y) > 1 elongates them."""
    white = rng.standard_normal((n, n))
    fy = np.fft.fftfreq(n)[:, None] * n
    fx = np.fft.rfftfreq(n)[None, :] * n
    sx, sy = stretch
    spectrum = np.fft.rfft2(white) * np.exp(-((fx * sx) ** 2 + (fy * sy) ** 2) / (2 * (cells / 2.0) ** 2))
    out = np.fft.irfft2(spectrum, s=(n, n))
    out -= out.mean()
    return out / (out.std() + 1e-12)


def _grid(n: int = SIZE) -> tuple[np.ndarray, np.ndarray]:
    """u (columns, along x) and v (rows) in [0, 1)."""
    t = np.arange(n) / n
    return np.meshgrid(t, t)


# Each pattern returns (shade, extra): shade is a luminance modulation around 0 (about -1..1; the tint
# scales it by the material's amplitude), `extra` an optional per-pixel roughness map in [0, 1].

def _wood(rng):
    u, v = _grid()
    warp = 0.9 * _noise(rng, 3, (1.0, 0.6)) + 0.25 * _noise(rng, 8)
    rings = np.sin(2 * np.pi * (v * 12 + 0.35 * warp))  # 12 rings per tile: about 4 cm apart on furniture
    late = np.clip(rings, 0, 1) ** 3  # thin dark late-wood bands
    fibres = _noise(rng, 48, (0.08, 1.0))  # long fibres along u (the grain direction)
    knots = np.clip(_noise(rng, 4) - 1.6, 0, None)
    shade = 0.35 - 1.1 * late + 0.25 * fibres - 0.8 * knots + 0.2 * rings
    return shade, None


def _metal(rng):
    u, v = _grid()
    brushed = _noise(rng, 90, (0.02, 1.0))  # fine streaks along u
    bands = np.sin(2 * np.pi * (u + 2 * v) + 1.2 * _noise(rng, 2))  # broad reflection bands
    shade = 0.45 * brushed + 0.9 * np.tanh(2 * bands)
    rough = np.clip(0.2 + 0.1 * brushed, 0.05, 1.0)
    return shade, rough


def _plastic(rng):
    return 0.03 * _noise(rng, 6), None


def _fabric(rng):
    u, v = _grid()
    threads = 10  # thread bands per tile: about 2.4 cm on furniture, 1.2 cm on objects
    warp_t = np.abs(np.sin(np.pi * u * threads * 2))
    weft_t = np.abs(np.sin(np.pi * v * threads * 2))
    over = np.sin(np.pi * u * threads) * np.sin(np.pi * v * threads) > 0  # basket weave: blocks alternate
    weave = np.where(over, warp_t, weft_t) ** 0.7
    fuzz = _noise(rng, 100)
    heather = _noise(rng, 8)
    shade = 1.3 * (weave - 0.65) + 0.3 * fuzz + 0.2 * heather
    return shade, None


def _ceramic(rng):
    speck = np.clip(_noise(rng, 110) - 2.2, 0, None)  # sparse glaze specks
    return 0.03 * _noise(rng, 3) - 1.2 * speck, None


def _glass(rng):
    u, v = _grid()
    streak = np.sin(2 * np.pi * (u * 3 + v + 0.08 * _noise(rng, 3)))
    glint = np.clip(streak, 0, 1) ** 12  # a few bright reflection streaks
    return 0.15 * _noise(rng, 5) + 1.6 * glint, None


def _marble(rng):
    u, v = _grid()
    turb = sum(_noise(rng, c) / k for c, k in ((2, 1.0), (5, 2.0), (11, 4.0), (23, 8.0)))
    veins = 1.0 - np.abs(np.sin(np.pi * (u * 2 + v * 1) + 1.1 * turb))
    thin = 1.0 - np.abs(np.sin(np.pi * (u * 3 - v * 4) + 1.6 * turb))
    cloud = _noise(rng, 4)
    shade = 0.35 - 1.5 * veins ** 6 - 0.9 * thin ** 24 + 0.2 * cloud
    return shade, None


def _cells(rng, cells: int, n: int = SIZE) -> tuple[np.ndarray, np.ndarray]:
    """Tileable cellular pattern on a jittered grid: (F2 - F1 distance, the cell's random value in -1..1),
    distances in cell units; F2 - F1 is small along cell borders."""
    points = rng.random((cells, cells, 2))
    shade = rng.uniform(-1, 1, (cells, cells))
    t = (np.arange(n) + 0.5) / n * cells
    gx, gy = np.meshgrid(t, t)
    ix, iy = np.floor(gx).astype(int), np.floor(gy).astype(int)
    best = np.full((2, n, n), np.inf)
    owner = np.zeros((n, n))
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            cx, cy = (ix + dx) % cells, (iy + dy) % cells
            px = ix + dx + points[cy, cx, 0]
            py = iy + dy + points[cy, cx, 1]
            d = np.hypot(gx - px, gy - py)
            closer = d < best[0]
            best[1] = np.where(closer, best[0], np.minimum(best[1], d))
            owner = np.where(closer, shade[cy, cx], owner)
            best[0] = np.where(closer, d, best[0])
    return best[1] - best[0], owner


def _leather(rng):
    border, cell = _cells(rng, 22)  # pebbled grain, about 1.5 cm cells on furniture
    creases = np.exp(-(border / 0.12) ** 2)
    mottle = _noise(rng, 5)
    shade = 0.25 + 0.2 * cell - 1.1 * creases + 0.35 * mottle
    rough = np.clip(0.4 + 0.35 * creases, 0, 1)
    return shade, rough


def _paper(rng):
    u, v = _grid()
    lines = 20  # printed lines about 1 cm apart
    row = (v * lines) % 1.0
    ink_band = (row > 0.35) & (row < 0.62)
    words = _noise(rng, 40, (0.25, 4.0)) > -0.2  # gaps between words along a line
    margin = (u > 0.08) & (u < 0.92)
    ink = ink_band & words & margin
    fibres = _noise(rng, 120, (0.3, 1.0))
    shade = 0.25 + 0.25 * fibres - 1.6 * ink
    return shade, None


def _plaster(rng):
    return 0.5 * _noise(rng, 60) + 0.5 * _noise(rng, 6), None


PATTERNS = {"wood": _wood, "metal": _metal, "plastic": _plastic, "fabric": _fabric, "ceramic": _ceramic,
            "glass": _glass, "marble": _marble, "leather": _leather, "paper": _paper,
            "plaster": _plaster}

# How strongly each pattern modulates the colour (fraction of the colour's own brightness).
AMPLITUDE = {"wood": 0.4, "metal": 0.3, "plastic": 1.0, "fabric": 0.35, "ceramic": 1.0, "glass": 0.25,
             "marble": 0.3, "leather": 0.22, "paper": 0.5, "plaster": 0.06}


@cache
def pattern(material: str, seed: int = TEXTURE_SEED) -> tuple[np.ndarray, np.ndarray | None]:
    """The material's untinted pattern (shade around 0, optional roughness map), deterministic per seed."""
    if material not in PATTERNS:
        raise catalog.UnknownAsset(f"no texture for material {material!r}")
    shade, rough = PATTERNS[material](_rng(material, seed))
    shade = shade.astype(np.float32)
    shade.flags.writeable = False
    if rough is not None:
        rough = rough.astype(np.float32)
        rough.flags.writeable = False
    return shade, rough


def base_colour(material: str, colour: str) -> np.ndarray:
    """The flat colour a material shows for a colour name (glass is the colour mixed with white: pale)."""
    rgb = np.array(catalog.COLOURS[colour], dtype=np.float32)
    if material == "glass":
        rgb = 0.6 * rgb + 0.4 * np.array([0.85, 0.93, 0.95], dtype=np.float32)
    elif material == "ceramic":  # the glaze: a little lighter than the paint of plastic
        rgb = 0.88 * rgb + 0.12
    return rgb


@cache
def albedo(material: str, colour: str, seed: int = TEXTURE_SEED) -> np.ndarray:
    """RGBA uint8 (SIZE x SIZE x 4) base-colour texture: the pattern tinted by the named colour.

    Multiplicative around the colour (its mean stays the colour), plus an additive part for dark colours
    (a black marble still shows its veins, light on dark)."""
    shade, _ = pattern(material, seed)
    rgb = base_colour(material, colour)
    lum = float(rgb @ np.array([0.3, 0.59, 0.11], dtype=np.float32))
    amp = AMPLITUDE[material]
    lift = max(0.0, 0.3 - lum) * amp * 1.5  # absolute contrast for dark colours
    out = rgb[None, None, :] * (1.0 + amp * shade[..., None]) + lift * shade[..., None]
    out = np.clip(out, 0.0, 1.0)
    rgba = np.empty((SIZE, SIZE, 4), dtype=np.uint8)
    rgba[..., :3] = np.round(out * 255)
    rgba[..., 3] = round(ALPHA.get(material, 1.0) * 255)
    rgba.flags.writeable = False
    return rgba


def _mip_levels(n: int = SIZE) -> int:
    return int(np.log2(n)) + 1


@cache
def _texture(material: str, colour: str, seed: int):
    import sapien

    # srgb=False: the shader treats samples as the linear-ish colours of catalog.COLOURS, as base_color does.
    return sapien.render.RenderTexture2D(np.ascontiguousarray(albedo(material, colour, seed)), "R8G8B8A8Unorm",
                                         mipmap_levels=_mip_levels(), filter_mode="linear", address_mode="repeat")


@cache
def _roughness_texture(material: str, seed: int):
    import sapien

    _, rough = pattern(material, seed)
    if rough is None:
        return None
    data = np.ascontiguousarray(np.round(np.clip(rough, 0, 1) * 255).astype(np.uint8)[..., None])
    return sapien.render.RenderTexture2D(data, "R8Unorm", mipmap_levels=_mip_levels(), filter_mode="linear",
                                         address_mode="repeat")


@cache
def render_material(material: str, colour: str, seed: int = TEXTURE_SEED):
    """The SAPIEN RenderMaterial for (material, colour): textured, cached per process and shared by every
    shape that uses it (materials are immutable once built)."""
    import sapien

    finish = FINISHES[material]
    rgb = base_colour(material, colour)
    mat = sapien.render.RenderMaterial(base_color=[*rgb.tolist(), ALPHA.get(material, 1.0)], roughness=finish.roughness,
                                       metallic=finish.metallic, specular=finish.specular)
    if finish.emission:
        mat.emission = [*(rgb * finish.emission).tolist(), 1.0]
    mat.base_color_texture = _texture(material, colour, seed)
    rough = _roughness_texture(material, seed)
    if rough is not None:
        mat.roughness_texture = rough
    return mat


@cache
def flat_material(colour: str, material: str = "plastic", scale: float = 1.0, glow: float = 0.0):
    """An untextured material (accents: handles, labels, caps; the ceiling, which `glow`s: its emission as a
    fraction of its colour, since it faces the dark floor of the environment map)."""
    import sapien

    finish = FINISHES[material]
    r, g, b = (c * scale for c in catalog.COLOURS[colour])
    mat = sapien.render.RenderMaterial(base_color=[r, g, b, 1.0], roughness=finish.roughness,
                                       metallic=finish.metallic, specular=finish.specular)
    if glow:
        mat.emission = [r * glow, g * glow, b * glow, 1.0]
    return mat


# -- environment map ---------------------------------------------------------------------------------------

ENV_SIZE = 64


def _cube_directions(face: int, n: int = ENV_SIZE) -> np.ndarray:
    """Unit directions (n, n, 3) of a cubemap face in the cubemap's own axes (faces +x, -x, +y, -y, +z, -z;
    the usual Vulkan/GL orientation: s along columns, t along rows)."""
    t = (np.arange(n) + 0.5) / n * 2 - 1
    s, tt = np.meshgrid(t, t)
    one = np.ones_like(s)
    d = [np.stack(a, -1) for a in ((one, -tt, -s), (-one, -tt, s), (s, one, tt), (s, -one, -tt),
                                   (s, -tt, one), (-s, -tt, -one))][face]
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def environment_faces(n: int = ENV_SIZE) -> list[np.ndarray]:
    """An indoor-looking surround for reflections (RGB uint8 faces): a bright ceiling, pale walls with two
    soft window bands, a darker floor. Glossy materials (ceramic, glass, metal, marble) reflect it; the
    shader samples it with world (x, y, z) read as cubemap (x, z, y)."""
    faces = []
    for f in range(6):
        c = _cube_directions(f, n)
        x, y, z = c[..., 0], c[..., 2], c[..., 1]  # world axes
        heading = np.arctan2(y, x)
        ceiling = np.where(z > 0.5, 0.6 + 0.3 * np.exp(-((np.cos(3 * heading) - 1) ** 2) / 0.05), 0.0)
        walls = np.where((z <= 0.5) & (z > -0.25), 0.3 + 0.15 * np.clip(z, 0, 1), 0.0)
        floor = np.where(z <= -0.25, 0.1, 0.0)
        # Windows off the axes and above the horizon, so that the axis-aligned faces of furniture and walls
        # (normals along x, y or z) never look straight at one; glossy surfaces seen from the head camera do.
        window = (np.abs(np.sin(2 * heading - np.pi / 2)) < 0.35) & (z > 0.08) & (z < 0.45)
        lum = np.where(window, 1.0, ceiling + walls + floor)
        rgb = lum[..., None] * np.array([1.0, 0.98, 0.94])
        faces.append(np.round(np.clip(rgb, 0, 1) * 255).astype(np.uint8))
    return faces


def cache_dir() -> Path:
    """Where generated files live (only the environment map needs files): plugins.files.cache_root()."""
    return cache_root()


@cache
def environment_map():
    """The RenderCubemap of `environment_faces`, written once as six PNGs under `cache_dir()/textures`
    (file names carry a digest of the content; written atomically, so concurrent processes are safe)."""
    import sapien

    from plugins.files import atomic_write_bytes
    from worlds.overview import png_bytes

    faces = environment_faces()
    digest = hashlib.sha256(b"".join(f.tobytes() for f in faces)).hexdigest()[:12]
    folder = cache_dir() / "textures"
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, face in zip(("px", "nx", "py", "ny", "pz", "nz"), faces, strict=True):
        path = folder / f"env-{digest}-{name}.png"
        if not path.is_file():
            atomic_write_bytes(path, png_bytes(face))
        paths.append(str(path))
    return sapien.render.RenderCubemap(*paths)


@cache
def checker_material():
    """A black-and-white chequer (swatch backdrops: what a translucent surface lets through)."""
    import sapien

    u, v = _grid()
    check = ((np.floor(u * 4) + np.floor(v * 4)) % 2).astype(np.float32)
    rgba = np.empty((SIZE, SIZE, 4), dtype=np.uint8)
    rgba[..., :3] = np.round((0.1 + 0.8 * check) * 255)[..., None]
    rgba[..., 3] = 255
    mat = sapien.render.RenderMaterial(base_color=[1, 1, 1, 1], roughness=1.0, specular=0.0)
    mat.base_color_texture = sapien.render.RenderTexture2D(rgba, "R8G8B8A8Unorm", mipmap_levels=_mip_levels())
    return mat
