"""Geometry the perception skills see with: depth -> points, segments -> object clouds, a cloud -> a top-down
grasp, a depth view -> the support plane and a free spot on it. Pure numpy, no simulator: unit-tested on
synthetic clouds (tests/test_skills_perception.py).

Frames: a camera pose is (x, y, z, qw, qx, qy, qz) of the camera in the world, SAPIEN convention (x forward,
y left, z up), as worlds/explore.py records it; intrinsics are OpenCV's 3x3 K (u right, v down). Depth is
metres along the optical axis, 0 = nothing.

Why these choices:
- An object is a segment that is small (a hand-sized extent), stands above the floor, and has a horizontal
  surface right below it (a support). Furniture tops, walls and floor fail one of those tests.
- The grasp centre is the middle of the cloud's extent along its principal axes, not its mean: one view sees
  the near side of an object, which pulls the mean towards the camera; the top face spans the whole object.
- The closing direction is the cloud's minor horizontal axis (its narrowest width), as a parallel gripper
  needs; the height comes from the cloud's top, as for the oracle grasp (skills/approach.py).
- A free spot lies on the plane's seen pixels (unseen is not free), away from its edge and from any point
  standing above the plane, within the arm's reach.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from plugins.rotations import quat_to_matrix
from worlds.fetch import TIP_CLEAR

OBJECT_MAX_EXTENT = 0.52  # metres: a segment wider than this is furniture, not a hand-sized object (a large tray
# is 0.51 across its corners)
OBJECT_MAX_HEIGHT = 0.45
OBJECT_MIN_PIXELS = 15
FLOOR_Z = 0.08  # points below this are floor
SUPPORT_RING = 0.06  # metres around an object's footprint where its support plane is looked for
UP = 0.85  # |normal.z| above this: a horizontal surface


def backproject(depth_m: np.ndarray, intrinsic, camera_pose) -> np.ndarray:
    """H x W x 3 world points of a depth image (NaN where depth is 0)."""
    k = np.asarray(intrinsic, dtype=np.float64)
    h, w = depth_m.shape
    u = (np.arange(w) - k[0, 2]) / k[0, 0]
    v = (np.arange(h) - k[1, 2]) / k[1, 1]
    d = np.where(depth_m > 0, depth_m, np.nan).astype(np.float64)
    cam = np.stack([d, -u[None, :] * d, -v[:, None] * d], -1)  # forward, left, up
    pose = np.asarray(camera_pose, dtype=np.float64)
    return cam @ quat_to_matrix(pose[3:]).T + pose[:3]


def normals(points: np.ndarray, camera_centre) -> np.ndarray:
    """Per-pixel unit normals from neighbouring points, facing the camera (NaN where undefined)."""
    p = points
    dx = np.full_like(p, np.nan)
    dy = np.full_like(p, np.nan)
    dx[:, 1:-1] = p[:, 2:] - p[:, :-2]
    dy[1:-1] = p[2:] - p[:-2]
    n = np.cross(dx, dy)
    n /= np.linalg.norm(n, axis=-1, keepdims=True) + 1e-12
    flip = (n * (np.asarray(camera_centre) - p)).sum(-1) < 0
    n[flip] *= -1
    return n


@dataclass(frozen=True)
class Segment:
    """One segment's cloud and what the skills test on it."""

    label: int
    pixels: int
    points: np.ndarray  # N x 3 world points (finite)
    centroid: np.ndarray  # 3
    pixel_centre: tuple[float, float]  # (u, v)

    @property
    def extent(self) -> float:
        return xy_extent(self.points)

    @property
    def height(self) -> float:
        return float(np.ptp(self.points[:, 2]))


_SPAN_DIRS = np.stack([np.cos(np.arange(16) * math.pi / 16), np.sin(np.arange(16) * math.pi / 16)], 1)


def xy_extent(points: np.ndarray) -> float:
    """The largest horizontal span across the points (their widest direction, within 0.5 %). Not the diagonal
    of their box in world axes: that grows with an object's turn, and a 27 x 19 cm tray turned 46 degrees
    measured 0.40 m so, which stopped its cloud from growing over its own rim."""
    return float(_xy_spans(points).max()) if len(points) else 0.0


def xy_narrowest(points: np.ndarray) -> float:
    """The smallest horizontal span across the points (their narrowest direction, to within 6 %): a flat
    object's width, a line's nothing."""
    return float(_xy_spans(points).min()) if len(points) else 0.0


def _xy_spans(points: np.ndarray) -> np.ndarray:
    along = points[:, :2] @ _SPAN_DIRS.T
    return along.max(0) - along.min(0)


def segments(labels: np.ndarray, points: np.ndarray, min_pixels: int = 1) -> list[Segment]:
    """The segments (labels > 0) with at least `min_pixels` finite points."""
    out = []
    finite = np.isfinite(points).all(-1)
    for label in np.unique(labels[labels > 0]):
        mask = (labels == label) & finite
        n = int(mask.sum())
        if n < min_pixels:
            continue
        vs, us = np.nonzero(mask)
        pts = points[mask]
        out.append(Segment(int(label), n, pts, pts.mean(0), (float(us.mean()), float(vs.mean()))))
    return out


def unlabelled_points(labels: np.ndarray, points: np.ndarray, support_z: float, near_xy,
                      radius: float = 0.4) -> np.ndarray:
    """The points (N x 3) of the pixels the segmenter left unlabelled (it drops depth edges: a plate's 7 mm
    rim was all edge) that stand over `support_z`, within `radius` of `near_xy`: `grow_cloud`'s loose points."""
    with np.errstate(invalid="ignore"):
        z = points[..., 2]
        near = np.linalg.norm(points[..., :2] - np.asarray(near_xy, dtype=np.float64)[:2], axis=-1) < radius
        mask = ((labels == 0) & np.isfinite(points).all(-1) & near & (z > support_z + 0.004)
                & (z < support_z + OBJECT_MAX_HEIGHT))
    return points[mask]


