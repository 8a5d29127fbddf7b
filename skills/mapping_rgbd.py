"""The `rgbd` mapper (default): the robot's map from its exploration's depth images and camera poses alone.

One pass over the images back-projects every depth pixel to the world (the camera pose recorded with each
image) with its normal, and three things are read from that cloud:

- **Floor grid** (5 cm cells): OCCUPIED where at least `min_hits` points stand between `floor_z` and the
  robot's height, FREE where floor was seen (points below `floor_z` with an upward normal), UNKNOWN
  otherwise; the disk the base stood on at each exploration pose is FREE too (the head camera cannot see
  the floor under itself, but the robot was there).
- **Surfaces**: upward-facing points between `surface_min_z` and `surface_max_z`, binned in 2.5 cm cells and
  2 cm of height, grouped into connected slabs (3-D labelling); a slab whose top covers at least `min_area`
  and is at least `min_side` across both ways is a surface. Its outline is the convex hull of its cells
  (objects standing on it hide parts of it, the hull covers them); its height the median of its points.
  Object tops (a book, a box) are slabs too, but smaller than any piece of furniture's top.
- **Obstacles for the arm**: the tallest static point of each floor cell, where "static" leaves out what
  stands on a surface's top (within `clutter_height` over it, inside its outline): the objects, which the
  skills see live and which move. A cell is given the next `height_step` up (conservative), except a cell
  within `SNAP` of a surface's top inside its footprint, which ends exactly at the top (the hand goes down
  to what stands there); cells of one height are merged into rectangles (greedy, row-major), each a box
  from the floor to that height: furniture solid down to the floor, walls up to `tall`.
  A surface's furniture footprint is the box around its top and the static cells joined to it (its body),
  at most `body_grow` beyond the top: cells at the top's height wherever they reach, cells rising over it
  (a sofa's back) on a side only where they run along at least `body_share` of that side.

Why not a plane fit per image: the generated furniture stands axis-aligned but a real home need not; cells
and labelling assume nothing about orientation. What it does assume: a flat floor at z = 0, static
furniture, and that surfaces are seen from above at least in part (a top above the head camera is missed).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage

from plugins.roles.mapping import CELL, FREE, OCCUPIED, UNKNOWN, Box, Occupancy, RobotMap, Surface
from plugins.types import ContractError, Exploration, ImageRecord
from retrieval.data import DatasetError, load_depth
from retrieval.segmenters import sibling
from skills import perception

SURFACE_CELL = 0.025  # metres: the surfaces' cells
SLAB = 0.02  # metres of height per surface bin
SNAP = 0.03  # metres: a static cell this near a surface's top, inside its footprint, is that top
# metres the arm's box of a top ends below the top's measured height: the height is a median of points (a
# few mm off), and fingertips closing 3 mm over the top (a thin object; a book's edge) then met the box
TOP_GIVE = 0.005


@dataclass(frozen=True)
class RgbdMapConfig:
    stride: int = 3  # every stride-th pixel each way (a 320² image gives 11k points; 2 maps no better)
    max_depth: float = 6.0  # metres: farther pixels are left out (grazing, sparse)
    max_jump: float = 0.02  # share of the depth a pixel's depth may bend by across its neighbours (`_smooth`)
    floor_z: float = 0.03  # metres: below this, with an upward normal, a point is floor
    robot_height: float = 1.6  # metres: what stands lower than this blocks the base
    min_hits: int = 2  # points a floor cell needs to count as occupied
    stood_radius: float = 0.3  # metres of floor known free around each exploration base pose
    self_radius: float = 0.45  # metres around the image's base pose where points are the robot itself
    self_height: float = 1.3  # ... below this height
    up: float = 0.9  # normal.z above this: facing up
    surface_min_z: float = 0.15
    surface_max_z: float = 1.6
    min_area: float = 0.06  # m² of top a surface needs (a nightstand's is 0.2, a book's 0.03)
    min_side: float = 0.2  # metres across both ways
    clutter_height: float = 0.6  # metres over a top where what stands is an object, not the furniture
    height_step: float = 0.1  # metres: obstacle boxes' height classes
    tall: float = 1.4  # columns at least this high are walls or tall furniture: one class, `tall_height`
    tall_height: float = 2.2
    max_z: float = 2.2  # metres: higher points (a ceiling) are nothing the arm or the base can reach
    body_grow: float = 0.2  # metres a furniture footprint may reach beyond its top
    # share of a top's side its body must run along, just past it, for the footprint to grow that way: a
    # sofa's back or a headboard runs the whole side; a wall seen low where a corner of the top meets it
    # does not (it pushed a counter's stand-offs 0.2 m out of reach)
    body_share: float = 0.5

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RgbdMapConfig:
        known = {f.name: f.type for f in fields(cls)}
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise ContractError(f"mapper rgbd: unknown config {', '.join(unknown)}; known: {', '.join(known)}")
        return cls(**data)


class RgbdMapper:
    """Builds a `RobotMap` from an exploration's RGB-D images (module docstring)."""

    stored = True  # the world host keeps the map beside the exploration (orchestrator/maps.py)
    version = "10"  # part of the stored map's key: raise it when the same images give another map

    def __init__(self, config: dict[str, Any] | None = None):
        self.config = RgbdMapConfig.from_dict(dict(config or {}))

    def build(self, exploration: Exploration, world: Any = None) -> RobotMap:
        t0 = time.perf_counter()
        c = self.config
        points, normals, poses = cloud(exploration.images, c)
        if len(points) == 0:
            raise ContractError(f"world {exploration.world_id}: no depth point in the exploration")
        lo = np.minimum(points[:, :2].min(0), poses.min(0)) - 0.3
        hi = np.maximum(points[:, :2].max(0), poses.max(0)) + 0.3
        x0, y0 = float(np.floor(lo[0] / CELL) * CELL), float(np.floor(lo[1] / CELL) * CELL)
        shape = (int(math.ceil((hi[1] - y0) / CELL)), int(math.ceil((hi[0] - x0) / CELL)))
        occupancy = floor_cells(points, normals, poses, x0, y0, shape, c)
        surfaces, regions = find_surfaces(points, normals, x0, y0, shape, c)
        heights = static_heights(points, surfaces, regions, x0, y0, shape, c)
        more = plateaus(heights, surfaces, x0, y0, regions[0].shape if regions else None, c)
        if more:
            surfaces, regions = _renamed(surfaces + [s for s, _ in more], regions + [r for _, r in more], x0, y0)
            heights = static_heights(points, surfaces, regions, x0, y0, shape, c)
        coarse = [_coarse(r, shape) for r in regions]
        surfaces = tuple(with_body(s, heights, _others(coarse, k), x0, y0, c) for k, s in enumerate(surfaces))
        surfaces = open_from_above(surfaces)
        boxes = obstacle_boxes(heights, surfaces, x0, y0, c)
        start = (float(poses[0, 0]), float(poses[0, 1]))
        stats = {"images": len(exploration.images), "points": int(len(points)),
                 "build_s": round(time.perf_counter() - t0, 3)}
        return RobotMap("rgbd", Occupancy(occupancy, x0, y0), surfaces, boxes, start, stats)


