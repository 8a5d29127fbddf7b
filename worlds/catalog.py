"""What a world can be made of: room names, colours, materials, receptacle kinds and object categories.

Everything here is data. Receptacles are built from boxes (a recipe of parts in the receptacle's own frame);
objects are simple shapes or meshes shipped inside the installed mani_skill wheel (nothing is copied or
downloaded: `mesh_path` resolves a file in the installed package). The generator samples from these tables,
the validator checks a WorldSpec against them, and the env builds actors from them, so adding a kind or a
category is one entry here.

Receptacle frame: origin on the floor at the centre of the footprint, +x along the wall, +y away from the
wall into the room, +z up. `dims` = (width along x, depth along y, height) in metres before size scaling.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

ROOM_NAMES = ("kitchen", "living room", "bedroom", "bathroom", "study", "dining room", "hallway",
              "laundry room")

# Named colours: linear-ish sRGB in [0, 1]. Names are what instructions say.
COLOURS: dict[str, tuple[float, float, float]] = {
    "red": (0.80, 0.08, 0.08),
    "orange": (0.95, 0.45, 0.05),
    "yellow": (0.95, 0.85, 0.10),
    "green": (0.10, 0.60, 0.15),
    "blue": (0.10, 0.25, 0.85),
    "purple": (0.50, 0.15, 0.65),
    "pink": (0.95, 0.50, 0.70),
    "white": (0.92, 0.92, 0.90),
    "black": (0.07, 0.07, 0.08),
    "grey": (0.50, 0.50, 0.52),
    "brown": (0.45, 0.27, 0.12),
    "beige": (0.85, 0.76, 0.58),
    "teal": (0.05, 0.55, 0.55),
}


@dataclass(frozen=True)
class Material:
    """A surface finish: how it renders and which colours it comes in."""

    roughness: float
    metallic: float
    colours: tuple[str, ...]


MATERIALS: dict[str, Material] = {
    "wood": Material(0.7, 0.0, ("brown", "beige", "white", "black")),
    "metal": Material(0.3, 0.8, ("grey", "black", "white", "blue", "red")),
    "plastic": Material(0.5, 0.0, ("red", "orange", "yellow", "green", "blue", "purple", "pink", "white",
                                   "black", "teal")),
    "fabric": Material(0.95, 0.0, ("grey", "blue", "green", "beige", "red", "brown", "teal", "purple")),
    "ceramic": Material(0.25, 0.0, ("white", "blue", "red", "green", "yellow", "black", "teal", "pink")),
    "glass": Material(0.1, 0.1, ("white", "green", "blue", "teal")),
    "marble": Material(0.3, 0.0, ("white", "grey", "black", "beige")),
    "leather": Material(0.6, 0.0, ("black", "brown", "beige", "red")),
    "paper": Material(0.9, 0.0, ("red", "blue", "green", "yellow", "white", "orange", "purple")),
}

SIZES: dict[str, float] = {"small": 0.8, "medium": 1.0, "large": 1.22}

WALL_COLOURS = ("white", "beige", "grey", "teal", "pink", "yellow", "green", "blue")
FLOOR_FINISHES = (("wood", "brown"), ("wood", "beige"), ("marble", "white"), ("marble", "grey"),
                  ("fabric", "grey"), ("fabric", "blue"), ("ceramic", "white"), ("ceramic", "black"))


@dataclass(frozen=True)
class MeshAsset:
    """A mesh file inside an installed package: `package`-relative path, which axis is up in the file, and
    the height it should have at scale 1 (the file's own units vary). Collision is the convex hull of the
    whole mesh, or with `parts` one convex shape per connected part of the file, or with `hollow` convex
    pieces of the surface that leave a vessel's inside empty."""

    package: str
    path: str
    up: str
    height: float
    parts: bool = False  # the file is a convex decomposition: collide with each part, not with one hull
    hollow: bool = False  # a vessel: collide with convex pieces of its surface (worlds/hulls.py), not its hull
    seat: float = 0.0  # > 0: an invisible flat collision box this fraction of the footprint, 1 cm tall, at
    #                    the bottom (a soft toy that would roll onto its back sits upright on it)


@dataclass(frozen=True)
class Part:
    """One box of a receptacle, in unit coordinates of the receptacle's dims: centre and half extents as
    fractions of (width, depth, height); `accent` parts take the receptacle's accent colour."""

    centre: tuple[float, float, float]
    half: tuple[float, float, float]
    accent: bool = False


@dataclass(frozen=True)
class ReceptacleKind:
    """A furniture kind: box recipe, where objects rest (`surface_z`, fraction of height; `surface`, the
    usable rectangle (x0, y0, x1, y1) as fractions of width/depth) and which rooms and materials suit it.

    With `mesh`, the mesh (scaled to `dims`, longest side along the wall) is what renders and the parts are
    collision only."""

    name: str
    dims: tuple[float, float, float]
    parts: tuple[Part, ...]
    materials: tuple[str, ...]
    rooms: tuple[str, ...]
    surface_z: float = 1.0
    surface: tuple[float, float, float, float] = (-0.4, -0.38, 0.4, 0.38)
    accent: str = "black"
    mesh: MeshAsset | None = None


def _top(thickness: float = 0.06) -> Part:
    return Part((0.0, 0.0, 1.0 - thickness / 2), (0.5, 0.5, thickness / 2))


def _legs(inset: float = 0.06, half: float = 0.03) -> tuple[Part, ...]:
    return tuple(Part((sx * (0.5 - inset), sy * (0.5 - inset), 0.5), (half, half * 1.5, 0.5), accent=False)
                 for sx in (-1, 1) for sy in (-1, 1))


def _block(accent_front: bool = True) -> tuple[Part, ...]:
    parts = (Part((0.0, 0.0, 0.5), (0.5, 0.5, 0.5)),)
    if accent_front:  # a handle strip on the front face so cabinets read as cabinets
        parts += (Part((0.0, 0.505, 0.75), (0.3, 0.01, 0.02), accent=True),)
    return parts


RECEPTACLE_KINDS: dict[str, ReceptacleKind] = {k.name: k for k in (
    ReceptacleKind("table", (1.2, 0.8, 0.75), (_top(0.05), *_legs()), ("wood", "metal", "marble"),
                   ("kitchen", "dining room", "living room", "study")),
    ReceptacleKind("desk", (1.3, 0.65, 0.74), (_top(0.05), Part((-0.46, 0.0, 0.48), (0.04, 0.48, 0.48)),
                   Part((0.46, 0.0, 0.48), (0.04, 0.48, 0.48)), Part((0.0, -0.45, 0.6), (0.42, 0.03, 0.3))),
                   ("wood", "metal"), ("study", "bedroom", "living room")),
    ReceptacleKind("shelf", (1.0, 0.4, 1.1), (Part((-0.48, 0.0, 0.5), (0.02, 0.5, 0.5)),
                   Part((0.48, 0.0, 0.5), (0.02, 0.5, 0.5)), Part((0.0, -0.48, 0.5), (0.5, 0.02, 0.5)),
                   Part((0.0, 0.0, 0.03), (0.5, 0.5, 0.03)), Part((0.0, 0.0, 0.5), (0.48, 0.48, 0.02)),
                   _top(0.04)), ("wood", "metal"), ("living room", "study", "bedroom", "hallway", "kitchen")),
    ReceptacleKind("cabinet", (0.9, 0.5, 0.9), _block(), ("wood", "metal"),
                   ("kitchen", "living room", "bedroom", "hallway", "bathroom", "laundry room"),
                   accent="grey"),
    ReceptacleKind("counter", (1.6, 0.6, 0.92), (Part((0.0, -0.03, 0.47), (0.5, 0.47, 0.47)),
                   Part((0.0, 0.0, 0.97), (0.5, 0.5, 0.03), accent=True)), ("wood", "marble"),
                   ("kitchen",), accent="grey"),
    ReceptacleKind("sofa", (1.9, 0.85, 0.45), (Part((0.0, 0.05, 0.5), (0.42, 0.45, 0.5)),
                   Part((0.0, -0.4, 0.95), (0.5, 0.1, 0.95)), Part((-0.46, 0.05, 0.75), (0.04, 0.45, 0.75)),
                   Part((0.46, 0.05, 0.75), (0.04, 0.45, 0.75))), ("fabric", "leather"),
                   ("living room", "study"), surface=(-0.36, -0.2, 0.36, 0.4)),
    ReceptacleKind("bed", (1.5, 2.0, 0.5), (Part((0.0, 0.0, 0.3), (0.5, 0.5, 0.3), accent=True),
                   Part((0.0, 0.02, 0.8), (0.48, 0.48, 0.2)),
                   Part((0.0, -0.48, 1.0), (0.5, 0.02, 1.0), accent=True)),
                   ("fabric",), ("bedroom",), surface=(-0.38, -0.3, 0.38, 0.42), accent="brown"),
    ReceptacleKind("nightstand", (0.5, 0.45, 0.55), _block(), ("wood",), ("bedroom",), accent="grey"),
    ReceptacleKind("sink counter", (1.0, 0.55, 0.88), (Part((0.0, 0.0, 0.47), (0.5, 0.5, 0.47)),
                   Part((0.0, 0.0, 0.97), (0.5, 0.5, 0.03), accent=True), Part((-0.25, 0.05, 0.985),
                   (0.18, 0.3, 0.02), accent=False)), ("wood", "marble", "ceramic"), ("bathroom", "kitchen"),
                   surface=(0.05, -0.36, 0.42, 0.36), accent="white"),
    ReceptacleKind("washing machine", (0.6, 0.6, 0.85), (Part((0.0, 0.0, 0.5), (0.5, 0.5, 0.5)),
                   Part((0.0, 0.505, 0.55), (0.25, 0.01, 0.25), accent=True)), ("metal", "plastic"),
                   ("laundry room", "bathroom", "kitchen"), accent="black"),
    ReceptacleKind("dining table", (1.6, 0.9, 0.76), (_top(0.06), *_legs(0.1)), ("wood", "marble"),
                   ("dining room", "kitchen"), mesh=MeshAsset(
                       "mani_skill", "utils/scene_builder/table/assets/Dining_Table_204_1.glb", "y", 0.76)),
    ReceptacleKind("coffee table", (1.0, 0.6, 0.42), (_top(0.08), *_legs(0.08)), ("wood", "glass", "marble"),
                   ("living room",)),
    ReceptacleKind("tv stand", (1.4, 0.45, 0.5), (*_block(accent_front=False),
                   Part((0.0, 0.505, 0.5), (0.45, 0.01, 0.3), accent=True)), ("wood", "metal"),
                   ("living room", "bedroom"), accent="black"),
    ReceptacleKind("dresser", (1.1, 0.5, 0.95), (Part((0.0, 0.0, 0.5), (0.5, 0.5, 0.5)),
                   Part((0.0, 0.505, 0.3), (0.45, 0.01, 0.02), accent=True),
                   Part((0.0, 0.505, 0.6), (0.45, 0.01, 0.02), accent=True)), ("wood",),
                   ("bedroom", "hallway"),
                   accent="grey"),
)}

# Which rooms each room name should contain at least one of (keeps rooms recognisable by their furniture).
ROOM_ANCHORS: dict[str, tuple[str, ...]] = {
    "kitchen": ("counter", "sink counter"),
    "living room": ("sofa", "coffee table", "tv stand"),
    "bedroom": ("bed", "nightstand", "dresser"),
    "bathroom": ("sink counter", "cabinet"),
    "study": ("desk", "shelf"),
    "dining room": ("table", "dining table"),
    "hallway": ("shelf", "cabinet", "dresser"),
    "laundry room": ("washing machine", "cabinet"),
}


@dataclass(frozen=True)
class Shape:
    """One primitive of an object, in metres at scale 1, object frame with z up and origin at the bottom
    centre. kind: box (size = half extents), cylinder (radius, half height; axis z), sphere (radius),
    capsule (radius, half length; axis x). `accent` shapes take a fixed dark colour (labels, caps). A box may
    be turned by `yaw` about the vertical (the segments of a vessel's wall)."""

    kind: str
    size: tuple[float, ...]
    centre: tuple[float, float, float]
    accent: bool = False
    yaw: float = 0.0

    @property
    def half_extents(self) -> tuple[float, float, float]:
        """Half extents of the shape's axis-aligned box in the object frame."""
        if self.kind == "box":
            c, s = abs(math.cos(self.yaw)), abs(math.sin(self.yaw))
            return c * self.size[0] + s * self.size[1], s * self.size[0] + c * self.size[1], self.size[2]
        r = self.size[0]
        if self.kind == "cylinder":
            return r, r, self.size[1]
        if self.kind == "capsule":
            return r + self.size[1], r, r
        return r, r, r  # sphere


@dataclass(frozen=True)
class ObjectCategory:
    name: str
    materials: tuple[str, ...]
    shapes: tuple[Shape, ...] = ()
    mesh: MeshAsset | None = None
    radius: float = 0.05  # footprint radius at scale 1, for spacing objects on a surface
    colours: tuple[str, ...] = field(default=())  # empty: the material's colours
    rim: float = 0.0  # > 0: a vessel (plate, bowl, tray) whose wall, this thick at scale 1, fingers can pinch
    # (x, y) half extents at scale 1 of an invisible flat collision box 1 cm tall at the bottom: a round body
    # would roll on for ever once nudged (PhysX has no rolling resistance; a banana, a straight capsule, rolled
    # off a counter after release), and a real one is curved or flattened where it rests
    seat: tuple[float, float] | None = None

    @property
    def height(self) -> float:
        if self.mesh is not None:
            return self.mesh.height
        return max(s.centre[2] + s.half_extents[2] for s in self.shapes)

    @property
    def footprint_width(self) -> float:
        """Narrowest horizontal extent of the whole object at scale 1 (metres)."""
        if self.mesh is not None:
            lo, hi = mesh_bounds(self.mesh)
            up = "xyz".index(self.mesh.up)
            s = self.mesh.height / (hi[up] - lo[up])
            return min(hi[a] - lo[a] for a in range(3) if a != up) * s
        return _narrowest(self.shapes)

    @property
    def grip_width(self) -> float:
        """What a top-down parallel grasp must span at scale 1 (metres): the whole object's narrowest width, or
        that of its top part (a vase's neck, a kettle's knob) where that part stands at least NECK_DEPTH above
        everything else, so that the finger tips close on it above the wider part; for a mesh, its part within
        NECK_DEPTH of the top (a bottle's neck, a teddy bear's head: a 1.22-scale bottle is 11.7 cm across its
        body and was skipped as too wide; the perception grasper held 3 of 3 by the neck and 10 of 13 teddy
        bears by the head on `python -m bench.skills --categories "teddy bear,bottle" --all-targets`).

        Known from the geometry alone, so whether a robot's gripper can hold an object is decided without a
        simulator (episode selection reads it from a world spec); the env builds exactly these shapes. The
        perception grasper finds the same neck in the cloud it sees (skills/perception.py `neck_grasp`)."""
        whole = self.footprint_width
        if self.mesh is not None:
            return min(whole, mesh_top_width(self.mesh, NECK_DEPTH))
        if len(self.shapes) < 2:
            return whole
        top = max(s.centre[2] + s.half_extents[2] for s in self.shapes)
        upper = [s for s in self.shapes if s.centre[2] + s.half_extents[2] > top - 0.001]
        rest = [s for s in self.shapes if s not in upper]
        if not rest or max(s.centre[2] + s.half_extents[2] for s in rest) > top - NECK_DEPTH:
            return whole
        return min(whole, _narrowest(upper))


NECK_DEPTH = 0.02  # metres of a narrower top part the finger tips need to close on


def _narrowest(shapes) -> float:
    return min(max(s.centre[a] + s.half_extents[a] for s in shapes)
               - min(s.centre[a] - s.half_extents[a] for s in shapes) for a in range(2))


def _cyl(radius: float, height: float, z0: float = 0.0, accent: bool = False) -> Shape:
    return Shape("cylinder", (radius, height / 2), (0.0, 0.0, z0 + height / 2), accent)


RING_SEGMENTS = 20  # boxes in a round wall: at 11 cm a segment's chord is 1.5 mm inside the circle


def _ring(radius: float, height: float, thickness: float, z0: float = 0.0) -> tuple[Shape, ...]:
    """A round wall (a plate's rim, a mug's side): RING_SEGMENTS boxes `thickness` thick, outer face at
    `radius`, each long enough to meet its neighbours, from `z0` up `height`."""
    mid = radius - thickness / 2
    half_len = radius * math.tan(math.pi / RING_SEGMENTS)
    out = []
    for k in range(RING_SEGMENTS):
        a = 2 * math.pi * k / RING_SEGMENTS
        out.append(Shape("box", (thickness / 2, half_len, height / 2),
                         (mid * math.cos(a), mid * math.sin(a), z0 + height / 2), yaw=a))
    return tuple(out)


def _box(sx: float, sy: float, sz: float, z0: float = 0.0, accent: bool = False) -> Shape:
    return Shape("box", (sx / 2, sy / 2, sz / 2), (0.0, 0.0, z0 + sz / 2), accent)


OBJECT_CATEGORIES: dict[str, ObjectCategory] = {c.name: c for c in (
    ObjectCategory("mug", ("ceramic", "plastic"), (_cyl(0.045, 0.008), *_ring(0.045, 0.092, 0.007, 0.008),
                   Shape("box", (0.012, 0.008, 0.03), (0.055, 0.0, 0.055))), radius=0.06, rim=0.007),
    ObjectCategory("cup", ("plastic", "paper", "glass"), (_cyl(0.035, 0.09),), radius=0.04),
    ObjectCategory("bowl", ("ceramic", "plastic"), mesh=MeshAsset(
        "mani_skill", "envs/tasks/humanoid/assets/frl_apartment_bowl_07.glb", "y", 0.08, hollow=True), radius=0.11,
                   rim=0.009),
    ObjectCategory("apple", ("plastic",), mesh=MeshAsset(
        "mani_skill", "envs/tasks/humanoid/assets/apple_1.glb", "y", 0.085), radius=0.05,
                   colours=("red", "green", "yellow")),
    ObjectCategory("bottle", ("plastic", "glass"), mesh=MeshAsset(
        "mani_skill", "assets/deformable_manipulation/bottle.glb", "z", 0.24), radius=0.05),
    ObjectCategory("jar", ("glass", "ceramic"), mesh=MeshAsset(
        "mani_skill", "assets/deformable_manipulation/beaker.glb", "z", 0.14, hollow=True), radius=0.07, rim=0.008),
    ObjectCategory("box", ("paper",), mesh=MeshAsset(
        "mani_skill", "envs/tasks/humanoid/assets/cardboard_box/textured.obj", "y", 0.12), radius=0.09,
                   colours=("brown", "white", "red", "blue")),
    ObjectCategory("book", ("paper",), (_box(0.16, 0.23, 0.035), _box(0.15, 0.005, 0.03, 0.0025, True)),
                   radius=0.13),
    ObjectCategory("can", ("metal",), (_cyl(0.033, 0.12), _cyl(0.034, 0.03, 0.045, True)), radius=0.04),
    ObjectCategory("ball", ("plastic", "leather"), (Shape("sphere", (0.06,), (0.0, 0.0, 0.06)),),
                   radius=0.06),
    ObjectCategory("toy block", ("wood", "plastic"), (_box(0.07, 0.07, 0.07),), radius=0.05),
    ObjectCategory("remote control", ("plastic",),
                   (_box(0.05, 0.17, 0.022), _box(0.03, 0.05, 0.004, 0.022, True)),
                   radius=0.09, colours=("black", "grey", "white")),
    ObjectCategory("plate", ("ceramic", "plastic"), (_cyl(0.11, 0.012), *_ring(0.11, 0.018, 0.007, 0.012)),
                   radius=0.11, rim=0.007),
    ObjectCategory("candle", ("plastic",), (_cyl(0.03, 0.14), _cyl(0.003, 0.015, 0.14, True)), radius=0.035,
                   colours=("white", "red", "yellow", "purple", "pink")),
    ObjectCategory("sponge", ("fabric",), (_box(0.1, 0.07, 0.035),), radius=0.06,
                   colours=("yellow", "green", "pink", "blue")),
    ObjectCategory("phone", ("plastic", "metal"),
                   (_box(0.075, 0.15, 0.01), _box(0.065, 0.13, 0.002, 0.01, True)),
                   radius=0.08),
    ObjectCategory("banana", ("plastic",), (Shape("capsule", (0.02, 0.07), (0.0, 0.0, 0.02)),), radius=0.09,
                   colours=("yellow", "green"), seat=(0.05, 0.012)),
    ObjectCategory("vase", ("ceramic", "glass"), (_cyl(0.05, 0.2), _cyl(0.03, 0.05, 0.2)), radius=0.06),
    # meshes shipped in pybullet's pybullet_data package (loaded from the installed package)
    ObjectCategory("teddy bear", ("fabric",), mesh=MeshAsset("pybullet_data", "teddy2_VHACD_CHs.obj", "y", 0.2,
                                                                             parts=True, seat=0.7),
                   radius=0.12, colours=("brown", "beige", "grey", "red", "blue")),
    ObjectCategory("toy duck", ("plastic",), mesh=MeshAsset("pybullet_data", "duck_vhacd.obj", "y", 0.09),
                   radius=0.08, colours=("yellow", "orange", "white", "pink")),
    ObjectCategory("toy brick", ("plastic",), mesh=MeshAsset("pybullet_data", "lego/lego.obj", "y", 0.05),
                   radius=0.05, colours=("red", "blue", "yellow", "green", "white")),
    # shaped primitives
    ObjectCategory("tray", ("wood", "metal", "plastic"), (_box(0.34, 0.24, 0.012),
                   _box(0.34, 0.012, 0.03, 0.012), Shape("box", (0.17, 0.006, 0.015), (0.0, -0.114, 0.027)),
                   Shape("box", (0.006, 0.108, 0.015), (0.164, 0.0, 0.027)),
                   Shape("box", (0.006, 0.108, 0.015), (-0.164, 0.0, 0.027))), radius=0.2, rim=0.012),
    ObjectCategory("cereal box", ("paper",), (_box(0.19, 0.07, 0.27),), radius=0.11,
                   colours=("red", "yellow", "blue", "green", "orange")),
    ObjectCategory("tissue box", ("paper",), (_box(0.22, 0.12, 0.09), _box(0.1, 0.03, 0.004, 0.09, True)),
                   radius=0.12, colours=("white", "blue", "green", "yellow", "purple")),
    ObjectCategory("glasses case", ("leather", "plastic", "metal"), (_box(0.16, 0.06, 0.04),), radius=0.09),
    ObjectCategory("kettle", ("metal", "plastic"), (_cyl(0.08, 0.16), _cyl(0.05, 0.03, 0.16),
                   Shape("box", (0.012, 0.05, 0.015), (0.0, 0.0, 0.205), accent=True),
                   Shape("box", (0.035, 0.012, 0.012), (0.105, 0.0, 0.12))), radius=0.11),
    ObjectCategory("spray bottle", ("plastic",), (_cyl(0.035, 0.17), _cyl(0.015, 0.03, 0.17, True),
                   Shape("box", (0.03, 0.015, 0.02), (0.015, 0.0, 0.215), accent=True)), radius=0.06,
                   colours=("white", "blue", "green", "orange", "pink")),
)}


class UnknownAsset(KeyError):
    """A name that is not in the catalog, or a mesh file that is not installed."""


@cache
def mesh_path(asset: MeshAsset) -> Path:
    """The file of `asset` inside its installed package (never copied into the project)."""
    import importlib.util

    spec = importlib.util.find_spec(asset.package)
    if spec is None or not spec.submodule_search_locations:
        raise UnknownAsset(f"package {asset.package!r} for mesh {asset.path!r} is not installed")
    path = Path(next(iter(spec.submodule_search_locations))) / asset.path
    if not path.is_file():
        raise UnknownAsset(f"mesh {asset.path!r} not found in package {asset.package!r}")
    return path


@cache
def mesh_top_width(asset: MeshAsset, depth: float) -> float:
    """Narrowest horizontal extent, at scale 1 (metres), of the mesh's part within `depth` of its top: what
    finger tips closing `depth` under the top span (a bottle's neck, a teddy bear's head)."""
    import numpy as np
    import trimesh

    loaded = trimesh.load(str(mesh_path(asset)), force="scene")
    v = np.concatenate([g.vertices for g in loaded.dump()])
    up = "xyz".index(asset.up)
    s = asset.height / float(np.ptp(v[:, up]))
    top = v[v[:, up] > v[:, up].max() - depth / s]
    return min(float(np.ptp(top[:, a])) for a in range(3) if a != up) * s


@cache
def mesh_bounds(asset: MeshAsset) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Bounds of the mesh in the file's own axes and units (read once per process)."""
    import trimesh

    loaded = trimesh.load(str(mesh_path(asset)), force="scene")
    lo, hi = loaded.bounds
    return tuple(float(v) for v in lo), tuple(float(v) for v in hi)
