"""Role `mapper`: the robot's own map of a home, built once per world from its exploration.

What the skills plan on: the navigator's floor grid, the furniture tops the grasper and placer reach into,
and the obstacle boxes the arm planner keeps clear of. A mapper gets the world's `Exploration` (RGB-D
images with camera and base poses, nothing else) and returns a `RobotMap`. The default `rgbd` builds it from
those images alone; `oracle-spec` reads the simulator's blueprint (the world's spec: true furniture poses
and sizes) and is kept to measure what a perfect map is worth, never as the only option.

The map is plain data (JSON, schema-versioned): the world host stores it beside the exploration, keyed by
the mapper, its config and the exploration it was built from, and rebuilds it when that key changes or the
file is missing or unreadable (orchestrator/hosts.py).

Frames: world x/y on the floor, z up, metres (as the camera poses). Surfaces have map-local ids (`s0`, `s1`,
...; `oracle-spec` uses the spec's receptacle ids): nothing in a map names a simulator entity the robot was
not told about.
"""

from __future__ import annotations

import base64
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from plugins.markers import hookspec
from plugins.provided import Provided
from plugins.types import ContractError, Exploration

SCHEMA = 1
CELL = 0.05  # metres: the floor grid's cells
UNKNOWN, FREE, OCCUPIED = -1, 0, 1


@dataclass(frozen=True)
class Surface:
    """A horizontal top things can stand on, and the furniture body under it.

    - `top_height`: metres above the floor;
    - `footprint`: (x0, y0, x1, y1) the axis-aligned floor rectangle of the furniture that holds the top
      (where the base stands off from, and whose sides an object may be dragged over);
    - `polygon`: the top's outline as seen, counter-clockwise (x, y) corners (a convex hull).
    """

    id: str
    top_height: float
    footprint: tuple[float, float, float, float]
    polygon: tuple[tuple[float, float], ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "top_height": self.top_height, "footprint": list(self.footprint),
                "polygon": [list(p) for p in self.polygon]}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Surface:
        return cls(str(d["id"]), float(d["top_height"]), tuple(float(v) for v in d["footprint"]),
                   tuple((float(p[0]), float(p[1])) for p in d.get("polygon", ())))


@dataclass(frozen=True)
class Box:
    """An obstacle box for the arm planner: `name` starts with `<surface id>_` when it is part of that
    surface's furniture (a sofa's back rising over its seat), else it is another obstacle (a wall)."""

    name: str
    size: tuple[float, float, float]  # full extents, metres
    centre: tuple[float, float, float]
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)  # w, x, y, z

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "size": list(self.size), "centre": list(self.centre), "quat": list(self.quat)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Box:
        return cls(str(d["name"]), tuple(float(v) for v in d["size"]), tuple(float(v) for v in d["centre"]),
                   tuple(float(v) for v in d.get("quat", (1.0, 0.0, 0.0, 0.0))))