def exploration_intrinsics(images: tuple[ImageRecord, ...]) -> dict[Path, np.ndarray]:
    """The camera matrix each exploration folder's `exploration.json` records, by folder."""
    out: dict[Path, np.ndarray] = {}
    for rec in images:
        root = Path(rec.path).parent.parent
        if root in out:
            continue
        try:
            k = json.loads((root / "exploration.json").read_text()).get("camera", {}).get("intrinsic")
        except (OSError, ValueError):
            k = None
        if k is None:
            raise ContractError(f"{root}: no exploration.json with the camera's intrinsics")
        out[root] = np.asarray(k, dtype=np.float64)
    return out


def cloud(images: tuple[ImageRecord, ...], c: RgbdMapConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points N x 3, unit normals N x 3, base poses M x 2) of every image, the robot's own body left out."""
    ks = exploration_intrinsics(images)
    pts, nrms, poses = [], [], []
    for rec in images:
        if len(rec.camera_pose) != 7:
            raise ContractError(f"image {rec.image_id}: no camera pose")
        given = rec.meta.get("depth")
        try:
            depth = load_depth(given if isinstance(given, str) else sibling(rec.path, ".depth.png"))
        except DatasetError as exc:
            raise ContractError(str(exc)) from None
        base = (rec.base_pose.x, rec.base_pose.y)
        p, n = image_cloud(depth, ks[Path(rec.path).parent.parent], rec.camera_pose, base, c)
        pts.append(p)
        nrms.append(n)
        poses.append(base)
    return np.concatenate(pts), np.concatenate(nrms), np.array(poses)