def _support_pixels(seg: Segment, points: np.ndarray, nrm: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Mask of the upward-facing pixels of other segments within SUPPORT_RING of the segment's footprint and at
    most 3 cm above its bottom (8 cm below at most): what it stands on."""
    lo, hi = seg.points[:, :2].min(0) - SUPPORT_RING, seg.points[:, :2].max(0) + SUPPORT_RING
    bottom = float(np.percentile(seg.points[:, 2], 2))
    with np.errstate(invalid="ignore"):
        return ((labels != seg.label) & (nrm[..., 2] > UP) & np.isfinite(points).all(-1)
                & (points[..., 0] >= lo[0]) & (points[..., 0] <= hi[0])
                & (points[..., 1] >= lo[1]) & (points[..., 1] <= hi[1])
                & (points[..., 2] < bottom + 0.03) & (points[..., 2] > bottom - 0.08) & (points[..., 2] > FLOOR_Z))


def support_below(seg: Segment, points: np.ndarray, nrm: np.ndarray, labels: np.ndarray) -> float | None:
    """Height of the horizontal surface the segment stands on: the median z of `_support_pixels`; None when
    there is none."""
    near = _support_pixels(seg, points, nrm, labels)
    if near.sum() < 5:
        return None
    return float(np.median(points[near][:, 2]))


PART_MAX_EXTENT = 0.25  # metres: a piece under a segment no larger than this can be the same object's body
PART_MIN_HEIGHT = 0.04  # metres: ... and no flatter (a plate or a book under an object is another object)


def with_its_body(seg: Segment, points: np.ndarray, nrm: np.ndarray, labels: np.ndarray,
                  pieces: list[Segment]) -> tuple[Segment, np.ndarray]:
    """The segment with the pieces it stands on that are the same object's lower part: a spray bottle's trigger
    head (another colour) "stands" on its body's top, and alone it is a 5 cm object on a 17 cm high support.
    A piece is taken when a third of the seed's support pixels or more are its own (the segmenter leaves some
    unlabelled) and more than any other segment's, it is hand-sized and not flat
    (PART_MAX_EXTENT, PART_MIN_HEIGHT), and it stands on a support of its own (a table): a piece of furniture
    does not. Returns the merged segment (the seed's label) and the labels with the piece relabelled so."""
    by_label = {s.label: s for s in pieces}
    for _ in range(3):
        under = labels[_support_pixels(seg, points, nrm, labels)]
        values, counts = np.unique(under[under > 0], return_counts=True)
        if len(under) < 5 or not len(values) or counts.max() < len(under) / 3:
            break
        piece = by_label.get(int(values[np.argmax(counts)]))
        if piece is None or piece.extent > PART_MAX_EXTENT or piece.height < PART_MIN_HEIGHT:
            break
        if support_below(piece, points, nrm, labels) is None:
            break
        labels = np.where(labels == piece.label, seg.label, labels)
        pts = np.concatenate([seg.points, piece.points])
        n = seg.pixels + piece.pixels
        centre = ((seg.pixel_centre[0] * seg.pixels + piece.pixel_centre[0] * piece.pixels) / n,
                  (seg.pixel_centre[1] * seg.pixels + piece.pixel_centre[1] * piece.pixels) / n)
        seg = Segment(seg.label, n, pts, pts.mean(0), centre)
    return seg, labels


OBJECT_MIN_RISE = 0.008  # metres: an object's top stands this far above its support (a patch of texture does not)


def is_object(seg: Segment, points: np.ndarray, nrm: np.ndarray, labels: np.ndarray) -> bool:
    """A plausible hand-sized object standing on a support (see the module docstring)."""
    if not (seg.pixels >= OBJECT_MIN_PIXELS and seg.extent <= OBJECT_MAX_EXTENT and seg.height <= OBJECT_MAX_HEIGHT
            and float(seg.points[:, 2].min()) > FLOOR_Z):
        return False
    support = support_below(seg, points, nrm, labels)
    return support is not None and float(np.percentile(seg.points[:, 2], 98)) - support >= OBJECT_MIN_RISE


def pointed_segment(labels: np.ndarray, pixel: tuple[int, int] | None, candidates: list[Segment]) -> Segment | None:
    """The candidate the user points at (the one under `pixel` (u, v), else the one with a pixel nearest it);
    without a pixel, the candidate nearest the image centre. None when there are no candidates."""
    if not candidates:
        return None
    h, w = labels.shape
    if pixel is not None:
        u, v = int(pixel[0]), int(pixel[1])
        by_label = {s.label: s for s in candidates}
        if 0 <= v < h and 0 <= u < w and int(labels[v, u]) in by_label:
            return by_label[int(labels[v, u])]
        best, best_d = None, math.inf
        for s in candidates:
            vs, us = np.nonzero(labels == s.label)
            d = float(((us - u) ** 2 + (vs - v) ** 2).min())
            if d < best_d:
                best, best_d = s, d
        return best
    centre = ((w - 1) / 2, (h - 1) / 2)
    return min(candidates, key=lambda s: math.dist(s.pixel_centre, centre))


POINT_WINDOW = 3  # pixels each side of the pointed pixel whose depth points locate it
POINT_MATCH = 0.06  # metres from the pointed surface point to an object segment's centroid, horizontally
POINT_NEAR = 0.02  # metres from the pointed pixel's own point that the window's points may lie


def pointed_point(labels: np.ndarray, points: np.ndarray, pixel: tuple[int, int] | None,
                  candidates: list[Segment]) -> tuple[np.ndarray | None, Segment | None]:
    """Where the user points, in the world: the centroid of the object segment under `pixel`; when the
    segmenter did not cut the pointed object out as one (merged with its support, split in slivers), the
    surface point under the pixel itself (median of the depth points of its own segment in a small window
    that lie near its own point),
    or the centroid of an object segment within POINT_MATCH of it. Without a pixel: `pointed_segment`'s
    guess. Returns (point, segment or None); (None, None) when nothing is there."""
    if pixel is None:
        seg = pointed_segment(labels, None, candidates)
        return (seg.centroid, seg) if seg is not None else (None, None)
    h, w = labels.shape
    u, v = int(pixel[0]), int(pixel[1])
    if not (0 <= v < h and 0 <= u < w):
        return None, None
    by_label = {s.label: s for s in candidates}
    if int(labels[v, u]) in by_label:
        seg = by_label[int(labels[v, u])]
        return seg.centroid, seg
    r = POINT_WINDOW
    win = points[max(v - r, 0):v + r + 1, max(u - r, 0):u + r + 1].reshape(-1, 3)
    same = (labels[max(v - r, 0):v + r + 1, max(u - r, 0):u + r + 1] == labels[v, u]).reshape(-1)
    win = win[same & np.isfinite(win).all(1)]
    own = points[v, u]
    if np.isfinite(own).all():  # a small object's pixels are few in the window: the rest lie behind it
        win = win[np.linalg.norm(win - own, axis=1) < POINT_NEAR]
    if len(win) == 0:
        return None, None
    at = np.median(win, 0)
    seg = nearest_segment(candidates, at, POINT_MATCH)
    return (seg.centroid, seg) if seg is not None else (at, None)


def nearest_segment(candidates: list[Segment], expected, max_distance: float) -> Segment | None:
    """The candidate whose 3D centroid is nearest `expected` (within `max_distance` metres, horizontally)."""
    best = min(candidates, key=lambda s: float(np.linalg.norm(s.centroid[:2] - np.asarray(expected)[:2])),
               default=None)
    if best is None or float(np.linalg.norm(best.centroid[:2] - np.asarray(expected)[:2])) > max_distance:
        return None
    return best


def touched_segment(candidates: list[Segment], point, max_distance: float) -> Segment | None:
    """The candidate whose cloud passes nearest the surface point `point` (in 3D, within `max_distance`):
    a pointed pixel's depth lies on the object's surface, and its edge may be nearer a neighbour's centroid
    than its own (a plate's rim, pointed at in a far view: the 6 cm cup beside it was taken)."""
    from scipy.spatial import cKDTree

    p = np.asarray(point, dtype=np.float64)[:3]
    best, best_d = None, math.inf
    for s in candidates:
        d = float(cKDTree(s.points).query(p, k=1)[0])
        if d < best_d:
            best, best_d = s, d
    return best if best_d <= max_distance else None


def raised_segment(points: np.ndarray, labels: np.ndarray, plane_z: float, near_xy, radius: float,
                   min_pixels: int = OBJECT_MIN_PIXELS) -> tuple[Segment, np.ndarray] | None:
    """The object found by height alone where the segmenter found none: the connected pixels standing at least
    OBJECT_MIN_RISE above the support plane at `plane_z`, within `radius` of `near_xy` (horizontally), nearest
    it. A small object whose colour is close to its support's gets merged into it by a colour segmenter; its
    depth still rises above the plane. Returns the segment (a new label) and the labels with it cut out."""
    from scipy import ndimage

    with np.errstate(invalid="ignore"):
        near = np.linalg.norm(points[..., :2] - np.asarray(near_xy)[:2], axis=-1) < radius
        mask = (np.isfinite(points).all(-1) & near & (points[..., 2] > plane_z + OBJECT_MIN_RISE)
                & (points[..., 2] < plane_z + OBJECT_MAX_HEIGHT))
    parts, n = ndimage.label(mask)
    best, best_d = None, math.inf
    for k in range(1, n + 1):
        part = parts == k
        if part.sum() < min_pixels:
            continue
        d = float(np.linalg.norm(points[part][:, :2].mean(0) - np.asarray(near_xy)[:2]))
        if d < best_d:
            best, best_d = part, d
    if best is None:
        return None
    cut = labels.copy()
    label = int(labels.max()) + 1
    cut[best] = label
    seg = segments(np.where(best, label, 0), points, min_pixels)
    if not seg or seg[0].extent > OBJECT_MAX_EXTENT:
        return None
    return seg[0], cut


def grow_cloud(seed: Segment, others: list[Segment], support_z: float | None, gap: float = 0.012,
               max_extent: float = OBJECT_MAX_EXTENT, float_gap: float = 0.035,
               loose: np.ndarray | None = None) -> np.ndarray:
    """The seed's points plus those of the segments touching it in 3D (within `gap`) and standing above its
    support: an object cut in pieces by the segmenter (a shaded lid, a label, a handle) made whole again.
    A piece that does not reach down to the support (FLOATING over it) and touches no other standing piece
    is part of no other object, so it joins from farther (`float_gap`): a bowl's shaded inside stood 4 cm from
    its lit outer wall, the rim between them unseen (a neighbour's cap touches its own body, and stays its).
    Then `loose` points (N x 3: pixels the segmenter left out) join point by point where they lie within
    `gap` of the cloud, as far as they run on: one run of them can border two objects in the image, so it
    is never taken whole. Pieces are added while the whole stays hand-sized."""
    from scipy.spatial import cKDTree

    cloud = seed.points
    base = support_z if support_z is not None else float(seed.points[:, 2].min())
    floor = base + 0.004

    def floating(points: np.ndarray) -> bool:
        return float(np.percentile(points[:, 2], 5)) > base + FLOATING

    # pieces standing over the support, allowing for a few pixels bled over the object's edge onto it (a
    # tray's floor beside its open side: 7 % of them)
    pending = [s for s in others if s.label != seed.label and float(np.mean(s.points[:, 2] > floor)) >= STANDING
               and s.extent <= max_extent]
    standing = [cKDTree(s.points) for s in pending if not floating(s.points)]

    def owned(points: np.ndarray) -> bool:  # touches a standing piece: that object's
        return any(np.isfinite(t.query(points, k=1, distance_upper_bound=gap)[0]).any() for t in standing)

    free = {s.label for s in pending if floating(s.points) and not owned(s.points)}
    rest = loose[loose[:, 2] > floor] if loose is not None and len(loose) else np.zeros((0, 3))
    grew = True
    while grew:
        grew = False
        tree = cKDTree(cloud)
        up_in_air = floating(cloud)
        for s in list(pending):
            reach = float_gap if s.label in free or (up_in_air and not floating(s.points)) else gap
            d, _ = tree.query(s.points, k=1, distance_upper_bound=reach)
            if np.isfinite(d).any():
                merged = np.concatenate([cloud, s.points])
                if xy_extent(merged) <= max_extent:
                    cloud = merged
                    grew = True
                pending.remove(s)
        # the loose points along the cloud's edge (a plate's rim, between its outer face and its floor),
        # then the pieces once more: they may touch what the loose points added
        for _ in range(LOOSE_STEPS):
            if not len(rest):
                break
            d, _ = cKDTree(cloud).query(rest, k=1, distance_upper_bound=gap)
            near = np.isfinite(d)
            merged = np.concatenate([cloud, rest[near]])
            if not near.any() or xy_extent(merged) > max_extent:
                break
            cloud, rest = merged, rest[~near]
            grew = grew or bool(pending)
    return cloud


STANDING = 0.85  # share of a piece's points over the support for it to be part of an object standing there
LOOSE_STEPS = 30  # rounds of loose points joining (each reaches `gap` further along a run of them)
FLOATING = 0.015  # metres over the support a piece's bottom stands when it rests on nothing but its object


def round_width(cloud: np.ndarray, support_z: float | None = None) -> float | None:
    """The diameter of the circle the cloud's side (its middle half in height) lies on, when it does: a round
    object seen from one side shows half its depth (a kettle 12.8 cm across looked 7.9 cm deep), and only a
    circle says what is hidden. None when the side is not a circle's arc (a flat face, a corner)."""
    fit = round_fit(cloud, support_z)
    return None if fit is None else 2 * fit[2]


def with_inside(cloud: np.ndarray, pieces: list[Segment], circle: tuple[float, float, float],
                support_z: float | None) -> np.ndarray:
    """The cloud of a round object plus the pieces lying within its circle (`round_fit`), above its support
    and no higher than its top: a mug's inside, cut off by the rim from the side the camera sees (its far
    inner wall stood 3 cm from the near outer one), is the mug's."""
    cx, cy, r = circle
    floor = (support_z if support_z is not None else float(cloud[:, 2].min())) + 0.004
    top = float(cloud[:, 2].max()) + 0.01
    out = [cloud]
    for s in pieces:
        p = s.points
        inside = np.hypot(p[:, 0] - cx, p[:, 1] - cy) < r + 0.005
        if inside.mean() >= 0.8 and float(np.percentile(p[:, 2], 5)) > floor and float(p[:, 2].max()) < top:
            out.append(p)
    return np.unique(np.concatenate(out), axis=0) if len(out) > 1 else cloud


def round_fit(cloud: np.ndarray, support_z: float | None = None) -> tuple[float, float, float] | None:
    """(x, y, radius) of the circle of `round_width`, or None. The circle is the one most side points lie on
    (ROUND_TRIES circles through three of them, seeded: the same cloud gives the same circle), refitted to
    those: a mug's handle is a third of its seen side, and a least-squares fit to all leaned towards it."""
    z = cloud[:, 2]
    lo = float(support_z) if support_z is not None else float(np.percentile(z, 1))
    hi = float(np.percentile(z, 98))
    if hi - lo < ROUND_MIN_HEIGHT:
        return None
    xy = cloud[(z > lo + 0.25 * (hi - lo)) & (z < hi - 0.25 * (hi - lo)), :2]
    if len(xy) < 50:
        return None
    rng = np.random.default_rng(0)
    best, best_n = None, 0
    for _ in range(ROUND_TRIES):
        circle = _circle(xy[rng.choice(len(xy), 3, replace=False)])
        if circle is None or not ROUND_RADII[0] <= circle[2] <= ROUND_RADII[1]:
            continue
        n = int((np.abs(np.hypot(xy[:, 0] - circle[0], xy[:, 1] - circle[1]) - circle[2]) < ROUND_FIT).sum())
        if n > best_n:
            best, best_n = circle, n
    if best is None:
        return None
    cx, cy, r = best
    for _ in range(2):  # refit to the points on it
        keep = np.abs(np.hypot(xy[:, 0] - cx, xy[:, 1] - cy) - r) < ROUND_FIT
        p = xy[keep]
        a = np.column_stack([2 * p, np.ones(len(p))])
        (cx, cy, c), *_ = np.linalg.lstsq(a, (p ** 2).sum(1), rcond=None)
        r = math.sqrt(max(c + cx ** 2 + cy ** 2, 0.0))
    res = np.abs(np.hypot(xy[:, 0] - cx, xy[:, 1] - cy) - r)
    keep = res < ROUND_FIT
    p = xy[keep]
    if keep.mean() < ROUND_SHARE or float(np.sqrt(np.mean(res[keep] ** 2))) > ROUND_RMS \
            or not ROUND_RADII[0] <= r <= ROUND_RADII[1]:
        return None
    angles = np.sort(np.arctan2(p[:, 1] - cy, p[:, 0] - cx))
    gaps = np.diff(np.concatenate([angles, angles[:1] + 2 * math.pi]))
    if 2 * math.pi - gaps.max() < ROUND_MIN_ARC:  # a flat face fits a huge circle's short arc
        return None
    return float(cx), float(cy), float(r)


def _circle(p: np.ndarray) -> tuple[float, float, float] | None:
    """The circle through three points (None when they lie on a line)."""
    (ax, ay), (bx, by), (cx, cy) = p
    d = 2 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    if abs(d) < 1e-12:
        return None
    ux = ((ax * ax + ay * ay) * (by - cy) + (bx * bx + by * by) * (cy - ay) + (cx * cx + cy * cy) * (ay - by)) / d
    uy = ((ax * ax + ay * ay) * (cx - bx) + (bx * bx + by * by) * (ax - cx) + (cx * cx + cy * cy) * (bx - ax)) / d
    return ux, uy, math.hypot(ax - ux, ay - uy)


ROUND_MIN_HEIGHT = 0.06  # metres: lower objects have too little side to fit
ROUND_FIT = 0.006  # metres off the circle a side point may be
ROUND_SHARE = 0.6  # of the side points that must be on it (a handle, a spout are not)
ROUND_TRIES = 60  # circles tried
ROUND_RMS = 0.002  # metres: how close to it they must be (a box's corner fits a small circle roughly)
ROUND_RADII = (0.02, 0.15)
ROUND_MIN_ARC = 1.4  # radians of arc the side must show (80 degrees)


def part_of(segment: Segment, cloud: np.ndarray, gap: float = 0.012, share: float = 0.5) -> bool:
    """Whether most of the segment's points lie within `gap` of the cloud: a piece of the object it is."""
    from scipy.spatial import cKDTree

    d, _ = cKDTree(cloud).query(segment.points, k=1, distance_upper_bound=gap)
    return float(np.isfinite(d).mean()) >= share


@dataclass(frozen=True)
class CloudGrasp:
    """A top-down grasp read off an object's cloud: centre of its footprint, yaw of its principal (long) axis,
    its width across that axis (what the fingers must span) and along it, its top and its bottom."""

    x: float
    y: float
    major_yaw: float
    width: float
    length: float
    top: float
    bottom: float

    @property
    def closing_yaw(self) -> float:
        """Fingers close across the narrowest extent: perpendicular to the principal axis."""
        return self.major_yaw + math.pi / 2


AXIS_STEPS = 45  # rectangle orientations tried over a quarter turn (2 degree steps)


def cloud_grasp(cloud: np.ndarray, support_z: float | None = None) -> CloudGrasp:
    """The grasp frame of an object cloud (N x 3), see CloudGrasp and the module docstring."""
    xy = cloud[:, :2]
    mean = xy.mean(0)
    # the axes of the smallest rectangle around the cloud, closing across its narrower side (not the
    # covariance's axes: a square box's covariance has none, and closing along its diagonal the fingers
    # landed on its top)
    angles = np.arange(2 * AXIS_STEPS) * (math.pi / (2 * AXIS_STEPS))
    dirs = np.stack([np.cos(angles), np.sin(angles)], 1)
    lo, hi = np.percentile((xy - mean) @ dirs.T, [2, 98], axis=0)
    w = hi - lo
    k = int(np.argmin(w[:AXIS_STEPS] * w[AXIS_STEPS:]))
    minor = dirs[k] if w[k] <= w[k + AXIS_STEPS] else dirs[k + AXIS_STEPS]
    major = np.array([minor[1], -minor[0]])
    a = (xy - mean) @ major
    b = (xy - mean) @ minor
    # robust extents: 2nd to 98th percentile, widened by the spacing those percentiles leave out
    a_lo, a_hi = np.percentile(a, [2, 98])
    b_lo, b_hi = np.percentile(b, [2, 98])
    centre = mean + major * (a_lo + a_hi) / 2 + minor * (b_lo + b_hi) / 2
    top = float(np.percentile(cloud[:, 2], 98))
    lid = xy[cloud[:, 2] > top - 0.012]
    if len(lid) >= 20 and top - float(np.percentile(cloud[:, 2], 2)) > 0.04:
        # an upright object: its top face spans the whole footprint, unlike the sides one view sees
        la, lb = (lid - mean) @ major, (lid - mean) @ minor
        centre = mean + major * (la.min() + la.max()) / 2 + minor * (lb.min() + lb.max()) / 2
    bottom = float(support_z) if support_z is not None else float(np.percentile(cloud[:, 2], 1))
    return CloudGrasp(float(centre[0]), float(centre[1]), math.atan2(major[1], major[0]),
                      float(b_hi - b_lo) * 1.04, float(a_hi - a_lo) * 1.04, top, bottom)


ROUND_CORNERS = 0.03  # share of a footprint's points in its rectangle's corners (see looks_round), at most
ROUND_ASPECT = 1.15  # ... and its length over its width: round (a square's corners hold 21 % of its area)


def looks_round(cloud: np.ndarray, g: CloudGrasp) -> bool:
    """Whether the cloud's footprint (`g`: its cloud_grasp) is a disk, not a rectangle, seen from above: its
    rectangle's corners are empty and its sides about equal. For flat objects too (a plate: round_fit needs
    6 cm of side). A disk needs less room to be put down than its rectangle: a 27 cm plate fits a free disk
    of 20 cm radius on a dresser, where its square, corners and margins included, found no spot."""
    if g.length > ROUND_ASPECT * g.width or len(cloud) < 50:
        return False
    major = np.array([math.cos(g.major_yaw), math.sin(g.major_yaw)])
    a, b = cloud[:, :2] @ major, cloud[:, :2] @ np.array([-major[1], major[0]])
    (a0, a1), (b0, b1) = np.percentile(a, [0.5, 99.5]), np.percentile(b, [0.5, 99.5])
    u, v = (a - (a0 + a1) / 2) / ((a1 - a0) / 2), (b - (b0 + b1) / 2) / ((b1 - b0) / 2)
    # a disk's points stay within about 1.1 of the inscribed ellipse; a square's corners reach 2 (10 % past 1.25)
    return float(np.mean(u ** 2 + v ** 2 > 1.25)) <= ROUND_CORNERS


NECK_DEPTH = 0.02  # metres of a narrower top part the finger tips need (as worlds/catalog.py's rule)
NECK_STEP = 0.005
NECK_WIDENING = 0.012  # metres wider than the neck's top: the slice reached the shoulder


def neck_grasp(cloud: np.ndarray, support_z: float | None, max_width: float) -> CloudGrasp | None:
    """A grasp of the object's narrow top part (a vase's neck, a kettle's knob) when the whole is too wide:
    the deepest slice from the top, at least NECK_DEPTH deep, that the fingers span; its `bottom` is the
    slice's lower edge, so the finger tips stop above the wider part. None when there is no such slice."""
    z = cloud[:, 2]
    top = float(np.percentile(z, 98))
    floor = float(support_z) if support_z is not None else float(np.percentile(z, 1))
    best, narrowest = None, math.inf
    depth = NECK_STEP
    while top - depth > floor + NECK_STEP:
        band = cloud[(z > top - depth) & (z <= top - depth + NECK_STEP)]
        if len(band) >= 10:
            b = cloud_grasp(band, top - depth)
            narrowest = min(narrowest, min(b.width, b.length))
            if min(b.width, b.length) > min(max_width, narrowest + NECK_WIDENING):  # the band reached the shoulder
                break
        if depth >= NECK_DEPTH - 1e-9:
            g = cloud_grasp(cloud[z > top - depth], top - depth)
            if min(g.width, g.length) > max_width:
                break
            best = g
        depth += NECK_STEP
    return best


RIM_DEPTH = 0.008  # metres the inside lies below the top at least: a vessel (a plate's floor: 1.3 cm down)
RIM_BAND = 0.006  # metres under the top that are the rim's top
RIM_INSIDE = 0.03  # metres in from the footprint's edges where the inside is looked at
RIM_PAD = 0.025  # metres of wall the finger pads close on at most
RIM_MIN_PAD = 0.008  # ... and at least
FAR_PART = 0.25  # of the footprint's far half, beyond this: the far part of what a camera sees
FAR_LOW = 0.3  # ... of which this share stands RIM_DEPTH under the top: a vessel's far inner wall
RIM_EDGE = 0.015  # metres inside the footprint's edge the rim's top may begin
RIM_LINE = 0.015  # metres either side of the pinch's line that its rim points are taken from
RIM_WALL = (0.004, 0.02)  # metres: the wall thickness read off the rim is kept within these


def _inner(cloud: np.ndarray, whole: CloudGrasp) -> np.ndarray:
    """Which points lie RIM_INSIDE or more inside the footprint's rectangle."""
    major = np.array([math.cos(whole.major_yaw), math.sin(whole.major_yaw)])
    rel = cloud[:, :2] - np.array([whole.x, whole.y])
    a, b = rel @ major, rel @ np.array([-major[1], major[0]])
    return (np.abs(a) < whole.length / 2 - RIM_INSIDE) & (np.abs(b) < whole.width / 2 - RIM_INSIDE)


def is_vessel(cloud: np.ndarray, whole: CloudGrasp, viewpoint=None) -> bool:
    """The cloud (`whole`: its cloud_grasp) may be a vessel's: the inside lies RIM_DEPTH or more under the
    top (not a book's or a box's flat top; a dome's does too, but its top is not at the edge, which
    rim_grasp checks where it pinches); or, seen from `viewpoint` (xy) too low to see the inside's floor (a
    mug), its far part shows a wall standing under the top (a solid object's far part shows only its top)."""
    inner = _inner(cloud, whole)
    if inner.sum() >= 20 and float(np.median(cloud[inner, 2])) <= whole.top - RIM_DEPTH:
        return True
    if viewpoint is None:
        return False
    away = np.array([whole.x, whole.y]) - np.asarray(viewpoint, dtype=np.float64)[:2]
    away /= max(float(np.linalg.norm(away)), 1e-9)
    along = (cloud[:, :2] - np.array([whole.x, whole.y])) @ away
    far = cloud[along > FAR_PART * float(along.max())]
    return len(far) >= 20 and float(np.mean(far[:, 2] < whole.top - RIM_DEPTH)) >= FAR_LOW


def rim_grasp(cloud: np.ndarray, support_z: float | None, toward, opening: float) -> CloudGrasp | None:
    """The first of `rim_grasps`, or None."""
    found = rim_grasps(cloud, support_z, toward, opening)
    return found[0] if found else None


def rim_grasps(cloud: np.ndarray, support_z: float | None, toward, opening: float) -> list[CloudGrasp]:
    """A pinch of a vessel's wall (a plate's rim, a bowl's side, a tray's edge) where the whole is too wide:
    on the rim across from the centre towards `toward` (the shoulder, xy), along the footprint's axis nearest
    that way (or turned from it round the near side, where that line meets no rim seen), the fingers
    (`opening` apart) closing across the wall, their tips above the support and above the inside where the
    inner finger goes down (a tray's divider in the middle may stand as high as its rim). Its `width` is the
    wall's as seen, `length` the footprint's along the rim, `bottom` what the finger tips stay above. None
    when the cloud is no vessel (`is_vessel`), or the top is not at the edge on that side (a ball's is in the
    middle), or the pads find no room (the inner finger would come down on it). All the pinches found, in that
    order, RIM_APART or more from each other (a neighbour's box may block the first)."""
    whole = cloud_grasp(cloud, support_z)
    if not is_vessel(cloud, whole, toward):
        return []
    centre = np.array([whole.x, whole.y])
    major = np.array([math.cos(whole.major_yaw), math.sin(whole.major_yaw)])
    minor = np.array([-major[1], major[0]])
    want = np.asarray(toward, dtype=np.float64)[:2] - centre
    t = math.atan2(want[1], want[0])
    # across an edge of the footprint first (a tray's), then round the near side (a bowl's rim, where the
    # line straight at the robot shows none of it)
    axes = sorted((v for v in (major, -major, minor, -minor) if v @ want > 0), key=lambda v: -float(v @ want))
    turns = [np.array([math.cos(t + k), math.sin(t + k)]) for k in RIM_TURNS]
    out = []
    for d in axes + turns:
        g = _pinch(cloud, whole, d, opening)
        if g is not None and all(math.hypot(g.x - o.x, g.y - o.y) > RIM_APART for o in out):
            out.append(g)
    return out


RIM_APART = 0.03  # metres between two pinches rim_grasps offers
RIM_TURNS = (0.0, 0.4, -0.4, 0.8, -0.8)  # radians from the direction towards the robot a pinch may be tried


def _pinch(cloud: np.ndarray, whole: CloudGrasp, d: np.ndarray, opening: float) -> CloudGrasp | None:
    """rim_grasp's pinch on the rim where the line from the footprint's centre along `d` meets it."""
    xy, z = cloud[:, :2], cloud[:, 2]
    centre = np.array([whole.x, whole.y])
    rim = z > whole.top - RIM_BAND
    along, across = (xy - centre) @ d, (xy - centre) @ np.array([-d[1], d[0]])
    near_line = np.abs(across) < RIM_LINE
    line = rim & near_line
    if line.sum() < 3:
        return None
    outer = float(along[line].max())
    if outer < float(along[near_line].max()) - RIM_EDGE:
        return None  # the top is not at the edge: a ball's, a pile's (a rim's top is its outermost)
    wall = float(np.clip(outer - np.percentile(along[line & (along > outer - RIM_WALL[1] * 2)], 5), *RIM_WALL))
    pinch = centre + d * (outer - wall / 2)
    # the inner finger goes down opening/2 inside the pinch: above what is seen there
    near_in = np.linalg.norm(xy - (pinch - d * opening / 2), axis=1) < 0.02
    if near_in.sum() >= 5:
        inside = float(np.percentile(z[near_in], 90))
    else:  # hidden behind the near wall, so below the line of sight over it: as deep as the inside seen
        low = (z < whole.top - RIM_DEPTH) & (_inner(cloud, whole) | (along < -0.02))
        inside = float(np.percentile(z[low], 10)) if low.sum() >= 5 else whole.top
    # what the tips stay above (approach.grasp_height keeps them TIP_CLEAR over `bottom`)
    bottom = max(whole.bottom, inside - 0.002, whole.top - RIM_PAD)
    if whole.top - (bottom + TIP_CLEAR) < RIM_MIN_PAD:
        return None
    major = np.array([math.cos(whole.major_yaw), math.sin(whole.major_yaw)])
    span = whole.length if abs(float(d @ major)) < 0.5 else whole.width
    # the rim runs across d: that is the grasp's long axis, and the fingers close along d
    return CloudGrasp(float(pinch[0]), float(pinch[1]), math.atan2(d[0], -d[1]), wall, span, whole.top, bottom)


@dataclass(frozen=True)
class Plane:
    """A horizontal support seen in a view: its height and the world xy of its seen points."""

    z: float
    xy: np.ndarray  # N x 2


def support_plane(points: np.ndarray, nrm: np.ndarray, near_xy, radius: float = 0.9, min_area: float = 0.06,
                  min_z: float = 0.15, max_z: float = 1.6, bin_m: float = 0.01, cell: float = 0.02,
                  prefer_z: float | None = None) -> Plane | None:
    """The highest large horizontal plane within `radius` (horizontally) of `near_xy`: upward-facing points
    binned by height; from the highest bin down, the first whose points (with its neighbour bins') cover at
    least `min_area` square metres of `cell`-sized floor cells (an area, not a pixel count: a box top close
    to the camera has as many pixels as a table top far away). With `prefer_z` (the height the selected image
    shows the surface at), the large plane nearest that height instead: a plate or a tray lying on a counter is
    a large plane too, a little above the counter, and an object put on it does not rest on the counter."""
    with np.errstate(invalid="ignore"):
        ok = (np.isfinite(points).all(-1) & (nrm[..., 2] > UP) & (points[..., 2] > min_z) & (points[..., 2] < max_z)
              & (np.linalg.norm(points[..., :2] - np.asarray(near_xy)[:2], axis=-1) < radius))
    pts = points[ok]
    if len(pts) < 10:
        return None
    bins = np.floor(pts[:, 2] / bin_m).astype(int)
    best = None
    for b in np.unique(bins)[::-1]:
        inl = np.abs(bins - b) <= 1
        cells = np.unique(np.floor(pts[inl, :2] / cell).astype(int), axis=0)
        if len(cells) * cell * cell < min_area:
            continue
        plane = Plane(float(np.median(pts[inl, 2])), pts[inl, :2])
        if prefer_z is None:
            return plane
        if best is None or abs(plane.z - prefer_z) < abs(best.z - prefer_z):
            best = plane
        elif plane.z < prefer_z:
            break  # lower still is farther from the preferred height
    return best


SPARE_ROOM = 0.05  # metres of free surface beyond a spot's footprint that make it a safe one


def free_spots(plane: Plane, points: np.ndarray, radius: float, shoulder_xy, max_reach: float,
               clearance: float = 0.015, cell: float = 0.01, edge_margin: float = 0.02,
               footprint: tuple[float, float] | None = None,
               yaws: tuple[float, ...] = (0.0, math.pi / 4, math.pi / 2, 3 * math.pi / 4),
               yaw_of: Callable[[np.ndarray], np.ndarray] | None = None, overhang: float = 0.0) -> list[tuple]:
    """Spots (x, y, reach, yaw) on `plane` where the held object fits: every cell within `edge_margin` of its
    footprint is a seen plane cell, and no point stands more than `clearance` above the plane there; within
    `max_reach` of the shoulder; those with SPARE_ROOM more around them first, then nearest the shoulder first.
    The footprint is a disk of `radius` (yaw None), or with `footprint` (length, width) that rectangle turned
    to the first of `yaws` (the object's long axis) that fits: a phone 15 cm long fits a gap a 17 cm disk
    does not. With `yaw_of` the yaw is not free: it maps cell centres (N, 2) to the yaws (N, k) the hand can
    give the object there (a hand leaning out from the shoulder turns it with the direction it reaches in),
    the first that fits (to within half a step of YAW_STEPS) wins. With `overhang` (a share of the footprint's
    size) only the footprint shrunk by that share must lie on seen free plane, its edge may reach past the
    plane's edge or over unseen cells; no point may stand above the plane under any of it: a plate 27 cm
    across rests on a nightstand top with its rim over the edge, its centre well inside."""
    from scipy import ndimage

    half = radius if footprint is None else 0.5 * math.hypot(*footprint)
    margin = 0.05 + overhang * half  # the grid holds what stands under an edge over the plane's edge too
    lo = plane.xy.min(0) - margin
    hi = plane.xy.max(0) + margin
    shape = tuple(np.ceil((hi - lo) / cell).astype(int) + 1)
    seen = np.zeros(shape, bool)
    ij = np.floor((plane.xy - lo) / cell).astype(int)
    seen[ij[:, 0], ij[:, 1]] = True
    seen = ndimage.binary_closing(seen, iterations=2)  # fill the gaps between sampled pixels
    with np.errstate(invalid="ignore"):
        above = np.isfinite(points).all(-1) & (points[..., 2] > plane.z + clearance) & (points[..., 2] < plane.z + 0.6)
    blocked = np.zeros(shape, bool)
    ij = np.floor((points[above][:, :2] - lo) / cell).astype(int)
    inside = (ij >= 0).all(1) & (ij[:, 0] < shape[0]) & (ij[:, 1] < shape[1])
    blocked[ij[inside, 0], ij[inside, 1]] = True
    free = seen & ~blocked

    def structures(share: float) -> list[tuple]:
        if footprint is None:
            return [(None, _disk(share * radius + edge_margin, cell))]
        return [(yaw, _rectangle(share * footprint[0] + 2 * edge_margin, share * footprint[1] + 2 * edge_margin,
                                 yaw, cell)) for yaw in yaws]

    if footprint is not None and yaw_of is not None:
        yaws = tuple(k * math.pi / YAW_STEPS for k in range(YAW_STEPS))
    shapes = structures(1.0)
    fits = np.stack([ndimage.binary_erosion(free, structure=structure, border_value=0) for _, structure in shapes])
    if overhang > 0.0:
        clear = np.stack([ndimage.binary_erosion(~blocked, structure=structure, border_value=1)
                          for _, structure in shapes])
        fits = clear & np.stack([ndimage.binary_erosion(free, structure=structure, border_value=0)
                                 for _, structure in structures(1.0 - overhang)])
    cells = np.argwhere(fits.any(0))
    if not len(cells):
        return []
    xy = lo + (cells + 0.5) * cell
    if yaw_of is None:  # the first shape that fits
        found = np.array([shapes[k][0] for k in np.argmax(fits[:, cells[:, 0], cells[:, 1]], axis=0)], dtype=object)
        ok = np.ones(len(cells), bool)
    else:  # the first of the hand's yaws there whose (nearest) rectangle fits
        candidates = np.asarray(yaw_of(xy), dtype=np.float64).reshape(len(xy), -1)
        k = np.round(np.mod(candidates, math.pi) / (math.pi / YAW_STEPS)).astype(int) % YAW_STEPS
        fit = fits[k, cells[:, 0, None], cells[:, 1, None]]
        ok = fit.any(1)
        found = candidates[np.arange(len(cells)), np.argmax(fit, axis=1)]
    reach = np.linalg.norm(xy - np.asarray(shoulder_xy)[:2], axis=1)
    keep = np.nonzero(ok & (reach <= max_reach))[0]
    # spots with room to spare around the object first (an object put down 2 cm from the front edge, where
    # the nearest spots are, fell off it), then the rest; nearest the shoulder first within each
    room = ndimage.distance_transform_edt(free) * cell  # metres to the nearest edge, unseen or occupied cell
    tight = room[cells[:, 0], cells[:, 1]] < radius + edge_margin + SPARE_ROOM
    order = keep[np.lexsort((reach[keep], tight[keep]))]
    return [(float(xy[n, 0]), float(xy[n, 1]), float(reach[n]), None if found[n] is None else float(found[n]))
            for n in order]


YAW_STEPS = 12  # rectangles over a half turn where the hand decides the object's yaw (15 degree steps)


def _disk(radius: float, cell: float) -> np.ndarray:
    r = int(math.ceil(radius / cell))
    yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
    return xx ** 2 + yy ** 2 <= r ** 2


def _rectangle(length: float, width: float, yaw: float, cell: float) -> np.ndarray:
    """Grid cells (first index x, second y) covered by a length x width rectangle along `yaw`, centred."""
    r = int(math.ceil(0.5 * math.hypot(length, width) / cell))
    ii, jj = np.mgrid[-r:r + 1, -r:r + 1] * cell
    a = ii * math.cos(yaw) + jj * math.sin(yaw)
    b = -ii * math.sin(yaw) + jj * math.cos(yaw)
    return (np.abs(a) <= length / 2 + cell / 2) & (np.abs(b) <= width / 2 + cell / 2)


def spread(spots: list[tuple[float, float, float]], n: int, min_gap: float = 0.06) -> list[tuple[float, float, float]]:
    """Up to `n` of `spots` (kept in order) at least `min_gap` apart: alternatives that differ."""
    out: list[tuple[float, float, float]] = []
    for s in spots:
        if all(math.dist(s[:2], o[:2]) >= min_gap for o in out):
            out.append(s)
            if len(out) == n:
                break
    return out


def pixel_inside(mask: np.ndarray) -> tuple[int, int] | None:
    """(u, v) of the mask's pixel nearest its centroid: a point that lies on the segment, for a user (or a
    simulated one) pointing at it. None for an empty mask."""
    vs, us = np.nonzero(mask)
    if len(us) == 0:
        return None
    k = int(np.argmin((us - us.mean()) ** 2 + (vs - vs.mean()) ** 2))
    return int(us[k]), int(vs[k])
