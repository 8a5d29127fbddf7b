"""WorldSpec: a home as plain data (JSON, schema-versioned), and the checks that make it buildable.

A world is data plus one registered env that builds any WorldSpec (worlds/env.py). The spec holds ground
truth for everything later steps need without the simulator: captions and instructions (attributes of each
entity), exploration (room rectangles, furniture footprints) and skills (receptacle surfaces).

Frames: world x/y on the floor, z up, metres. A receptacle's `position` is the floor point under the
centre of its footprint and `yaw` is a multiple of pi/2 (furniture stands against walls); its local +y
points away from the wall into the room. An object's `position` is the centre of its bottom, resting on
the top surface of the receptacle named by `on`.

`validate(spec)` raises `WorldSpecError` (a `WorldError`) whose message names the entity and the problem.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from typing import Any

from plugins.roles.worlds import WorldError
from worlds import catalog

SCHEMA = 1
KIND = "fetchcarry-world"


class WorldSpecError(WorldError):
    """The WorldSpec is not buildable; the message names the entity and what is wrong."""


@dataclass(frozen=True)
class Room:
    id: str
    name: str
    x0: float
    y0: float
    x1: float
    y1: float
    floor_colour: str
    floor_material: str
    wall_colour: str

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        return self.x0 + margin <= x <= self.x1 - margin and self.y0 + margin <= y <= self.y1 - margin


@dataclass(frozen=True)
class Wall:
    """An axis-aligned wall segment (centre line from (x0, y0) to (x1, y1))."""

    id: str
    x0: float
    y0: float
    x1: float
    y1: float
    thickness: float
    height: float
    colour: str


@dataclass(frozen=True)
class Receptacle:
    id: str
    kind: str
    room: str
    colour: str
    material: str
    size: str
    position: tuple[float, float, float]
    yaw: float
    dims: tuple[float, float, float]  # width (local x), depth (local y), height, after size scaling

    @property
    def top_height(self) -> float:
        """Height of the surface objects rest on."""
        return self.dims[2] * catalog.RECEPTACLE_KINDS[self.kind].surface_z

    @property
    def footprint(self) -> tuple[float, float, float, float]:
        """Axis-aligned floor rectangle (x0, y0, x1, y1) covered by the receptacle."""
        w, d = self.dims[0], self.dims[1]
        if _quarter_turns(self.yaw) % 2:
            w, d = d, w
        x, y = self.position[0], self.position[1]
        return (x - w / 2, y - d / 2, x + w / 2, y + d / 2)

    def to_world(self, lx: float, ly: float) -> tuple[float, float]:
        """A point in the receptacle's local floor frame (metres) in world coordinates."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return (self.position[0] + c * lx - s * ly, self.position[1] + s * lx + c * ly)

    def to_local(self, x: float, y: float) -> tuple[float, float]:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        dx, dy = x - self.position[0], y - self.position[1]
        return (c * dx + s * dy, -s * dx + c * dy)

    @property
    def surface(self) -> tuple[float, float, float, float]:
        """Usable top rectangle in the local frame, metres (x0, y0, x1, y1)."""
        fx0, fy0, fx1, fy1 = catalog.RECEPTACLE_KINDS[self.kind].surface
        w, d = self.dims[0], self.dims[1]
        return (fx0 * w, fy0 * d, fx1 * w, fy1 * d)

    def surface_corners(self) -> list[tuple[float, float]]:
        x0, y0, x1, y1 = self.surface
        return [self.to_world(x, y) for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1))]


@dataclass(frozen=True)
class WorldObject:
    id: str
    category: str
    room: str
    colour: str
    material: str
    size: str
    on: str
    position: tuple[float, float, float]
    yaw: float
    scale: float

    @property
    def radius(self) -> float:
        return catalog.OBJECT_CATEGORIES[self.category].radius * self.scale

    @property
    def height(self) -> float:
        return catalog.OBJECT_CATEGORIES[self.category].height * self.scale

    @property
    def grip_width(self) -> float:
        """Narrowest horizontal extent: the span a top-down parallel grasp must close around."""
        return catalog.OBJECT_CATEGORIES[self.category].grip_width * self.scale

    @property
    def rim(self) -> float:
        """A vessel's wall thickness (0: no vessel): what fingers pinch where the whole is too wide."""
        return catalog.OBJECT_CATEGORIES[self.category].rim * self.scale

    def fits(self, opening: float) -> bool:
        """Some grasp of a parallel gripper opening `opening` holds it: closed across it (or its top part),
        or pinching a vessel's wall (a plate's rim, one side of a bowl), or, for a flat one (a book), across its
        thickness at its support's edge (`worlds.fetch.FLAT_MAX`)."""
        from worlds.fetch import FLAT_MAX

        return self.grip_width <= opening or 0.0 < self.rim <= opening or self.height <= min(FLAT_MAX, opening)