def image_cloud(depth: np.ndarray, intrinsic, camera_pose, base_xy, c: RgbdMapConfig) -> tuple[np.ndarray, np.ndarray]:
    """(points N x 3, unit normals N x 3) of one depth image (metres), taken with the base at `base_xy`: every
    `stride`-th pixel, smooth, finite, within `max_depth`, the robot's own body left out. `cloud` calls it per
    image; an explorer mapping as it goes (skills/frontier.py) calls it on images not yet on disk."""
    p, n, smooth = _strided_cloud(depth, intrinsic, camera_pose, c)
    p, n = p.reshape(-1, 3), n.reshape(-1, 3)
    ok = np.isfinite(p).all(1) & np.isfinite(n).all(1) & smooth.reshape(-1)
    ok &= np.linalg.norm(p - np.asarray(camera_pose[:3]), axis=1) <= c.max_depth
    base = np.asarray(base_xy, dtype=np.float64)
    ok &= ~((np.linalg.norm(p[:, :2] - base, axis=1) < c.self_radius) & (p[:, 2] < c.self_height))
    return p[ok], n[ok]


def open_from_above(surfaces: tuple[Surface, ...], share: float = 0.5) -> tuple[Surface, ...]:
    """The surfaces without those another, higher one covers over `share` of their footprint: a shelf's inner
    boards under its top. The skills reach into tops from above; a board with furniture over it is where the
    arm cannot go, and a seen point over it belongs to the top above."""
    def area(f):
        return max(0.0, f[2] - f[0]) * max(0.0, f[3] - f[1])

    def overlap(a, b):
        return max(0.0, min(a[2], b[2]) - max(a[0], b[0])) * max(0.0, min(a[3], b[3]) - max(a[1], b[1]))

    return tuple(s for s in surfaces if not any(
        t.top_height > s.top_height + 0.05 and overlap(s.footprint, t.footprint) > share * area(s.footprint)
        for t in surfaces))


def _strided_cloud(depth: np.ndarray, intrinsic: np.ndarray, camera_pose, c: RgbdMapConfig):
    """(points, normals, smooth) of every `stride`-th pixel each way, computed on the strided image alone (a
    camera of `stride` times the pixel size sees exactly those pixels): the map needs centimetres, not every
    pixel, and this is most of the build's time."""
    st = c.stride
    k = np.array(intrinsic, dtype=np.float64)
    k[:2] /= st  # u' = u / st for the kept pixels u = st * u'
    d = depth[::st, ::st]
    p = perception.backproject(d, k, camera_pose)
    return p, perception.normals(p, np.asarray(camera_pose[:3])), _smooth(d, c.max_jump * st)