class FloorGrid:
    """Where the base centre may be: `free[i, j]` for the cell centred at (x0 + (j + .5) CELL, y0 + (i + .5)
    CELL). The navigator's A* and the stand-off search read it (skills/navigation.py, skills/approach.py)."""

    def __init__(self, free: np.ndarray, x0: float, y0: float, start: tuple[float, float] | None = None):
        self.free = np.asarray(free, dtype=bool)
        self.ny, self.nx = self.free.shape
        self.x0, self.y0 = float(x0), float(y0)
        self.cx = self.x0 + (np.arange(self.nx) + 0.5) * CELL
        self.cy = self.y0 + (np.arange(self.ny) + 0.5) * CELL
        self.start = start

    def cell(self, x: float, y: float) -> tuple[int, int]:
        return int((y - self.y0) / CELL), int((x - self.x0) / CELL)

    def is_free(self, x: float, y: float) -> bool:
        i, j = self.cell(x, y)
        return 0 <= i < self.ny and 0 <= j < self.nx and bool(self.free[i, j])

    def reachable(self, start: tuple[float, float] | None = None) -> np.ndarray:
        """Cells reachable (4-connected) from `start` (default: `self.start`, else the grid's middle)."""
        sx, sy = start or self.start or (float(self.cx[self.nx // 2]), float(self.cy[self.ny // 2]))
        i0, j0 = self._nearest_free(sx, sy)
        seen = np.zeros_like(self.free)
        if i0 < 0:
            return seen
        seen[i0, j0] = True
        queue = deque([(i0, j0)])
        while queue:
            i, j = queue.popleft()
            for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                a, b = i + di, j + dj
                if 0 <= a < self.ny and 0 <= b < self.nx and self.free[a, b] and not seen[a, b]:
                    seen[a, b] = True
                    queue.append((a, b))
        return seen

    def nearest_free(self, x: float, y: float) -> tuple[float, float] | None:
        """Centre of the free cell nearest to (x, y), or None when nothing is free."""
        i, j = self._nearest_free(x, y)
        if i < 0:
            return None
        return round(float(self.cx[j]), 3), round(float(self.cy[i]), 3)

    def _nearest_free(self, x: float, y: float) -> tuple[int, int]:
        idx = np.argwhere(self.free)
        if len(idx) == 0:
            return -1, -1
        i, j = self.cell(x, y)
        k = int(np.argmin((idx[:, 0] - i) ** 2 + (idx[:, 1] - j) ** 2))
        return int(idx[k, 0]), int(idx[k, 1])


@dataclass(frozen=True)
class Occupancy:
    """The floor as the robot knows it: `cells[i, j]` is UNKNOWN, FREE or OCCUPIED (something between the
    floor and the robot's height stands there), cell (i, j) centred as in `FloorGrid`."""

    cells: np.ndarray  # int8, ny x nx
    x0: float
    y0: float

    def free_for(self, radius: float, start: tuple[float, float] | None = None) -> FloorGrid:
        """The cells where a base of `radius` fits: FREE, and no OCCUPIED or UNKNOWN cell nearer than
        `radius` (centre to cell edge). Unknown counts as blocked: the robot only drives where it saw floor."""
        from scipy import ndimage

        blocked = self.cells != FREE
        if not blocked.any():
            return FloorGrid(np.ones_like(blocked), self.x0, self.y0, start)
        dist = ndimage.distance_transform_edt(~blocked) * CELL  # centre to centre of the nearest blocked cell
        return FloorGrid(dist > radius + CELL / 2, self.x0, self.y0, start)

    def to_dict(self) -> dict[str, Any]:
        cells = np.ascontiguousarray(self.cells, dtype=np.int8)
        return {"x0": self.x0, "y0": self.y0, "cell": CELL, "shape": list(cells.shape),
                "cells": base64.b64encode(cells.tobytes()).decode("ascii")}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Occupancy:
        if abs(float(d.get("cell", CELL)) - CELL) > 1e-9:
            raise ContractError(f"occupancy cell {d.get('cell')!r} m; this version reads {CELL} m cells")
        shape = tuple(int(v) for v in d["shape"])
        cells = np.frombuffer(base64.b64decode(d["cells"]), dtype=np.int8)
        if cells.size != shape[0] * shape[1]:
            raise ContractError(f"occupancy holds {cells.size} cells, shape says {shape}")
        return cls(cells.reshape(shape).copy(), float(d["x0"]), float(d["y0"]))


@dataclass(frozen=True)
class RobotMap:
    """What a mapper returns and the skills plan on. `source` names the mapper; `start` is where the robot
    stood first in the exploration (the floor grid's reachability is counted from there)."""

    source: str
    occupancy: Occupancy
    surfaces: tuple[Surface, ...]
    boxes: tuple[Box, ...]
    start: tuple[float, float] | None = None
    stats: dict[str, Any] = field(default_factory=dict)

    # -- what the skills ask ----------------------------------------------------------------------------
    @property
    def receptacles(self) -> tuple[Surface, ...]:
        """The surfaces (the name the skills' furniture code reads, as a spec's receptacles)."""
        return self.surfaces

    def receptacle(self, surface_id: str) -> Surface:
        for s in self.surfaces:
            if s.id == surface_id:
                return s
        raise KeyError(f"the map has no surface {surface_id!r}")

    def floor_plan(self, radius: float) -> FloorGrid:
        """Where a base of `radius` fits (cached per radius: the grid is immutable)."""
        cache = self.__dict__.setdefault("_plans", {})
        if radius not in cache:
            cache[radius] = self.occupancy.free_for(radius, self.start)
        return cache[radius]

    # -- files ------------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {"schema": SCHEMA, "kind": "fetchcarry-map", "source": self.source,
                "occupancy": self.occupancy.to_dict(), "surfaces": [s.to_dict() for s in self.surfaces],
                "boxes": [b.to_dict() for b in self.boxes],
                "start": list(self.start) if self.start is not None else None, "stats": self.stats}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RobotMap:
        """Raises ContractError for anything that is not a map of this schema (a corrupt or foreign file)."""
        if not isinstance(d, dict) or d.get("kind") != "fetchcarry-map":
            raise ContractError("not a fetchcarry map")
        if d.get("schema") != SCHEMA:
            raise ContractError(f"map schema {d.get('schema')!r}; this version reads {SCHEMA}")
        try:
            start = d.get("start")
            return cls(str(d["source"]), Occupancy.from_dict(d["occupancy"]),
                       tuple(Surface.from_dict(s) for s in d["surfaces"]),
                       tuple(Box.from_dict(b) for b in d["boxes"]),
                       (float(start[0]), float(start[1])) if start else None, dict(d.get("stats") or {}))
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise ContractError(f"malformed map: {exc!r:.120}") from None


class Mapper(Protocol):
    def build(self, exploration: Exploration, world: Any) -> RobotMap:
        """The map of the world `exploration` was taken in. Only `oracle-*` mappers may read `world` (the
        simulator and its spec); every other mapper builds from the exploration's images alone."""


@hookspec
def fetchcarry_mappers() -> list[Provided]:
    """Offer mappers: `Provided(name, factory)` where `factory(config)` returns a `Mapper`."""


def map_of(world: Any) -> RobotMap:
    """The robot map the world host installed on `world` (`world.robot_map`) before the skills run."""
    found = getattr(world, "robot_map", None)
    if not isinstance(found, RobotMap):
        raise ContractError("no robot map on this world: the world host builds one with the episode's mapper "
                            "(role `mapper`) before navigating; a script calling skills directly sets "
                            "`world.robot_map = mapper.build(exploration, world)`")
    return found
