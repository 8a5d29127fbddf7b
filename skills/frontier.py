"""The spec-free explorer (plugin `frontier`): Fetch explores a home from its own head camera alone.

`WaypointExplorer` (worlds/explore.py) plans its sweep points from the spec's rooms and its close views from
the spec's furniture. This one reads no spec: it starts where the robot stands and repeats

1. **sweep**: `headings` x `tilts` head-camera RGB-D images turning in place (the same camera, image files and
   records as `WaypointExplorer`'s room sweeps);
2. **map**: every depth image is back-projected with its camera pose into one cloud, and the floor grid is
   read from it (skills/mapping_rgbd.py `image_cloud`, `floor_cells`: 5 cm cells, FREE where floor was seen,
   OCCUPIED where something stands, UNKNOWN otherwise);
3. **choose the next stand point**: a frontier is seen floor next to unknown floor (Yamauchi's frontiers).
   Hidden floor is no frontier: unknown pockets smaller than `hole` m² (behind a sofa, between a cabinet and
   the wall), and frontier cells within `looked` of an earlier sweep point (it stood by and saw no floor
   there); a frontier shorter than `min_frontier` metres is noise. The grid it plans on has the speckle of
   unseen cells inside seen floor filled (`filled`). For each frontier, the stand point is the cell
   where the base fits (radius `BASE_RADIUS`, the navigator's; unknown counts as blocked), reachable from
   here, at least `min_spacing` from every earlier sweep point and at most `reach` from the frontier, nearest
   the frontier; the frontier with the most length per metre driven (shortest path on the grid) wins;
   with no frontier left, a grid over the seen floor: the reachable cell farthest from every sweep point,
   while that is over `cover` metres (a room seen from one point is seen small and partly hidden); the base
   goes there (teleported, as `WaypointExplorer` places it)

until neither is left, `max_sweeps` sweeps are done or another sweep would leave fewer than `close_reserve`
images of `max_images`. Then it finds the horizontal surfaces in the cloud (`find_surfaces`, `open_from_above`:
furniture tops, as the `rgbd` mapper does) and takes up to `close_views` close views of each, as
`WaypointExplorer` does of each receptacle's top: aim points spread along the top's long axis (its cells'
principal axis) 5 cm above it; the base on the free reachable cell nearest each aim point (at most
`VIEW_REACH` from it, `MIN_SPACING` from that surface's other views), facing it, the head tilted so the optical
axis meets it (`aim_tilt`). First views of every surface come before second views, so a budget cut drops the
extra views, not whole surfaces.

What it assumes (as the `rgbd` mapper): a flat floor at z = 0, static furniture, and the robot's base pose
(the one localisation assumption). Deterministic given the world: renders, the grid and every choice are.

Image ids: sweeps `<world_id>_fp<n>_h<heading>_t<tilt index>` (waypoint `fp<n>`, the n-th stand point;
`parse_image_id` reads room "f": the robot knows no rooms, `meta.room` is None); close views
`<world_id>_<surface id>_c<n>` (`meta.surface`: the explorer's own surface id `s<k>`, `meta.receptacle` None:
no simulator entity is named). Files and ground-truth labels as worlds/explore.py (`Shooter`, `publish`);
`exploration.json` adds `explored`: the stand points, the surfaces it looked at and why it stopped.

Cache key: the world's id, the config and the camera size (no spec to hash): a rerun returns the stored
exploration without rendering. Two different worlds under one id in one cache folder are not told apart.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections import deque
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage

from plugins.roles.explore import ExplorationError
from plugins.roles.mapping import CELL, FREE, UNKNOWN, Occupancy
from plugins.rotations import wrap_angle
from plugins.types import ContractError, Exploration, ImageRecord, Pose2D
from skills.mapping_rgbd import (
    SURFACE_CELL,
    RgbdMapConfig,
    find_surfaces,
    floor_cells,
    image_cloud,
    open_from_above,
)
from worlds.explore import (
    AIM_ABOVE_TOP,
    SCHEMA,
    Shooter,
    aim_tilt,
    explored_before,
    hash_unit,
    head_geometry,
    publish,
    spaced_spot,
)
from worlds.floorplan import BASE_RADIUS

VIEW_REACH = 1.5  # metres: a close view's base at most this far from its aim point (else it is no close view)


@dataclass(frozen=True)
class FrontierConfig:
    """How much it looks: at most `max_sweeps` sweeps of `headings` x len(`tilts`) images, and up to
    `close_views` close views per surface found, all within `max_images` (sweeps stop `close_reserve` short)."""

    headings: int = 10
    tilts: tuple[float, ...] = (0.0, 0.3, 0.6)  # head tilt (radians, down positive)
    max_sweeps: int = 9
    close_views: int = 3  # per surface, 0: sweeps only
    max_images: int = 360
    close_reserve: int = 60  # images of max_images the sweeps leave for close views
    min_spacing: float = 1.0  # metres between two sweep points
    min_frontier: float = 0.4  # metres of frontier worth a drive
    hole: float = 0.25  # m²: unknown pockets smaller than this are no frontier
    reach: float = 2.0  # metres: a stand point at most this far from its frontier
    looked: float = 0.8  # metres: unknown floor this near a sweep point is hidden, not unexplored
    cover: float = 2.2  # metres: with no frontier left, sweep again where the base is farther than this from
    #                     every sweep point (a room seen from one point is seen small and partly hidden)
    stride: int = 4  # depth pixels each way for the floor grid while exploring (the mapper's is 3)
    surface_stride: int = 2  # ... for the surfaces: tops against a far wall are seen at a grazing angle

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FrontierConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known - {"dataset"})
        if unknown:
            raise ContractError(f"explorer frontier: unknown config {', '.join(unknown)}; known: "
                                f"{', '.join(sorted(known | {'dataset'}))}")
        values = {k: v for k, v in data.items() if k in known}
        if "tilts" in values:
            values["tilts"] = tuple(float(t) for t in values["tilts"])
        out = cls(**values)
        if min(out.headings, len(out.tilts), out.max_sweeps, out.stride, out.surface_stride) < 1:
            raise ContractError("explorer frontier: headings, tilts, max_sweeps and strides must be >= 1")
        return out

    def to_dict(self) -> dict[str, Any]:
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v) for f in fields(self)}


def cache_key(world_id: str, config: FrontierConfig, camera_size: int) -> str:
    blob = json.dumps({"explorer": "frontier", "world": world_id, "config": config.to_dict(),
                       "camera": camera_size, "schema": SCHEMA}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


class FrontierExplorer:
    """The built-in `frontier` explorer (module docstring). With config `dataset` (a dataset dir) the world's
    exploration is the one the dataset holds, read and never re-rendered (as `WaypointExplorer`)."""

    def __init__(self, config: dict[str, Any] | None = None):
        config = dict(config or {})
        self.config = FrontierConfig.from_dict(config)
        self.dataset = Path(config["dataset"]) if config.get("dataset") else None

    def explore(self, world, cache_dir: str) -> Exploration:
        found, cache, key = explored_before(self.dataset, world, cache_dir,
                                            lambda size: cache_key(world.world_id, self.config, size))
        if found is not None:
            return found
        start = world.base_pose()
        intrinsic = np.asarray(world.head_camera().get_params()["intrinsic_cv"][0].tolist(), dtype=np.float64)
        try:
            return publish(world, cache, key, self.config.to_dict(),
                           lambda out: self._shoot(world, start, intrinsic, out))
        finally:  # the robot is left where it was found
            world.set_base_pose(start)
            world.set_joints({"head_tilt_joint": 0.0, "head_pan_joint": 0.0})

    def _shoot(self, world, start: Pose2D, intrinsic: np.ndarray, out: Path) -> tuple[list[ImageRecord], dict]:
        cfg = self.config
        per_sweep = cfg.headings * len(cfg.tilts)
        seen = Cloud(RgbdMapConfig(stride=cfg.stride), RgbdMapConfig(stride=cfg.surface_stride))
        stands: list[tuple[float, float]] = []
        here = (round(start.x, 4), round(start.y, 4))
        stopped = "max_sweeps"
        with Shooter(world, out) as shot:
            while True:
                wp = f"fp{len(stands)}"
                phase = hash_unit(wp) * 2 * math.pi / cfg.headings
                for h in range(cfg.headings):
                    yaw = round(wrap_angle(phase + h * 2 * math.pi / cfg.headings), 6)
                    world.set_base_pose(Pose2D(here[0], here[1], yaw))
                    for t, tilt in enumerate(cfg.tilts):
                        world.set_joints({"head_tilt_joint": tilt, "head_pan_joint": 0.0})
                        rec = shot.capture(f"{world.world_id}_{wp}_h{h}_t{t}", Pose2D(here[0], here[1], yaw), wp,
                                           {"view": "sweep", "room": None, "heading": h, "head_tilt": tilt})
                        seen.add(shot.depth, intrinsic, rec.camera_pose, here)
                stands.append(here)
                occupancy = filled(seen.occupancy(stands))
                if len(stands) >= cfg.max_sweeps:
                    break
                if len(shot.records) + per_sweep > cfg.max_images - cfg.close_reserve:
                    stopped = "max_images"
                    break
                goal = next_stand(occupancy, here, stands, cfg)
                if goal is None:
                    stopped = "no frontier"
                    break
                here = goal
            frontier_left = len(frontiers(occupancy, cfg, stands))
            surfaces, regions = seen.surfaces(occupancy)
            views = plan_views(surfaces, regions, occupancy, (start.x, start.y), cfg.close_views, occupancy.x0,
                               occupancy.y0)[:max(cfg.max_images - len(shot.records), 0)]
            head = head_geometry(world) if views else None
            for view_id, surface, base, aim in views:
                tilt = aim_tilt(head, base, aim)
                world.set_base_pose(base)
                world.set_joints({"head_tilt_joint": tilt, "head_pan_joint": 0.0})
                shot.capture(f"{world.world_id}_{view_id}", base, view_id,
                             {"view": "close", "room": None, "receptacle": None, "surface": surface.id,
                              "heading": None, "head_tilt": tilt, "aim": list(aim)})
        if not shot.records:
            raise ExplorationError(f"world {world.world_id}: no image taken")
        explored = {"stands": [list(s) for s in stands], "stopped": stopped, "frontiers_left": frontier_left,
                    "surfaces": [{"id": s.id, "top_height": s.top_height, "footprint": list(s.footprint)}
                                 for s in surfaces],
                    "close_views": len(views)}
        return shot.records, {"explored": explored}


class Cloud:
    """What the depth images so far saw (skills/mapping_rgbd.py `image_cloud`): every point and normal at the
    floor grid's stride, and the upward-facing points in the surfaces' height band at the (finer) surfaces'
    stride (the few the surface search reads); the floor grid and the surfaces read from them."""

    def __init__(self, floor: RgbdMapConfig, tops: RgbdMapConfig):
        self.floor, self.tops = floor, tops
        self.points: list[np.ndarray] = []
        self.normals: list[np.ndarray] = []
        self.top_points: list[np.ndarray] = []
        self.top_normals: list[np.ndarray] = []

    def add(self, depth_mm: np.ndarray, intrinsic: np.ndarray, camera_pose, base_xy) -> None:
        depth = depth_mm.astype(np.float32) / 1000.0
        p, n = image_cloud(depth, intrinsic, camera_pose, base_xy, self.floor)
        self.points.append(p)
        self.normals.append(n)
        p, n = image_cloud(depth, intrinsic, camera_pose, base_xy, self.tops)
        c = self.tops
        up = (n[:, 2] > c.up) & (p[:, 2] > c.surface_min_z) & (p[:, 2] < c.surface_max_z)
        self.top_points.append(p[up])
        self.top_normals.append(n[up])

    def occupancy(self, stands: list[tuple[float, float]]) -> Occupancy:
        """The floor grid over everything seen and every stand point (framed as the `rgbd` mapper frames it)."""
        points, normals, poses = np.concatenate(self.points), np.concatenate(self.normals), np.array(stands)
        lo = np.minimum(points[:, :2].min(0), poses.min(0)) - 0.3 if len(points) else poses.min(0) - 0.3
        hi = np.maximum(points[:, :2].max(0), poses.max(0)) + 0.3 if len(points) else poses.max(0) + 0.3
        x0, y0 = float(np.floor(lo[0] / CELL) * CELL), float(np.floor(lo[1] / CELL) * CELL)
        shape = (int(math.ceil((hi[1] - y0) / CELL)), int(math.ceil((hi[0] - x0) / CELL)))
        return Occupancy(floor_cells(points, normals, poses, x0, y0, shape, self.floor), x0, y0)

    def surfaces(self, occupancy: Occupancy):
        """The tops seen from above (find_surfaces, shelves' inner boards left out) and their 2.5 cm regions."""
        points, normals = np.concatenate(self.top_points), np.concatenate(self.top_normals)
        found, regions = find_surfaces(points, normals, occupancy.x0, occupancy.y0, occupancy.cells.shape,
                                       self.tops)
        kept = open_from_above(tuple(found))
        return list(kept), [r for s, r in zip(found, regions, strict=True) if s in kept]


def filled(occupancy: Occupancy) -> Occupancy:
    """The floor grid with the speckle of unseen cells inside seen floor made free (a morphological closing of
    the free cells, 2 cells): far floor is seen through sparse pixels, and a base must not be kept off a
    room by single unseen cells. Where the explorer plans; the map the skills get is the mapper's own."""
    cells = occupancy.cells.copy()
    speckle = (cells == UNKNOWN) & ndimage.binary_closing(cells == FREE, structure=np.ones((3, 3), bool),
                                                          iterations=2, border_value=0)
    cells[speckle] = FREE
    return Occupancy(cells, occupancy.x0, occupancy.y0)


def frontiers(occupancy: Occupancy, cfg: FrontierConfig, stands=()) -> list[np.ndarray]:
    """Seen floor cells next to unknown floor, as connected groups (8-connected) of at least `min_frontier`
    metres. Hidden floor is no frontier: unknown pockets smaller than `hole` (behind a sofa, between a cabinet
    and the wall) and frontier cells within `looked` of a sweep point (it looked there and saw none)."""
    cells = occupancy.cells
    unknown = cells == UNKNOWN
    labels, n = ndimage.label(unknown)
    if n:
        sizes = np.bincount(labels.ravel(), minlength=n + 1) * CELL ** 2
        unknown &= sizes[labels] >= cfg.hole
    edge = (cells == FREE) & ndimage.binary_dilation(unknown)
    if len(stands):
        ny, nx = cells.shape
        gx = occupancy.x0 + (np.arange(nx) + 0.5) * CELL
        gy = occupancy.y0 + (np.arange(ny) + 0.5) * CELL
        for sx, sy in stands:
            edge &= (gx[None, :] - sx) ** 2 + (gy[:, None] - sy) ** 2 > cfg.looked ** 2
    labels, n = ndimage.label(edge, structure=np.ones((3, 3), bool))
    return [labels == k for k in range(1, n + 1) if (labels == k).sum() * CELL >= cfg.min_frontier]


def next_stand(occupancy: Occupancy, here: tuple[float, float], stands: list[tuple[float, float]],
               cfg: FrontierConfig) -> tuple[float, float] | None:
    """The next sweep point (module docstring, step 3): at a frontier; with none left, the reachable cell
    farthest from every sweep point while that is over `cover`; else None."""
    grid = occupancy.free_for(BASE_RADIUS, here)
    reach = grid.reachable(here)
    if not reach.any():
        return None
    gx, gy = np.meshgrid(grid.cx, grid.cy)
    ok = reach.copy()
    for sx, sy in stands:
        ok &= (gx - sx) ** 2 + (gy - sy) ** 2 >= cfg.min_spacing ** 2
    if not ok.any():
        return None
    driven = path_lengths(reach, grid.cell(*here))
    best = _to_frontier(occupancy, ok, driven, grid, stands, cfg)
    if best is not None:
        return best
    far = np.full(reach.shape, np.inf)
    for sx, sy in stands:
        far = np.minimum(far, np.hypot(gx - sx, gy - sy))
    far[~reach] = -1.0
    k = int(np.argmax(far))
    if far.flat[k] <= cfg.cover:
        return None
    i, j = divmod(k, grid.nx)
    return round(float(grid.cx[j]), 4), round(float(grid.cy[i]), 4)


def _to_frontier(occupancy, ok, driven, grid, stands, cfg) -> tuple[float, float] | None:
    """The stand point of the frontier with the most length per metre driven, or None."""
    best, best_score = None, 0.0
    for front in frontiers(occupancy, cfg, stands):
        away = ndimage.distance_transform_edt(~front) * CELL
        cand = ok & (away <= cfg.reach)
        if not cand.any():
            continue
        k = int(np.argmin(np.where(cand, away, np.inf)))
        i, j = divmod(k, grid.nx)
        score = front.sum() * CELL / (1.0 + driven[i, j])
        if score > best_score:
            best, best_score = (round(float(grid.cx[j]), 4), round(float(grid.cy[i]), 4)), score
    return best


def path_lengths(free: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """Metres along the grid (4-connected) from `start` to every cell of `free` (inf elsewhere); a start off
    the free cells counts from the nearest free cell."""
    out = np.full(free.shape, np.inf)
    idx = np.argwhere(free)
    i0, j0 = start
    k = int(np.argmin((idx[:, 0] - i0) ** 2 + (idx[:, 1] - j0) ** 2))
    i0, j0 = int(idx[k, 0]), int(idx[k, 1])
    out[i0, j0] = 0.0
    queue = deque([(i0, j0)])
    ny, nx = free.shape
    while queue:
        i, j = queue.popleft()
        d = out[i, j] + CELL
        for a, b in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
            if 0 <= a < ny and 0 <= b < nx and free[a, b] and out[a, b] == np.inf:
                out[a, b] = d
                queue.append((a, b))
    return out


def plan_views(surfaces, regions, occupancy: Occupancy, start: tuple[float, float], per_surface: int,
               x0: float, y0: float) -> list[tuple[str, Any, Pose2D, tuple[float, float, float]]]:
    """(view id `<surface id>_c<n>`, surface, base pose, aim point) of the close views (module docstring):
    first views of every surface, then second views, ... A view whose aim has no base cell is left out."""
    if per_surface <= 0 or not surfaces:
        return []
    grid = occupancy.free_for(BASE_RADIUS, start)
    reach = grid.reachable(start)
    gx, gy = np.meshgrid(grid.cx, grid.cy)
    pts = np.stack([gx[reach], gy[reach]], axis=1)
    rounds: list[list] = [[] for _ in range(per_surface)]
    for surface, region in zip(surfaces, regions, strict=True):
        used: list[np.ndarray] = []
        z = round(surface.top_height + AIM_ABOVE_TOP, 4)
        for ax, ay in aims(region, x0, y0, per_surface):
            if len(pts) == 0:
                break
            spot = spaced_spot(pts, (ax, ay), VIEW_REACH, used)
            if spot is None:
                continue
            x, y = spot
            aim = (round(ax, 4), round(ay, 4), z)
            base = Pose2D(x, y, round(math.atan2(aim[1] - y, aim[0] - x), 6))
            rounds[len(used) - 1].append((f"{surface.id}_c{len(used) - 1}", surface, base, aim))
    return [v for r in rounds for v in r]


def aims(region: np.ndarray, x0: float, y0: float, n: int) -> list[tuple[float, float]]:
    """`n` points spread along the long axis of a top's cells (2.5 cm grid at x0, y0), each moved to the
    nearest cell of the top: the centres of `n` equal lengths of it."""
    ii, jj = np.nonzero(region)
    xy = np.stack([x0 + (jj + 0.5) * SURFACE_CELL, y0 + (ii + 0.5) * SURFACE_CELL], axis=1)
    centre = xy.mean(0)
    w, v = np.linalg.eigh(np.cov((xy - centre).T) if len(xy) > 1 else np.eye(2))
    axis = v[:, int(np.argmax(w))]
    axis = axis if axis[int(np.argmax(np.abs(axis)))] > 0 else -axis  # one sign: deterministic order
    t = (xy - centre) @ axis
    lo, step = float(t.min()), float(t.max() - t.min()) / n
    out = []
    for k in range(n):
        p = centre + (lo + (k + 0.5) * step) * axis
        q = xy[int(np.argmin(((xy - p) ** 2).sum(1)))]
        out.append((float(q[0]), float(q[1])))
    return out