def _counts(shape: tuple[int, int], i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """How many of the (i, j) fall in each cell of a grid of `shape`."""
    return np.bincount(i * shape[1] + j, minlength=shape[0] * shape[1]).reshape(shape)


def _max_per_cell(shape: tuple[int, int], i: np.ndarray, j: np.ndarray, z: np.ndarray) -> np.ndarray:
    """The largest z per cell (0 where none falls)."""
    out = np.zeros(shape[0] * shape[1], np.float64)
    if len(z) == 0:
        return out.reshape(shape)
    flat = i * shape[1] + j
    order = np.argsort(flat, kind="stable")
    flat, zs = flat[order], z[order]
    starts = np.flatnonzero(np.r_[True, flat[1:] != flat[:-1]])
    out[flat[starts]] = np.maximum(np.maximum.reduceat(zs, starts), 0.0)
    return out.reshape(shape)


def _smooth(depth: np.ndarray, max_jump: float) -> np.ndarray:
    """Pixels whose depth bends by less than `max_jump` (a share of the depth) both ways: a normal from
    neighbours across an occluding edge points anywhere (the wall behind a top's edge came out facing up)."""
    d = depth.astype(np.float64)
    ok = np.zeros(d.shape, bool)
    du = np.abs(d[:, 2:] - 2 * d[:, 1:-1] + d[:, :-2])
    dv = np.abs(d[2:] - 2 * d[1:-1] + d[:-2])
    ok[1:-1, 1:-1] = (du[1:-1] < max_jump * d[1:-1, 1:-1]) & (dv[:, 1:-1] < max_jump * d[1:-1, 1:-1])
    return ok & (d > 0)


def _cells(xy: np.ndarray, x0: float, y0: float, cell: float, shape: tuple[int, int]) -> tuple[np.ndarray, ...]:
    """(i, j, inside) grid indices of xy points."""
    j = np.floor((xy[:, 0] - x0) / cell).astype(np.int64)
    i = np.floor((xy[:, 1] - y0) / cell).astype(np.int64)
    inside = (i >= 0) & (i < shape[0]) & (j >= 0) & (j < shape[1])
    return i, j, inside


def floor_cells(points, normals, poses, x0, y0, shape, c: RgbdMapConfig) -> np.ndarray:
    z = points[:, 2]
    i, j, inside = _cells(points, x0, y0, CELL, shape)
    f = inside & (z < c.floor_z) & (normals[:, 2] > c.up)
    floor = _counts(shape, i[f], j[f])
    o = inside & (z >= c.floor_z + 0.02) & (z < c.robot_height)
    obst = _counts(shape, i[o], j[o])
    cells = np.full(shape, UNKNOWN, np.int8)
    cells[floor > 0] = FREE
    gy, gx = np.mgrid[0:shape[0], 0:shape[1]]
    for px, py in poses:
        stood = (x0 + (gx + 0.5) * CELL - px) ** 2 + (y0 + (gy + 0.5) * CELL - py) ** 2 < c.stood_radius ** 2
        cells[stood] = FREE
    cells[obst >= c.min_hits] = OCCUPIED
    return cells


def find_surfaces(points, normals, x0, y0, shape, c: RgbdMapConfig) -> tuple[list[Surface], list[np.ndarray]]:
    """The surfaces (ids not yet final) and each one's filled top region on the 2.5 cm grid."""
    z = points[:, 2]
    sel = (normals[:, 2] > c.up) & (z > c.surface_min_z) & (z < c.surface_max_z)
    p = points[sel]
    fine = (int(math.ceil(shape[0] * CELL / SURFACE_CELL)), int(math.ceil(shape[1] * CELL / SURFACE_CELL)))
    i, j, inside = _cells(p, x0, y0, SURFACE_CELL, fine)
    k = np.floor((p[:, 2] - c.surface_min_z) / SLAB).astype(np.int64)
    i, j, k, pz = i[inside], j[inside], k[inside], p[inside, 2]
    nz = int(math.ceil((c.surface_max_z - c.surface_min_z) / SLAB)) + 1
    vox = np.zeros((*fine, nz), bool)
    vox[i, j, k] = True
    labels, n = ndimage.label(vox, structure=np.ones((3, 3, 3), bool))
    point_label = labels[i, j, k]
    pxy = p[inside, :2]
    found = []
    for lab, sl in enumerate(ndimage.find_objects(labels), start=1):
        if sl is None:
            continue
        flat = (labels[sl] == lab).any(axis=2)
        area = float(flat.sum()) * SURFACE_CELL ** 2
        di, dj = sl[0].stop - sl[0].start, sl[1].stop - sl[1].start
        if area < c.min_area or min(di, dj) * SURFACE_CELL < c.min_side:
            continue
        region = np.zeros(fine, bool)
        region[sl[0], sl[1]] = ndimage.binary_fill_holes(ndimage.binary_closing(flat, iterations=2, border_value=0)
                                                         | flat)
        mine = point_label == lab
        top = float(np.median(pz[mine]))
        # the footprint from the points themselves (a cell's corner lies up to a cell beyond the edge in it)
        xy = pxy[mine]
        lo, hi = np.percentile(xy, 0.5, axis=0), np.percentile(xy, 99.5, axis=0)
        found.append((top, region, (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))))
    surfaces = [_surface(top, region, x0, y0, bounds) for top, region, bounds in found]
    return _renamed(surfaces, [r for _, r, _ in found], x0, y0)