@dataclass(frozen=True)
class WorldSpec:
    world_id: str
    seed: int
    rooms: tuple[Room, ...]
    walls: tuple[Wall, ...]
    receptacles: tuple[Receptacle, ...]
    objects: tuple[WorldObject, ...]
    robot_start: tuple[float, float, float]  # x, y, yaw
    meta: dict[str, Any] = field(default_factory=dict)

    # -- lookups -------------------------------------------------------------------------------------
    def room(self, room_id: str) -> Room:
        return {r.id: r for r in self.rooms}[room_id]

    def receptacle(self, rec_id: str) -> Receptacle:
        return {r.id: r for r in self.receptacles}[rec_id]

    def object(self, obj_id: str) -> WorldObject:
        return {o.id: o for o in self.objects}[obj_id]

    def entity_ids(self) -> list[str]:
        """Objects and receptacles, in a fixed order; index + 1 is the entity's segmentation label."""
        return [r.id for r in self.receptacles] + [o.id for o in self.objects]

    def seg_ids(self) -> dict[str, int]:
        return {eid: i + 1 for i, eid in enumerate(self.entity_ids())}

    # -- JSON ----------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "schema": SCHEMA, "kind": KIND, "world_id": self.world_id, "seed": self.seed,
            "rooms": [dataclasses.asdict(r) for r in self.rooms],
            "walls": [dataclasses.asdict(w) for w in self.walls],
            "receptacles": [dataclasses.asdict(r) for r in self.receptacles],
            "objects": [dataclasses.asdict(o) for o in self.objects],
            "robot_start": list(self.robot_start),
            "meta": self.meta,
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1, sort_keys=True)

    @classmethod
    def from_dict(cls, data: Any) -> WorldSpec:
        """Parse (not validate: call `validate`). Missing or mistyped fields are a `WorldSpecError`."""
        if not isinstance(data, dict):
            raise WorldSpecError(f"world spec: expected a JSON object, got {type(data).__name__}")
        if data.get("schema") != SCHEMA or data.get("kind") != KIND:
            raise WorldSpecError(f"world spec: expected kind {KIND!r} schema {SCHEMA}, got kind "
                                 f"{data.get('kind')!r} schema {data.get('schema')!r}")
        try:
            return cls(
                world_id=str(data["world_id"]), seed=int(data["seed"]),
                rooms=tuple(_build(Room, r, "room") for r in data["rooms"]),
                walls=tuple(_build(Wall, w, "wall") for w in data["walls"]),
                receptacles=tuple(_build(Receptacle, r, "receptacle", tuples=("position", "dims"))
                                  for r in data["receptacles"]),
                objects=tuple(_build(WorldObject, o, "object", tuples=("position",))
                              for o in data["objects"]),
                robot_start=tuple(float(v) for v in data["robot_start"]),
                meta=dict(data.get("meta", {})),
            )
        except KeyError as exc:
            raise WorldSpecError(f"world spec: missing field {exc.args[0]!r}") from None
        except (TypeError, ValueError) as exc:
            raise WorldSpecError(f"world spec: malformed ({exc})") from None

    @classmethod
    def from_json(cls, text: str) -> WorldSpec:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise WorldSpecError(f"world spec: bad JSON ({exc})") from None
        return cls.from_dict(data)


def _build(cls, data: dict[str, Any], what: str, tuples: tuple[str, ...] = ()):
    names = {f.name for f in dataclasses.fields(cls)}
    if not isinstance(data, dict):
        raise WorldSpecError(f"world spec: each {what} must be an object, got {data!r}")
    missing = sorted(names - set(data))
    if missing:
        raise WorldSpecError(f"world spec: {what} {data.get('id', '?')!r} is missing {', '.join(missing)}")
    values = {k: (tuple(float(x) for x in data[k]) if k in tuples else data[k]) for k in names}
    return cls(**values)


def _quarter_turns(yaw: float) -> int:
    return round(yaw / (math.pi / 2)) % 4


def _overlap(a: tuple[float, float, float, float], b: tuple[float, float, float, float], tol: float) -> bool:
    return a[0] < b[2] - tol and b[0] < a[2] - tol and a[1] < b[3] - tol and b[1] < a[3] - tol


# -- validation --------------------------------------------------------------------------------------
SURFACE_TOL = 0.01  # metres an object's bottom may sit off its receptacle's top
OVERLAP_TOL = 0.005
ROBOT_CLEARANCE = 0.3  # Fetch's base radius (about 0.28 m): the start pose must not touch furniture


