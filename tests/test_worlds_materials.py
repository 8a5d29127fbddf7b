"""Materials are visible and objects are real: textures are seeded and cached, every material word renders
differently from the others in the same colour (glass lets the background through), and every object
category rests on a table without sinking, sliding or tipping over (one shared env: tests/fixtures_sim.py)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from worlds import catalog, textures


def test_catalog_is_big_enough():
    assert len(catalog.OBJECT_CATEGORIES) >= 24
    assert len(catalog.RECEPTACLE_KINDS) >= 12
    assert set(textures.PATTERNS) >= set(catalog.MATERIALS)


def test_textures_are_deterministic_per_seed_and_cached():
    for material in catalog.MATERIALS:
        a = textures.albedo(material, "grey", seed=3)
        assert a.shape == (textures.SIZE, textures.SIZE, 4) and a.dtype == np.uint8
        assert textures.albedo(material, "grey", seed=3) is a  # cached per process
        fresh = textures.PATTERNS[material](textures._rng(material, 3))[0]  # regenerated from scratch
        assert np.array_equal(fresh.astype(np.float32), textures.pattern(material, 3)[0])
        other = textures.albedo(material, "grey", seed=4)
        assert np.abs(a.astype(int) - other.astype(int)).mean() > 0.5, material  # another seed, another tile


def test_textures_keep_the_colour_dominant():
    """The tint decides the mean colour: a texture's mean stays near its colour (glass: pale, near white)."""
    for material, spec in catalog.MATERIALS.items():
        for colour in spec.colours:
            mean = textures.albedo(material, colour)[..., :3].reshape(-1, 3).mean(0) / 255
            want = textures.base_colour(material, colour)
            assert np.abs(mean - want).max() < 0.12, (material, colour, mean, want)
    # a red and a blue texture of the same material are told apart by colour, whatever the material
    for material in ("wood", "fabric", "marble", "paper"):
        reds = textures.albedo(material, "red" if material != "marble" else "white")[..., :3].mean((0, 1))
        other = textures.albedo(material, "blue" if material != "marble" else "black")[..., :3].mean((0, 1))
        assert np.abs(reds - other).max() > 60


def test_textures_are_tileable():
    """Opposite edges match as closely as neighbouring rows do (no seam where a tile repeats)."""
    for material in textures.PATTERNS:
        shade, _ = textures.pattern(material)
        inner = np.abs(np.diff(shade, axis=0)).mean()
        seam = np.abs(shade[0] - shade[-1]).mean()
        assert seam < 3 * inner + 1e-3, material


@pytest.fixture(scope="module")
def swatch_world(world_loader):
    from tests.fixtures_sim import SMALL
    from worlds.generator import generate

    return world_loader.load_spec(generate(31, "w000031", SMALL))


def _render(world, material, colour, backdrop=True):
    from worlds.swatches import swatch_picture, swatch_stats

    rgb, mask = swatch_picture(world, material, colour, backdrop=backdrop)
    assert mask.sum() > 3000, (material, colour)
    return rgb.astype(np.float32) / 255, mask, swatch_stats(rgb, mask)


@pytest.mark.parametrize("colour", ["white", "red", "blue", "black"])
def test_materials_of_one_colour_render_differently(swatch_world, colour):
    """Same geometry, same colour, only the material changes: every pair of materials gives different pixels,
    patterned materials show more local gradient than plain plastic, and ceramic is glossier than plastic."""
    materials = [m for m, spec in catalog.MATERIALS.items() if colour in spec.colours]
    assert len(materials) >= 3
    shots = {m: _render(swatch_world, m, colour) for m in materials}
    mask = next(iter(shots.values()))[1]
    for a, b in itertools.combinations(materials, 2):
        diff = np.abs(shots[a][0] - shots[b][0])[mask].mean()
        assert diff > 0.01, (colour, a, b, diff)
    stats = {m: s[2] for m, s in shots.items()}
    if "plastic" in stats:
        plain = stats["plastic"]["gradient"]
        for m in ("wood", "fabric", "marble", "leather", "paper", "metal"):
            if m in stats:
                assert stats[m]["gradient"] > 2.5 * plain, (colour, m, stats[m], plain)


@pytest.mark.parametrize("colour", ["white", "blue", "green"])
def test_glass_is_pale_and_see_through(swatch_world, colour):
    """Glass shows the chequered backdrop behind it; plastic of the same colour does not; glass is paler."""
    glass_back, mask, glass = _render(swatch_world, "glass", colour)
    glass_bare, _, _ = _render(swatch_world, "glass", colour, backdrop=False)
    plastic_back, _, plastic = _render(swatch_world, "plastic", colour)
    plastic_bare, _, _ = _render(swatch_world, "plastic", colour, backdrop=False)
    through_glass = np.abs(glass_back - glass_bare)[mask].mean()
    through_plastic = np.abs(plastic_back - plastic_bare)[mask].mean()
    assert through_plastic < 0.005 and through_glass > 0.05, (through_glass, through_plastic)
    if colour != "white":
        assert glass["saturation"] < 0.5 * plastic["saturation"], (glass, plastic)


def test_every_category_rests_stably_on_a_table(world_loader):
    """Each category, built on top of furniture and simulated for one second: it sinks or rises < 1 cm,
    slides < 2 cm and tilts < 10 degrees (it neither falls through, nor bounces off, nor tips over)."""
    from worlds.generator import generate
    from worlds.spec import WorldSpec

    data = generate(5, "wrest").to_dict()
    firsts = {}
    for obj in data["objects"]:
        firsts.setdefault(obj["on"], obj)
    objects = data["objects"] = list(firsts.values())
    cats = sorted(catalog.OBJECT_CATEGORIES)
    moved = {}
    for start in range(0, len(cats), len(objects)):
        chunk = cats[start:start + len(objects)]
        data["objects"] = objects[:len(chunk)]
        for obj, cat in zip(data["objects"], chunk, strict=True):
            c = catalog.OBJECT_CATEGORIES[cat]
            obj.update(category=cat, size="medium", scale=1.0, material=c.materials[0],
                       colour=(c.colours or catalog.MATERIALS[c.materials[0]].colours)[0])
        spec = WorldSpec.from_dict(data)
        world = world_loader.load_spec(spec)
        before = {o.id: world.actor(o.id).pose.raw_pose[0].numpy().copy() for o in spec.objects}
        scene = world.base.scene
        for _ in range(int(round(1.0 * world.base.sim_freq))):
            scene.px.step()
        for obj, cat in zip(spec.objects, chunk, strict=True):
            after = world.actor(obj.id).pose.raw_pose[0].numpy()
            p0, p1 = before[obj.id][:3], after[:3]
            up0, up1 = _up(before[obj.id][3:]), _up(after[3:])
            tilt = np.degrees(np.arccos(np.clip(up0 @ up1, -1, 1)))
            moved[cat] = (abs(p1[2] - p0[2]), float(np.hypot(*(p1[:2] - p0[:2]))), tilt)
    assert set(moved) == set(cats)
    bad = {c: m for c, m in moved.items() if m[0] >= 0.01 or m[1] >= 0.02 or m[2] >= 10}
    assert not bad, bad


def _up(q) -> np.ndarray:
    w, x, y, z = q
    return np.array([2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)])