def _surface(top: float, region: np.ndarray, x0: float, y0: float, bounds=None) -> Surface:
    """`bounds`: the footprint (x0, y0, x1, y1) where the points give it, else the outline's box."""
    hull = _hull(region, x0, y0)
    xs, ys = [q[0] for q in hull], [q[1] for q in hull]
    box = bounds or (min(xs), min(ys), max(xs), max(ys))
    return Surface("", round(top, 4), tuple(round(v, 4) for v in box), hull)


def _renamed(surfaces: list[Surface], regions: list[np.ndarray], x0: float, y0: float):
    """Surfaces and regions ordered by where they are, ids `s0`, `s1`, ... in that order (stable for a map)."""
    order = sorted(range(len(surfaces)), key=lambda k: (_centre(regions[k], x0, y0), surfaces[k].top_height))
    return ([Surface(f"s{n}", surfaces[k].top_height, surfaces[k].footprint, surfaces[k].polygon)
             for n, k in enumerate(order)], [regions[k] for k in order])


def plateaus(heights: np.ndarray, surfaces: list[Surface], x0: float, y0: float, fine: tuple[int, int] | None,
             c: RgbdMapConfig) -> list[tuple[Surface, np.ndarray]]:
    """Tops never seen from above (a shelf's top over the head camera): connected floor cells whose tallest
    static points lie level (2 cm), as wide as a surface must be, where no surface was seen at that height.
    Its region is the hull of those cells (the front and side edges of a shelf's top, seen from below)."""
    if fine is None:
        fine = (int(math.ceil(heights.shape[0] * CELL / SURFACE_CELL)),
                int(math.ceil(heights.shape[1] * CELL / SURFACE_CELL)))
    level = (heights > c.surface_min_z) & (heights < c.surface_max_z)
    k = np.floor((heights - c.surface_min_z) / SLAB).astype(np.int64)
    nz = int(math.ceil((c.surface_max_z - c.surface_min_z) / SLAB)) + 1
    vox = np.zeros((*heights.shape, nz), bool)
    ii, jj = np.nonzero(level)
    vox[ii, jj, k[ii, jj]] = True
    labels, _ = ndimage.label(vox, structure=np.ones((3, 3, 3), bool))
    out = []
    for lab, sl in enumerate(ndimage.find_objects(labels), start=1):
        if sl is None:
            continue
        cells = np.argwhere(labels[sl] == lab)[:, :2] + [sl[0].start, sl[1].start]
        top = float(np.median(heights[cells[:, 0], cells[:, 1]]))
        span = (cells.max(0) - cells.min(0) + 1) * CELL
        if min(span) < c.min_side or float(np.prod(span)) < c.min_area:
            continue
        x_lo, y_lo = x0 + cells[:, 1].min() * CELL, y0 + cells[:, 0].min() * CELL
        x_hi, y_hi = x0 + (cells[:, 1].max() + 1) * CELL, y0 + (cells[:, 0].max() + 1) * CELL
        if any(abs(s.top_height - top) < 0.03 and s.footprint[0] < x_hi and x_lo < s.footprint[2]
               and s.footprint[1] < y_hi and y_lo < s.footprint[3] for s in surfaces):
            continue
        region = np.zeros(fine, bool)
        r = int(round(CELL / SURFACE_CELL))
        for i, j in cells:
            region[i * r:(i + 1) * r, j * r:(j + 1) * r] = True
        surface = _surface(top, region, x0, y0)
        out.append((surface, _inside(surface.polygon, fine, x0, y0)))
    return out