def validate(spec: WorldSpec) -> WorldSpec:
    """Check that `spec` names known assets and is physically consistent; return it unchanged."""
    ids = [r.id for r in spec.rooms] + [w.id for w in spec.walls] + spec.entity_ids()
    dupes = sorted({i for i in ids if ids.count(i) > 1})
    if dupes:
        raise WorldSpecError(f"world {spec.world_id}: duplicate ids {', '.join(dupes)}")
    if not spec.rooms:
        raise WorldSpecError(f"world {spec.world_id}: no rooms")
    rooms = {r.id: r for r in spec.rooms}
    for room in spec.rooms:
        _known(room.floor_colour, catalog.COLOURS, f"room {room.id} floor colour")
        _known(room.floor_material, catalog.MATERIALS, f"room {room.id} floor material")
        _known(room.wall_colour, catalog.COLOURS, f"room {room.id} wall colour")
        if room.x1 - room.x0 < 1.5 or room.y1 - room.y0 < 1.5:
            raise WorldSpecError(f"room {room.id}: smaller than 1.5 m x 1.5 m")
    for wall in spec.walls:
        _known(wall.colour, catalog.COLOURS, f"wall {wall.id} colour")
        if wall.x0 != wall.x1 and wall.y0 != wall.y1:
            raise WorldSpecError(f"wall {wall.id}: not axis-aligned")
    for rec in spec.receptacles:
        what = f"receptacle {rec.id}"
        _known(rec.kind, catalog.RECEPTACLE_KINDS, f"{what} kind (unknown asset)")
        _known(rec.colour, catalog.COLOURS, f"{what} colour")
        _known(rec.material, catalog.MATERIALS, f"{what} material")
        _known(rec.size, catalog.SIZES, f"{what} size")
        _known(rec.room, rooms, f"{what} room")
        turns = rec.yaw / (math.pi / 2)
        if abs(turns - round(turns)) > 1e-3:
            raise WorldSpecError(f"{what}: yaw {rec.yaw} is not a multiple of pi/2")
        if min(rec.dims) <= 0:
            raise WorldSpecError(f"{what}: non-positive dims {rec.dims}")
        fx0, fy0, fx1, fy1 = rec.footprint
        room = rooms[rec.room]
        if not (room.contains(fx0, fy0, -OVERLAP_TOL) and room.contains(fx1, fy1, -OVERLAP_TOL)):
            raise WorldSpecError(f"{what}: footprint {tuple(round(v, 2) for v in rec.footprint)} "
                                 f"is outside room {room.id}")
    recs = list(spec.receptacles)
    for i, a in enumerate(recs):
        for b in recs[i + 1:]:
            if _overlap(a.footprint, b.footprint, OVERLAP_TOL):
                raise WorldSpecError(f"overlapping furniture: receptacle {a.id} ({a.kind}) and "
                                     f"{b.id} ({b.kind})")
    by_id = {r.id: r for r in recs}
    for obj in spec.objects:
        what = f"object {obj.id}"
        _known(obj.category, catalog.OBJECT_CATEGORIES, f"{what} category (unknown asset)")
        _known(obj.colour, catalog.COLOURS, f"{what} colour")
        _known(obj.material, catalog.MATERIALS, f"{what} material")
        _known(obj.size, catalog.SIZES, f"{what} size")
        mesh = catalog.OBJECT_CATEGORIES[obj.category].mesh
        if mesh is not None:
            try:
                catalog.mesh_path(mesh)
            except catalog.UnknownAsset as exc:
                raise WorldSpecError(f"{what}: unknown asset: {exc.args[0]}") from None
        rec = by_id.get(obj.on)
        if rec is None:
            raise WorldSpecError(f"{what}: not on a surface (receptacle {obj.on!r} does not exist)")
        lx, ly = rec.to_local(obj.position[0], obj.position[1])
        sx0, sy0, sx1, sy1 = rec.surface
        tol = OVERLAP_TOL
        if not (sx0 - tol <= lx <= sx1 + tol and sy0 - tol <= ly <= sy1 + tol):
            raise WorldSpecError(f"{what}: not on a surface (outside the top of {rec.id})")
        if abs(obj.position[2] - rec.top_height) > SURFACE_TOL:
            raise WorldSpecError(f"{what}: not on a surface (bottom at z={obj.position[2]:.3f}, top of "
                                 f"{rec.id} at z={rec.top_height:.3f})")
        if obj.room != rec.room:
            raise WorldSpecError(f"{what}: room {obj.room} differs from its receptacle's room {rec.room}")
    sx, sy = spec.robot_start[0], spec.robot_start[1]
    if not any(r.contains(sx, sy) for r in spec.rooms):
        raise WorldSpecError(f"world {spec.world_id}: robot start ({sx:.2f}, {sy:.2f}) is in no room")
    for rec in recs:
        fx0, fy0, fx1, fy1 = rec.footprint
        c = ROBOT_CLEARANCE
        if fx0 - c < sx < fx1 + c and fy0 - c < sy < fy1 + c:
            raise WorldSpecError(f"world {spec.world_id}: robot start ({sx:.2f}, {sy:.2f}) is inside or "
                                 f"against receptacle {rec.id} ({rec.kind})")
    objs = list(spec.objects)
    for i, a in enumerate(objs):
        for b in objs[i + 1:]:
            if a.on == b.on and math.dist(a.position[:2], b.position[:2]) < a.radius + b.radius - OVERLAP_TOL:
                raise WorldSpecError(f"overlapping objects: {a.id} ({a.category}) and {b.id} ({b.category})")
    return spec


def _known(name: str, table: dict[str, Any], what: str) -> None:
    if name not in table:
        raise WorldSpecError(f"{what}: {name!r} is not known; known: {', '.join(sorted(table))}")
