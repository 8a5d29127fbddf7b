"""Seeded procedural homes: rooms in a row, furniture against the walls, objects on the furniture.

Why look-alikes on purpose: the retrieval task is only hard (and recall only informative) when many images
look alike. Each world therefore repeats receptacle kinds (two tables, two shelves: they differ by colour,
material, size or room) and object categories (a red mug and a blue mug, two green mugs on different
furniture), so an instruction needs a referring expression to pick one.

`generate(seed, world_id, params)` is a pure function of its arguments: same seed, same spec (the random
generator is `numpy.random.default_rng(seed)` and nothing else is consulted).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from worlds import catalog
from worlds.fetch import STANDOFF, STANDOFF_RADIUS
from worlds.spec import Receptacle, Room, Wall, WorldObject, WorldSpec, validate

WALL_THICKNESS = 0.1
WALL_HEIGHT = 2.4
DOOR_WIDTH = 1.1
# Keep this much floor free in front of a door and between furniture, so the base can pass.
DOOR_CLEARANCE = 1.2
FURNITURE_GAP = 0.15
# Objects rest where a Fetch can reach them, as a person laying out a test setup would put them: within
# ARM_REACH (horizontal, metres) of a base standing STANDOFF out from an open edge of their furniture (the
# front, or an end not against a wall or a neighbour), with BASE_CLEARANCE of floor around the base.
# skills/approach.py stands the base there; its arm gets 0.85 m from the shoulder with an object in hand.
ARM_REACH = 0.8
BASE_CLEARANCE = STANDOFF_RADIUS


@dataclass(frozen=True)
class GeneratorParams:
    """Knobs of the generator; the defaults are the benchmark's (tuned so the oracles stay <= 0.5)."""

    rooms: tuple[int, int] = (1, 3)
    room_width: tuple[float, float] = (4.0, 5.5)
    room_depth: tuple[float, float] = (4.0, 5.0)
    receptacles_per_room: tuple[int, int] = (4, 6)
    repeat_kind_prob: float = 0.35  # chance a new receptacle repeats a kind already in the world
    objects_per_receptacle: tuple[int, int] = (1, 3)
    lookalike_prob: float = 0.5  # chance a new object repeats a category already in the world

    @classmethod
    def from_dict(cls, data: dict) -> GeneratorParams:
        fields = {f: tuple(v) if isinstance(v, list) else v for f, v in data.items()
                  if f in cls.__dataclass_fields__}
        return cls(**fields)


def generate(seed: int, world_id: str | None = None, params: GeneratorParams | None = None) -> WorldSpec:
    """Generate and validate the world of `seed`."""
    params = params or GeneratorParams()
    rng = np.random.default_rng(seed)
    world_id = world_id or f"w{seed:06d}"
    rooms, walls = _layout(rng, params)
    receptacles = _furnish(rng, params, rooms, walls)
    objects = _decorate(rng, params, rooms, receptacles)
    first = rooms[0]
    centre = ((first.x0 + first.x1) / 2, (first.y0 + first.y1) / 2, 0.0)
    spec = WorldSpec(world_id=world_id, seed=int(seed), rooms=tuple(rooms), walls=tuple(walls),
                     receptacles=tuple(receptacles), objects=tuple(objects), robot_start=centre,
                     meta={"generator": "procedural", "params": _params_dict(params)})
    # The robot starts on the free floor nearest the first room's centre (a large bed may cover the centre).
    from worlds.floorplan import FloorPlan

    free = FloorPlan(spec).nearest_free(centre[0], centre[1])
    if free is not None:
        spec = dataclasses.replace(spec, robot_start=(free[0], free[1], 0.0))
    return validate(spec)


def _params_dict(params: GeneratorParams) -> dict:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in params.__dict__.items()}


def _pick(rng: np.random.Generator, options) -> str:
    options = list(options)
    return options[int(rng.integers(len(options)))]