def _inside(polygon, shape: tuple[int, int], x0: float, y0: float, cell: float = SURFACE_CELL) -> np.ndarray:
    """The cells (2.5 cm unless `cell`) whose centres lie in a convex, counter-clockwise polygon."""
    gy, gx = np.mgrid[0:shape[0], 0:shape[1]]
    px, py = x0 + (gx + 0.5) * cell, y0 + (gy + 0.5) * cell
    inside = np.ones(shape, bool)
    for (ax, ay), (bx, by) in zip(polygon, polygon[1:] + polygon[:1], strict=True):
        inside &= (bx - ax) * (py - ay) - (by - ay) * (px - ax) >= 0
    return inside


def _centre(region: np.ndarray, x0: float, y0: float) -> tuple[float, float]:
    ii, jj = np.nonzero(region)
    return round(x0 + (jj.mean() + 0.5) * SURFACE_CELL, 2), round(y0 + (ii.mean() + 0.5) * SURFACE_CELL, 2)


def _hull(region: np.ndarray, x0: float, y0: float) -> tuple[tuple[float, float], ...]:
    """Convex hull (counter-clockwise) of the region's cells, their corners included."""
    from scipy.spatial import ConvexHull

    ii, jj = np.nonzero(region)
    corners = np.concatenate([np.stack([x0 + (jj + a) * SURFACE_CELL, y0 + (ii + b) * SURFACE_CELL], 1)
                              for a in (0, 1) for b in (0, 1)])
    hull = ConvexHull(corners)
    return tuple((round(float(corners[v, 0]), 4), round(float(corners[v, 1]), 4)) for v in hull.vertices)


def static_heights(points, surfaces, regions, x0, y0, shape, c: RgbdMapConfig) -> np.ndarray:
    """Per floor cell, the height of the tallest point that belongs to the building or its furniture (0 where
    none): what stands on a surface's top is left out, but not along the top's rim (one cell in), where the
    furniture's own sides rise over an inner top (a shelf's sides and top over its middle board)."""
    z = points[:, 2]
    keep = (z >= c.floor_z + 0.02) & (z <= c.max_z)
    if regions:
        fine_shape = regions[0].shape
        fi, fj, finside = _cells(points, x0, y0, SURFACE_CELL, fine_shape)
        for s, region in zip(surfaces, regions, strict=True):
            # the hull, not the seen cells: an object near the edge hides the top around it, and no seen top
            # then encloses it
            inner = ndimage.binary_erosion(region | _inside(s.polygon, fine_shape, x0, y0))
            on_top = finside & (z > s.top_height + 0.01) & (z < s.top_height + c.clutter_height)
            on_top[on_top] = inner[fi[on_top], fj[on_top]]
            keep &= ~on_top
    i, j, inside = _cells(points, x0, y0, CELL, shape)
    keep &= inside
    heights = _max_per_cell(shape, i[keep], j[keep], z[keep])
    hits = _counts(shape, i[keep], j[keep])
    heights[hits < c.min_hits] = 0.0
    return heights


