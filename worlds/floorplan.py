"""Where the robot base can stand: an occupancy grid of a WorldSpec, reachability, and exploration waypoints.

Pure geometry over the spec (no simulator), so waypoints are the same in every process and can be checked
in tests. The grid marks walls and furniture footprints, grown by the base's radius; a waypoint is a free
cell reachable from the robot's start through the doors (4-connected flood fill).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plugins.roles.mapping import CELL, FloorGrid
from worlds.spec import WorldSpec

BASE_RADIUS = 0.42  # Fetch base radius (worlds.fetch.BASE_BODY_RADIUS: 0.28 m) plus a margin for turning in place


@dataclass(frozen=True)
class Waypoint:
    id: str
    room: str
    x: float
    y: float


class FloorPlan(FloorGrid):
    """Occupancy of the floor, grown by the base radius (the grid queries: `FloorGrid`).

    `free[i, j]` is the cell centred at (x0 + (j + 0.5) * CELL, y0 + (i + 0.5) * CELL)."""

    def __init__(self, spec: WorldSpec, radius: float = BASE_RADIUS):
        self.spec = spec
        xs = [r.x0 for r in spec.rooms] + [r.x1 for r in spec.rooms]
        ys = [r.y0 for r in spec.rooms] + [r.y1 for r in spec.rooms]
        x0, y0 = min(xs) - 0.2, min(ys) - 0.2
        nx = int(math.ceil((max(xs) + 0.2 - x0) / CELL))
        ny = int(math.ceil((max(ys) + 0.2 - y0) / CELL))
        cx = x0 + (np.arange(nx) + 0.5) * CELL
        cy = y0 + (np.arange(ny) + 0.5) * CELL
        gx, gy = np.meshgrid(cx, cy)
        inside = np.zeros(gx.shape, bool)
        for room in spec.rooms:
            inside |= (gx >= room.x0 + radius) & (gx <= room.x1 - radius) & (gy >= room.y0 + radius) & \
                (gy <= room.y1 - radius)
        blocked = np.zeros(gx.shape, bool)
        for wall in spec.walls:
            rect = (min(wall.x0, wall.x1) - wall.thickness / 2, min(wall.y0, wall.y1) - wall.thickness / 2,
                    max(wall.x0, wall.x1) + wall.thickness / 2, max(wall.y0, wall.y1) + wall.thickness / 2)
            blocked |= _near(gx, gy, rect, radius)
        for rec in spec.receptacles:
            blocked |= _near(gx, gy, rec.footprint, radius)
        # Door openings: cells between two rooms are free if no wall is near (the rooms' interiors stop
        # short of the wall line, so add the strip between them explicitly).
        for a, b in zip(spec.rooms, spec.rooms[1:], strict=False):
            strip = (gx >= a.x1 - radius) & (gx <= b.x0 + radius) & (gy >= a.y0 + radius) & \
                (gy <= a.y1 - radius)
            inside |= strip
        super().__init__(inside & ~blocked, x0, y0, tuple(spec.robot_start[:2]))

    def waypoints(self, per_room: int, min_spacing: float = 0.8) -> list[Waypoint]:
        """Up to `per_room` reachable stand points per room, spread out: the free cell nearest the room's
        centre first, then repeatedly the cell farthest from those chosen (deterministic)."""
        reach = self.reachable()
        out: list[Waypoint] = []
        gx, gy = np.meshgrid(self.cx, self.cy)
        for room in self.spec.rooms:
            mask = reach & (gx >= room.x0) & (gx <= room.x1) & (gy >= room.y0) & (gy <= room.y1)
            pts = np.stack([gx[mask], gy[mask]], axis=1)
            if len(pts) == 0:
                continue
            centre = np.array([(room.x0 + room.x1) / 2, (room.y0 + room.y1) / 2])
            chosen = [int(np.argmin(((pts - centre) ** 2).sum(1)))]
            dist = np.sqrt(((pts - pts[chosen[0]]) ** 2).sum(1))
            while len(chosen) < per_room:
                k = int(np.argmax(dist))
                if dist[k] < min_spacing:
                    break
                chosen.append(k)
                dist = np.minimum(dist, np.sqrt(((pts - pts[k]) ** 2).sum(1)))
            for n, k in enumerate(chosen):
                out.append(Waypoint(f"{room.id}p{n}", room.id, round(float(pts[k, 0]), 3),
                                    round(float(pts[k, 1]), 3)))
        return out


def _near(gx: np.ndarray, gy: np.ndarray, rect, radius: float) -> np.ndarray:
    dx = np.maximum(np.maximum(rect[0] - gx, 0.0), gx - rect[2])
    dy = np.maximum(np.maximum(rect[1] - gy, 0.0), gy - rect[3])
    return dx * dx + dy * dy < radius * radius