def _uniform(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    return float(rng.uniform(*lo_hi))


def _layout(rng: np.random.Generator, params: GeneratorParams) -> tuple[list[Room], list[Wall]]:
    """Rooms side by side along x (one shared depth), outer walls, inner walls with one door each."""
    n = int(rng.integers(params.rooms[0], params.rooms[1] + 1))
    depth = round(_uniform(rng, params.room_depth), 2)
    names = list(rng.permutation(catalog.ROOM_NAMES))[:n]
    t = WALL_THICKNESS
    rooms, x = [], 0.0
    wall_colours = list(rng.permutation(catalog.WALL_COLOURS))
    for i, name in enumerate(names):
        width = round(_uniform(rng, params.room_width), 2)
        floor_material, floor_colour = catalog.FLOOR_FINISHES[int(rng.integers(len(catalog.FLOOR_FINISHES)))]
        rooms.append(Room(f"room{i}", str(name), round(x + t / 2, 3), t / 2, round(x + width - t / 2, 3),
                          round(depth - t / 2, 3), floor_colour, floor_material,
                          str(wall_colours[i % len(wall_colours)])))
        x += width
    total = x
    colour = rooms[0].wall_colour
    walls = [Wall("wall_south", 0.0, 0.0, total, 0.0, t, WALL_HEIGHT, colour),
             Wall("wall_north", 0.0, depth, total, depth, t, WALL_HEIGHT, colour),
             Wall("wall_west", 0.0, 0.0, 0.0, depth, t, WALL_HEIGHT, colour),
             Wall("wall_east", total, 0.0, total, depth, t, WALL_HEIGHT, colour)]
    for i in range(1, n):
        wx = rooms[i].x0 - t / 2
        door = round(float(rng.uniform(0.6 + DOOR_WIDTH / 2, depth - 0.6 - DOOR_WIDTH / 2)), 2)
        colour = rooms[i].wall_colour
        walls.append(Wall(f"wall_{i}a", wx, 0.0, wx, door - DOOR_WIDTH / 2, t, WALL_HEIGHT, colour))
        walls.append(Wall(f"wall_{i}b", wx, door + DOOR_WIDTH / 2, wx, depth, t, WALL_HEIGHT, colour))
    return rooms, walls


def doors(rooms: list[Room] | tuple[Room, ...], walls) -> list[tuple[float, float]]:
    """Door centres (x, y) derived from the gaps between inner wall segments."""
    out = []
    by_x: dict[float, list] = {}
    for w in walls:
        if w.id.startswith("wall_") and w.id[-1] in "ab" and w.x0 == w.x1:
            by_x.setdefault(w.x0, []).append(w)
    for x, segs in by_x.items():
        segs = sorted(segs, key=lambda w: w.y0)
        for a, b in zip(segs, segs[1:], strict=False):
            out.append((x, (a.y1 + b.y0) / 2))
    return out


def _furnish(rng: np.random.Generator, params: GeneratorParams, rooms: list[Room],
             walls: list[Wall]) -> list[Receptacle]:
    door_points = doors(rooms, walls)
    placed: list[Receptacle] = []
    for room in rooms:
        n = int(rng.integers(params.receptacles_per_room[0], params.receptacles_per_room[1] + 1))
        suitable = [k.name for k in catalog.RECEPTACLE_KINDS.values() if room.name in k.rooms]
        wanted = [_pick(rng, catalog.ROOM_ANCHORS[room.name])]
        while len(wanted) < n:
            seen = [r.kind for r in placed] + wanted
            if seen and rng.random() < params.repeat_kind_prob:
                wanted.append(_pick(rng, seen))
            else:
                wanted.append(_pick(rng, suitable or list(catalog.RECEPTACLE_KINDS)))
        for kind in wanted:
            rec = _place_receptacle(rng, room, kind, len(placed), placed, door_points)
            if rec is not None:
                placed.append(rec)
    return placed


def _place_receptacle(rng: np.random.Generator, room: Room, kind_name: str, index: int,
                      placed: list[Receptacle], door_points) -> Receptacle | None:
    kind = catalog.RECEPTACLE_KINDS[kind_name]
    size = _pick(rng, catalog.SIZES)
    scale = catalog.SIZES[size]
    # Width and depth scale with size; height only a little (a large table is not taller than a small one).
    dims = (round(kind.dims[0] * scale, 3), round(kind.dims[1] * math.sqrt(scale), 3),
            round(kind.dims[2] * (1 + (scale - 1) * 0.3), 3))
    material = _pick(rng, kind.materials)
    colour = _pick(rng, catalog.MATERIALS[material].colours)
    others = [r for r in placed if r.room == room.id]
    for _ in range(40):
        side = int(rng.integers(4))  # 0 south, 1 east, 2 north, 3 west: back against that wall
        yaw = (0.0, math.pi / 2, math.pi, -math.pi / 2)[side]
        along = (room.x1 - room.x0) if side in (0, 2) else (room.y1 - room.y0)
        half_w, d = dims[0] / 2, dims[1]
        if 2 * half_w + 0.1 > along:
            continue
        t = float(rng.uniform(-along / 2 + half_w + 0.05, along / 2 - half_w - 0.05))
        cx, cy = (room.x0 + room.x1) / 2, (room.y0 + room.y1) / 2
        gap = 0.02
        if side == 0:
            pos = (cx + t, room.y0 + gap + d / 2)
        elif side == 2:
            pos = (cx + t, room.y1 - gap - d / 2)
        elif side == 1:
            pos = (room.x1 - gap - d / 2, cy + t)
        else:
            pos = (room.x0 + gap + d / 2, cy + t)
        rec = Receptacle(f"rec{index}", kind_name, room.id, colour, material, size,
                         (round(pos[0], 4), round(pos[1], 4), 0.0), yaw, dims)
        fp = rec.footprint
        grown = (fp[0] - FURNITURE_GAP, fp[1] - FURNITURE_GAP, fp[2] + FURNITURE_GAP, fp[3] + FURNITURE_GAP)
        if any(_intersects(grown, o.footprint) for o in others):
            continue
        if any(_near_rect(door, fp, DOOR_CLEARANCE) for door in door_points):
            continue
        return rec
    return None


def _intersects(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _near_rect(point, rect, dist: float) -> bool:
    dx = max(rect[0] - point[0], 0.0, point[0] - rect[2])
    dy = max(rect[1] - point[1], 0.0, point[1] - rect[3])
    return math.hypot(dx, dy) < dist


def _decorate(rng: np.random.Generator, params: GeneratorParams, rooms: list[Room],
              receptacles: list[Receptacle]) -> list[WorldObject]:
    objects: list[WorldObject] = []
    categories = list(catalog.OBJECT_CATEGORIES)
    room_of = {r.id: r for r in rooms}
    for rec in receptacles:
        n = int(rng.integers(params.objects_per_receptacle[0], params.objects_per_receptacle[1] + 1))
        on_this: list[WorldObject] = []
        for _ in range(n):
            seen = [o.category for o in objects]
            if seen and rng.random() < params.lookalike_prob:
                category = _pick(rng, seen)
            else:
                category = _pick(rng, categories)
            obj = _place_object(rng, rec, category, len(objects), on_this, room_of[rec.room], receptacles)
            if obj is not None:
                objects.append(obj)
                on_this.append(obj)
    return objects


def reachable(rec: Receptacle, lx: float, ly: float, room: Room, receptacles: list[Receptacle]) -> bool:
    """Whether an object at `rec`'s local (lx, ly) is within ARM_REACH of a free base spot by an open edge:
    level with it along the front, or at either end (the back is against the wall)."""
    w, d = rec.dims[0], rec.dims[1]
    others = [o.footprint for o in receptacles if o.id != rec.id]
    for bx, by in ((lx, d / 2 + STANDOFF), (-w / 2 - STANDOFF, ly), (w / 2 + STANDOFF, ly)):
        if math.hypot(bx - lx, by - ly) > ARM_REACH:
            continue
        x, y = rec.to_world(bx, by)
        if room.contains(x, y, BASE_CLEARANCE) and not any(_near_rect((x, y), fp, BASE_CLEARANCE) for fp in others):
            return True
    return False


def _place_object(rng: np.random.Generator, rec: Receptacle, category_name: str, index: int,
                  on_this: list[WorldObject], room: Room, receptacles: list[Receptacle]) -> WorldObject | None:
    cat = catalog.OBJECT_CATEGORIES[category_name]
    size = _pick(rng, catalog.SIZES)
    scale = catalog.SIZES[size]
    material = _pick(rng, cat.materials)
    colour = _pick(rng, cat.colours or catalog.MATERIALS[material].colours)
    x0, y0, x1, y1 = rec.surface
    r = cat.radius * scale
    if x1 - x0 < 2 * r or y1 - y0 < 2 * r:
        return None
    for _ in range(30):
        lx, ly = float(rng.uniform(x0 + r, x1 - r)), float(rng.uniform(y0 + r, y1 - r))
        if not reachable(rec, lx, ly, room, receptacles):
            continue
        x, y = rec.to_world(lx, ly)
        if all(math.dist((x, y), o.position[:2]) >= r + o.radius + 0.02 for o in on_this):
            yaw = round(float(rng.uniform(-math.pi, math.pi)), 4)
            return WorldObject(f"obj{index}", category_name, rec.room, colour, material, size, rec.id,
                               (round(x, 4), round(y, 4), round(rec.top_height, 4)), yaw, scale)
    return None