def with_body(s: Surface, heights: np.ndarray, others: np.ndarray, x0: float, y0: float,
              c: RgbdMapConfig) -> Surface:
    """The surface with its furniture footprint: the top's box, grown over the static cells joined to it that
    stand as high as the top (its edge) or rise over it by less than `clutter_height` (a sofa's back and
    arms) along at least `body_share` of the side, at most `body_grow` beyond it; never over `others` (the
    cells of the other surfaces' tops)."""
    fx0, fy0, fx1, fy1 = s.footprint
    top = s.top_height
    body = (np.abs(heights - top) <= SNAP) | ((heights > top) & (heights <= top + c.clutter_height))
    body &= ~others
    ny, nx = heights.shape
    a0, a1 = max(int((fy0 - c.body_grow - y0) / CELL), 0), min(int((fy1 + c.body_grow - y0) / CELL) + 1, ny)
    b0, b1 = max(int((fx0 - c.body_grow - x0) / CELL), 0), min(int((fx1 + c.body_grow - x0) / CELL) + 1, nx)
    window = np.zeros_like(body)
    window[a0:a1, b0:b1] = True
    labels, _ = ndimage.label(body & window, structure=np.ones((3, 3), bool))
    i0, i1 = int((fy0 - y0) / CELL), int((fy1 - y0) / CELL)
    j0, j1 = int((fx0 - x0) / CELL), int((fx1 - x0) / CELL)
    under = np.unique(labels[max(i0, 0):i1 + 1, max(j0, 0):j1 + 1])
    under = under[under > 0]
    if len(under) == 0:
        return s
    body = np.isin(labels, under)
    # the body's cells measured centre to centre: a cell's outer edge lies up to a cell beyond what stands in
    # it, and a footprint 5 cm too wide puts every stand-off 5 cm farther from what the arm must reach.
    # The top's own level reaches as far as it was seen (its points' bounds leave out what objects hid);
    # what rises over it only where it runs along the side (`body_share`)
    ii, jj = np.nonzero(body & (np.abs(heights - top) <= SNAP))
    level = (x0 + (jj.min() + 0.5) * CELL, y0 + (ii.min() + 0.5) * CELL,
             x0 + (jj.max() + 0.5) * CELL, y0 + (ii.max() + 0.5) * CELL) if len(ii) else s.footprint
    i0, i1, j0, j1 = max(i0, 0), min(i1, ny - 1), max(j0, 0), min(j1, nx - 1)
    fp = []
    for k, (axis, side) in enumerate(((1, -1), (0, -1), (1, 1), (0, 1))):  # west, south, east, north
        edge = (j0 if side < 0 else j1) if axis == 1 else (i0 if side < 0 else i1)
        beyond = reach_beyond(body, axis, side, edge, (i0, i1) if axis == 1 else (j0, j1), c.body_share)
        riser = (x0 if axis == 1 else y0) + (edge + side * beyond + 0.5) * CELL
        out = max(level[k] * side, riser * side) * side
        # grown only where the body reaches more than a cell past the top (a sofa's back), not by the cell
        # the top's own edge falls in
        fp.append(out if side * (out - s.footprint[k]) >= CELL else s.footprint[k])
    fp = tuple(round(v, 4) for v in fp)
    return Surface(s.id, s.top_height, fp, s.polygon)


def reach_beyond(body: np.ndarray, axis: int, side: int, edge: int, span: tuple[int, int], share: float) -> int:
    """How many cells `body` reaches past index `edge` along `axis` (rows 0, columns 1) on `side` (-1, +1),
    counted over the lines across `span` (the top's own extent the other way) that it reaches past the
    edge at all; 0 where those lines are fewer than `share` of the span."""
    lines = np.moveaxis(body, axis, 1)[span[0]:span[1] + 1]  # rows: across the side; columns: along `axis`
    past = lines[:, edge + 1:] if side > 0 else lines[:, :edge][:, ::-1]
    touching = past[:, 0] if past.shape[1] else np.zeros(len(lines), bool)
    if not touching.any() or touching.sum() < share * len(lines):
        return 0
    run = np.cumprod(past[touching], axis=1)  # each line's cells past the edge, up to its first gap
    return int(run.sum(axis=1).max())


