"""The `oracle-spec` mapper: the robot's map read from the simulator's blueprint (ground truth).

The world's spec knows every wall and piece of furniture exactly: surfaces are its receptacles (their ids,
true tops and footprints), the arm's boxes the catalog's parts, the floor grid the spec's `FloorPlan` (walls
and footprints grown by the base radius exactly, not by cells). It stands for a perfect map, to measure what
the `rgbd` map costs on the same episodes; no default pipeline uses it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from plugins.roles.mapping import FREE, OCCUPIED, Box, FloorGrid, Occupancy, RobotMap, Surface
from plugins.rotations import yaw_quat
from plugins.types import ContractError, Exploration
from worlds.floorplan import FloorPlan


class SpecMap(RobotMap):
    """A RobotMap whose floor grids are the spec's exact `FloorPlan`s (not cells grown from occupancy)."""

    spec: Any = None

    def floor_plan(self, radius: float) -> FloorGrid:
        cache = self.__dict__.setdefault("_plans", {})
        if radius not in cache:
            cache[radius] = FloorPlan(self.spec, radius=radius)
        return cache[radius]


def spec_boxes(spec) -> list[Box]:
    """Every box of every receptacle (named `<receptacle id>_<part>`) and of the walls."""
    from worlds import catalog

    out = []
    for rec in spec.receptacles:
        kind = catalog.RECEPTACLE_KINDS[rec.kind]
        w, d, h = rec.dims
        c, s = math.cos(rec.yaw), math.sin(rec.yaw)
        q = yaw_quat(rec.yaw)
        for k, part in enumerate(kind.parts):
            lx, ly, lz = part.centre[0] * w, part.centre[1] * d, part.centre[2] * h
            centre = (rec.position[0] + c * lx - s * ly, rec.position[1] + s * lx + c * ly, lz)
            size = tuple(2 * max(half * dim, 0.005) for half, dim in zip(part.half, (w, d, h), strict=True))
            out.append(Box(f"{rec.id}_{k}", size, centre, q))
    for wall in spec.walls:
        length = math.hypot(wall.x1 - wall.x0, wall.y1 - wall.y0) + wall.thickness
        along_x = wall.y0 == wall.y1
        size = (length, wall.thickness, wall.height) if along_x else (wall.thickness, length, wall.height)
        out.append(Box(wall.id, size, ((wall.x0 + wall.x1) / 2, (wall.y0 + wall.y1) / 2, wall.height / 2)))
    return out


class OracleSpecMapper:
    """Builds the map from `world.spec` (module docstring). Not stored: it takes milliseconds."""

    stored = False

    def __init__(self, config: dict[str, Any] | None = None):
        self.config = dict(config or {})

    def build(self, exploration: Exploration, world: Any) -> RobotMap:
        spec = getattr(world, "spec", None)
        if spec is None:
            raise ContractError("mapper oracle-spec needs a world with a spec (a generated home)")
        return spec_map(spec)


def spec_map(spec) -> SpecMap:
    """The oracle map of a spec alone (no world loaded): what `OracleSpecMapper.build` returns."""
    plan = FloorPlan(spec, radius=0.0)
    cells = np.where(plan.free, FREE, OCCUPIED).astype(np.int8)
    surfaces = tuple(Surface(r.id, r.top_height, r.footprint, tuple(r.surface_corners()))
                     for r in spec.receptacles)
    m = SpecMap("oracle-spec", Occupancy(cells, plan.x0, plan.y0), surfaces, tuple(spec_boxes(spec)),
                tuple(spec.robot_start[:2]))
    object.__setattr__(m, "spec", spec)
    return m
