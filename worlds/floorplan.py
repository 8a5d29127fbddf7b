"""Where the robot base can stand: an occupancy grid of a WorldSpec, reachability, and exploration waypoints.

Pure geometry over the spec (no simulator), so waypoints are the same in every process and can be checked
in tests. The grid marks walls and furniture footprints, grown by the base's radius; a waypoint is a free
cell reachable from the robot's start through the doors (4-connected flood fill).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from worlds.spec import WorldSpec

CELL = 0.05  # metres
BASE_RADIUS = 0.42  # Fetch base radius (~0.28 m) plus a margin for turning in place


@dataclass(frozen=True)
class Waypoint:
    id: str
    room: str
    x: float
    y: float


class FloorPlan:
    """Occupancy of the floor, grown by the base radius.

    `free[i, j]` is the cell centred at (x0 + (j + 0.5) * CELL, y0 + (i + 0.5) * CELL)."""

    def __init__(self, spec: WorldSpec, radius: float = BASE_RADIUS):
        self.spec = spec
        xs = [r.x0 for r in spec.rooms] + [r.x1 for r in spec.rooms]
        ys = [r.y0 for r in spec.rooms] + [r.y1 for r in spec.rooms]
        self.x0, self.y0 = min(xs) - 0.2, min(ys) - 0.2
        self.nx = int(math.ceil((max(xs) + 0.2 - self.x0) / CELL))
        self.ny = int(math.ceil((max(ys) + 0.2 - self.y0) / CELL))
        cx = self.x0 + (np.arange(self.nx) + 0.5) * CELL
        cy = self.y0 + (np.arange(self.ny) + 0.5) * CELL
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
        self.free = inside & ~blocked
        self.cx, self.cy = cx, cy

    def cell(self, x: float, y: float) -> tuple[int, int]:
        return int((y - self.y0) / CELL), int((x - self.x0) / CELL)

    def is_free(self, x: float, y: float) -> bool:
        i, j = self.cell(x, y)
        return 0 <= i < self.ny and 0 <= j < self.nx and bool(self.free[i, j])

    def reachable(self, start: tuple[float, float] | None = None) -> np.ndarray:
        """Cells reachable from `start` (default: the spec's robot start, or the nearest free cell)."""
        sx, sy = start or self.spec.robot_start[:2]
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