def _coarse(region: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """A 2.5 cm region on the 5 cm floor grid (a floor cell is in it where any of its quarters is)."""
    r = SURFACE_CELL / CELL
    ii, jj = np.nonzero(region)
    out = np.zeros(shape, bool)
    out[np.minimum((ii * r).astype(int), shape[0] - 1), np.minimum((jj * r).astype(int), shape[1] - 1)] = True
    return out


def _others(coarse: list[np.ndarray], k: int) -> np.ndarray:
    out = np.zeros_like(coarse[k])
    for m, region in enumerate(coarse):
        if m != k:
            out |= region & ~coarse[k]
    return out


def obstacle_boxes(heights: np.ndarray, surfaces, x0: float, y0: float, c: RgbdMapConfig) -> tuple[Box, ...]:
    """The static cells as boxes from the floor up, one height class merged into rectangles; named after the
    surface whose footprint (grown by a cell) holds the whole box, else `obstacle_<k>`."""
    cls = np.where(heights >= c.tall, c.tall_height, np.ceil(heights / c.height_step) * c.height_step)
    cls[heights <= 0.0] = 0.0
    # a top's own cells end at the top, not the class above it: the hand goes down to what stands on it
    gx = x0 + (np.arange(heights.shape[1]) + 0.5) * CELL
    gy = y0 + (np.arange(heights.shape[0]) + 0.5) * CELL
    for s in surfaces:
        fx0, fy0, fx1, fy1 = s.footprint  # and the cell its edge falls in: the rim's cells are the top's too
        inside = (((gy >= fy0 - CELL) & (gy <= fy1 + CELL))[:, None]
                  & ((gx >= fx0 - CELL) & (gx <= fx1 + CELL))[None, :])
        cls[inside & (np.abs(heights - s.top_height) <= SNAP)] = round(s.top_height - TOP_GIVE, 3)
        # the top is one slab over its outline: cells under it that no point reached (hidden by what stands
        # there, or seen at a grazing angle) are solid too, and its boxes few and large (each costs the arm
        # planner a collision check per step)
        if len(s.polygon) >= 3:
            hull = _inside(s.polygon, heights.shape, x0, y0, CELL)
            cls[hull & (cls < s.top_height - SNAP)] = round(s.top_height - TOP_GIVE, 3)
    boxes = []
    for h in sorted(set(np.unique(cls).tolist()) - {0.0}):
        for i0, j0, i1, j1 in rectangles(cls == h):
            # its cells' centres, first and last: a surface's own box has them all within its footprint grown
            # by a cell (as the rim cells snapped to its top); a wall along it only starts there
            bx0, by0 = x0 + (j0 + 0.5) * CELL, y0 + (i0 + 0.5) * CELL
            bx1, by1 = x0 + (j1 - 0.5) * CELL, y0 + (i1 - 0.5) * CELL
            mine = next((s for s in surfaces if s.footprint[0] - CELL <= bx0 and bx1 <= s.footprint[2] + CELL
                         and s.footprint[1] - CELL <= by0 and by1 <= s.footprint[3] + CELL), None)
            ex0, ey0, ex1, ey1 = x0 + j0 * CELL, y0 + i0 * CELL, x0 + j1 * CELL, y0 + i1 * CELL
            if mine is not None and abs(h - (mine.top_height - TOP_GIVE)) < 1e-3:
                # the top's own slab ends at its footprint's edge (measured from its points), not at the cell
                # the edge falls in: a finger pinching an overhang comes in just below the edge
                fx0, fy0, fx1, fy1 = mine.footprint
                ex0, ey0, ex1, ey1 = max(ex0, fx0), max(ey0, fy0), min(ex1, fx1), min(ey1, fy1)
                if ex1 - ex0 < 0.005 or ey1 - ey0 < 0.005:
                    continue
            owner = mine.id if mine is not None else "obstacle"
            boxes.append(Box(f"{owner}_{len(boxes)}", (round(ex1 - ex0, 4), round(ey1 - ey0, 4), round(h, 3)),
                             (round((ex0 + ex1) / 2, 4), round((ey0 + ey1) / 2, 4), round(h / 2, 4))))
    return tuple(boxes)


def rectangles(mask: np.ndarray) -> list[tuple[int, int, int, int]]:
    """A cover of `mask` by disjoint rectangles (i0, j0, i1, j1; ends exclusive): the first free cell in
    row-major order, as far right as the mask goes, then down while the whole row span is in the mask."""
    todo = mask.copy()
    out = []
    for i0, j0 in np.argwhere(mask):
        if not todo[i0, j0]:
            continue
        j1 = j0
        while j1 < mask.shape[1] and todo[i0, j1]:
            j1 += 1
        i1 = i0 + 1
        while i1 < mask.shape[0] and todo[i1, j0:j1].all():
            i1 += 1
        todo[i0:i1, j0:j1] = False
        out.append((int(i0), int(j0), int(i1), int(j1)))
    return out
