"""Built-in segmenters (role `segmenter`, contract in `plugins/roles/segmentation.py`) and what they share.

- `OracleMasks` ("oracle-masks", retrieval/oracle_masks.py): the simulator's instance masks (the dataset's
  `.seg.png`), made class- and identity-agnostic. An oracle: it reads ground truth, standing in for SEEM /
  SAM in the paper; kept in a module of its own, apart from the default's.
- `RGBDSegmenter` ("rgbd"): RGB and depth only. Floor (from the camera pose and depth) is background;
  the rest is cut along depth jumps, concave creases (an object meets the surface it stands on) and
  colour edges; connected components become segments, the cut lines are given back to the segment on
  the same surface, and large vertical planes reaching above furniture height (walls) are background.

Both return labels 1..N ordered by each segment's first pixel in raster order (`relabel_spatial`), so a
label says where a segment is, never which entity it is. Reads files, never imports worlds/.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from plugins.roles.segmentation import SegmentationError
from plugins.rotations import quat_to_matrix
from plugins.types import ImageRecord


def make_segmenter(choice: dict[str, Any] | str) -> Any:
    """The segmenter `{"name": ..., "config": {...}}` (or a bare name) from the plugin registry."""
    from plugins import Registry

    if isinstance(choice, str):
        choice = {"name": choice}
    if not isinstance(choice, dict) or not isinstance(choice.get("name"), str):
        raise SegmentationError(f"a segmenter choice is a name or {{'name': ..., 'config': {{...}}}}, "
                                f"got {choice!r:.80}")
    return Registry().create("segmenter", choice["name"], choice.get("config") or {})


def relabel_spatial(labels: np.ndarray, min_pixels: int = 1) -> np.ndarray:
    """Any integer label image -> int32 labels 1..N by each segment's first pixel in raster order; 0 and
    segments smaller than `min_pixels` become 0. The output depends only on which pixels share a label."""
    flat = np.asarray(labels).ravel()
    values, first, inverse, counts = np.unique(flat, return_index=True, return_inverse=True, return_counts=True)
    keep = (values != 0) & (counts >= min_pixels)
    order = np.argsort(np.where(keep, first, flat.size + 1), kind="stable")
    lut = np.zeros(len(values), np.int32)
    lut[order[: int(keep.sum())]] = np.arange(1, int(keep.sum()) + 1, dtype=np.int32)
    return lut[inverse].reshape(np.shape(labels))


def check_images(rgb: np.ndarray, depth: np.ndarray | None) -> None:
    """SegmentationError unless `rgb` is uint8 H×W×3 and `depth` (if given) H×W like it."""
    if not (isinstance(rgb, np.ndarray) and rgb.dtype == np.uint8 and rgb.ndim == 3 and rgb.shape[2] == 3):
        raise SegmentationError(f"rgb must be uint8 H×W×3, got {getattr(rgb, 'dtype', type(rgb))} "
                                f"{getattr(rgb, 'shape', '')}")
    if depth is not None and (not isinstance(depth, np.ndarray) or depth.shape != rgb.shape[:2]):
        raise SegmentationError(f"depth must be H×W like the image {rgb.shape[:2]}, got "
                                f"{getattr(depth, 'shape', type(depth))}")


def sibling(path: Path | str, suffix: str) -> Path:
    """`<name>.png` -> `<name><suffix>` (the dataset's layout: `.seg.png`, `.depth.png` beside the image)."""
    path = Path(path)
    return path.with_name(path.name.removesuffix(".png") + suffix)




def _norm3(v: np.ndarray) -> np.ndarray:
    """|v| over the last axis (length 3), bit for bit `np.linalg.norm(v, axis=-1)`: a reduction over a
    length-3 axis pays numpy's loop set-up per pixel, three strided products do not."""
    return np.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1] + v[..., 2] * v[..., 2])


def _dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(a * b).sum(-1) for a last axis of 3, in the same order (so the same bits), without the reduction."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """`np.cross(a, b)` over a last axis of 3, bit for bit, in a sixth of its time (it moves axes and
    broadcasts for the general case)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def _shift(a: np.ndarray, dy: int, dx: int, fill=0) -> np.ndarray:
    """a[y + dy, x + dx] at (y, x); `fill` outside."""
    out = np.full_like(a, fill)
    h, w = a.shape[:2]
    ys, yd = (slice(dy, h), slice(0, h - dy)) if dy >= 0 else (slice(0, h + dy), slice(-dy, h))
    xs, xd = (slice(dx, w), slice(0, w - dx)) if dx >= 0 else (slice(0, w + dx), slice(-dx, w))
    out[yd, xd] = a[ys, xs]
    return out


def _label_extremes(labels: np.ndarray, values: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Per label 0..n-1, the minimum and maximum of each column of `values` (inf / -inf for an absent label):
    one radix sort of the labels and a `reduceat` per column, where `ufunc.at` took 10 ms an image."""
    order = np.argsort(labels, kind="stable")
    ordered = labels[order]
    starts = np.flatnonzero(np.r_[True, ordered[1:] != ordered[:-1]]) if len(ordered) else np.zeros(0, int)
    present = ordered[starts]
    lo = np.full((n, values.shape[1]), np.inf)
    hi = np.full((n, values.shape[1]), -np.inf)
    sorted_values = values[order]
    lo[present] = np.minimum.reduceat(sorted_values, starts, axis=0) if len(starts) else lo[present]
    hi[present] = np.maximum.reduceat(sorted_values, starts, axis=0) if len(starts) else hi[present]
    return lo, hi


CREASE_STEPS = ((0, 2), (2, 0), (2, 2), (2, -2))  # pixel steps creases are measured over; merges use the first two


def _crease(points: np.ndarray, normals: np.ndarray, dy: int, dx: int) -> np.ndarray:
    """(n_q − n_p)·(q − p)/|q − p| for q the pixel (dy, dx) from p: below zero where the surface bends
    concave between them (an object standing on its support), above zero where convex (a top's edge)."""
    d = _shift(points, dy, dx) - points
    d /= (_norm3(d) + 1e-9)[..., None]
    return _dot3(_shift(normals, dy, dx) - normals, d)


class RGBDSegmenter:
    """Class-agnostic segments from RGB + depth (+ the camera pose, which the robot knows).

    Config (all in metres / pixels / unitless): `fov_y` (radians; the explorer's camera), `floor_height`
    (points this low with an upward normal are floor), `jump` (relative depth step that is an occlusion
    edge), `concave` (how concave a crease must be to cut: −(n₂−n₁)·d̂), `colour` (Lab gradient that is an
    edge), `wall_height` (a vertical plane reaching this high is a wall), `wall_width` (or this wide),
    `min_pixels` (smaller segments are dropped), `grow` (passes that give cut lines back to segments).
    Without a camera pose, nothing is removed as floor or wall; without depth, only colour edges cut.
    """

    def __init__(self, fov_y: float = 1.3, floor_height: float = 0.03, jump: float = 0.04,
                 concave: float = 0.35, colour: float = 14.0, wall_height: float = 1.45,
                 wall_width: float = 2.2, min_pixels: int = 12, grow: int = 3):
        values = dict(fov_y=fov_y, floor_height=floor_height, jump=jump, concave=concave, colour=colour,
                      wall_height=wall_height, wall_width=wall_width, min_pixels=min_pixels, grow=grow)
        for k, v in values.items():
            if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v) or v < 0:
                raise SegmentationError(f"rgbd: {k} must be a non-negative number, got {v!r}")
        if not 0 < fov_y < np.pi:
            raise SegmentationError(f"rgbd: fov_y must be in (0, π) radians, got {fov_y!r}")
        self.__dict__.update(values)
        self.min_pixels, self.grow = int(min_pixels), int(grow)
        self.version = "rgbd-v1-" + "-".join(f"{v:g}" for v in values.values())

    # -- geometry -------------------------------------------------------------------------------------------
    def _points(self, depth_m: np.ndarray, record: ImageRecord) -> tuple[np.ndarray, np.ndarray | None]:
        """Points in the world frame when the record has a camera pose (x, y, z, qw, qx, qy, qz: SAPIEN
        camera frame, x forward, y left, z up), else in the camera frame with z up; and the camera centre."""
        h, w = depth_m.shape
        f = (h / 2) / np.tan(self.fov_y / 2)
        u = (np.arange(w) - (w - 1) / 2) / f
        v = (np.arange(h) - (h - 1) / 2) / f
        forward = depth_m
        left = -u[None, :] * depth_m
        up = -v[:, None] * depth_m
        cam = np.stack([forward, left, up], -1)
        pose = tuple(record.camera_pose or ())
        if len(pose) != 7:
            return cam, None
        rot = quat_to_matrix(pose[3:])
        centre = np.asarray(pose[:3], float)
        return cam @ rot.T + centre, centre

    @staticmethod
    def _normals(points: np.ndarray, centre: np.ndarray) -> np.ndarray:
        dx = _shift(points, 0, 1) - _shift(points, 0, -1)
        dy = _shift(points, 1, 0) - _shift(points, -1, 0)
        n = _cross3(dx, dy)
        n /= (_norm3(n) + 1e-12)[..., None]
        flip = _dot3(n, centre - points) < 0
        n[flip] *= -1
        return n

    # -- cuts -----------------------------------------------------------------------------------------------
    def _depth_jumps(self, depth_m: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """Occlusion edges: a step in inverse depth (affine on a plane) that neither neighbouring step
        explains, so slanted planes and creases do not count."""
        inv = np.where(valid, 1.0 / np.maximum(depth_m, 1e-3), 0.0)
        edge = np.zeros(depth_m.shape, bool)
        for dy, dx in ((0, 1), (1, 0)):
            s = _shift(inv, dy, dx) - inv                    # step from p to p + 1
            prev = _shift(s, -dy, -dx)                       # step from p - 1 to p
            nxt = _shift(s, dy, dx)                          # step from p + 1 to p + 2
            t = self.jump * np.maximum(inv, _shift(inv, dy, dx))
            jump = (np.abs(s) > t) & (np.abs(s - prev) > t) & (np.abs(s - nxt) > t)
            jump |= valid != _shift(valid, dy, dx, False)   # depth to nothing
            edge |= jump | _shift(jump, -dy, -dx)            # both sides of the step
        return edge

    def _concave(self, creases: dict[tuple[int, int], np.ndarray]) -> np.ndarray:
        """Concave creases: (n_q − n_p)·(q − p)/|q − p| (`_crease`) well below zero, p and q two pixels apart."""
        edge = np.zeros(next(iter(creases.values())).shape, bool)
        for (dy, dx), crease in creases.items():
            cut = crease < -self.concave
            edge |= cut | _shift(cut, -dy, -dx)
        return edge

    def _colour_edges(self, rgb: np.ndarray) -> np.ndarray:
        import cv2

        lab = cv2.cvtColor(cv2.GaussianBlur(rgb, (3, 3), 0), cv2.COLOR_RGB2LAB).astype(np.float32)
        gx = cv2.Sobel(lab, cv2.CV_32F, 1, 0, ksize=3) / 4
        gy = cv2.Sobel(lab, cv2.CV_32F, 0, 1, ksize=3) / 4
        mag = np.sqrt((gx ** 2 + gy ** 2).sum(-1))
        return mag > self.colour

    # -- segments -------------------------------------------------------------------------------------------
    def _grow(self, labels: np.ndarray, open_: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        """Give unlabelled `open_` pixels the label of the 4-neighbour nearest in depth (within `jump`)."""
        for _ in range(self.grow):
            todo = open_ & (labels == 0)
            if not todo.any():
                break
            best = np.zeros_like(labels)
            best_gap = np.full(depth_m.shape, np.inf)
            for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0)):
                lab = _shift(labels, dy, dx)
                gap = np.abs(_shift(depth_m, dy, dx) - depth_m)
                ok = todo & (lab > 0) & (gap < best_gap) & (gap <= self.jump * 2 * np.maximum(depth_m, 0.1))
                best[ok], best_gap[ok] = lab[ok], gap[ok]
            labels = np.where(best > 0, best, labels)
        return labels

    def _merge_convex(self, labels: np.ndarray, creases: dict[tuple[int, int], np.ndarray],
                      jumps: np.ndarray) -> np.ndarray:
        """Join neighbouring segments whose common boundary is mostly a convex crease (the faces of one
        piece of furniture: a top in an accent colour over its body). An object meets its support along a
        concave crease or a depth jump, so it stays apart."""
        n = int(labels.max())
        if n < 2:
            return labels
        pair_all, pair_convex = [], []
        for dy, dx in ((0, 2), (2, 0)):
            other = _shift(labels, dy, dx)
            across = (labels > 0) & (other > 0) & (labels != other) & ~jumps & ~_shift(jumps, dy, dx, True)
            if not across.any():
                continue
            c = creases[dy, dx]
            a, b = labels[across], other[across]
            key = np.minimum(a, b).astype(np.int64) * (n + 1) + np.maximum(a, b)
            pair_all.append(key)
            pair_convex.append(key[c[across] > self.concave])
        if not pair_all:
            return labels
        keys, counts = np.unique(np.concatenate(pair_all), return_counts=True)
        convex = dict(zip(*np.unique(np.concatenate(pair_convex), return_counts=True), strict=True))
        parent = np.arange(n + 1)

        def root(i: int) -> int:
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        for key, count in zip(keys.tolist(), counts.tolist(), strict=True):
            if count >= 3 and convex.get(key, 0) >= 0.5 * count:
                a, b = root(key // (n + 1)), root(key % (n + 1))
                parent[max(a, b)] = min(a, b)
        lut = np.array([root(i) for i in range(n + 1)])
        return lut[labels]

    def _background_segments(self, labels: np.ndarray, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """Labels of walls (vertical planes reaching above furniture, wider than furniture, or filling the
        view) and ceilings (downward planes above furniture)."""
        n = int(labels.max())
        if n == 0:
            return np.zeros(0, int)
        flat = labels.ravel()
        fg = flat > 0
        cnt = np.bincount(flat[fg], minlength=n + 1).astype(float)
        nz = np.bincount(flat[fg], weights=normals.reshape(-1, 3)[fg, 2], minlength=n + 1) / np.maximum(cnt, 1)
        anz = np.bincount(flat[fg], weights=np.abs(normals.reshape(-1, 3)[fg, 2]), minlength=n + 1)
        vertical = anz / np.maximum(cnt, 1) < 0.25
        lo, hi = _label_extremes(flat[fg], points.reshape(-1, 3)[fg], n + 1)
        top, bottom = hi[:, 2], lo[:, 2]
        width = np.linalg.norm(hi[:, :2] - lo[:, :2], axis=1)
        borders = sum(np.isin(np.arange(n + 1), np.unique(edge)) for edge in
                      (labels[0], labels[-1], labels[:, 0], labels[:, -1]))
        fills = (cnt > 0.5 * labels.size) & (borders >= 3)
        wall = vertical & ((top >= self.wall_height) | (width >= self.wall_width) | fills)
        ceiling = (nz < -0.8) & (bottom >= self.wall_height)
        return np.nonzero((wall | ceiling) & (cnt > 0))[0]

    def segment(self, rgb: np.ndarray, depth: np.ndarray | None, record: ImageRecord) -> np.ndarray:
        import cv2

        check_images(rgb, depth)
        cut = np.zeros(rgb.shape[:2], bool)
        if depth is None:
            valid = np.ones(rgb.shape[:2], bool)
            depth_m = np.ones(rgb.shape[:2])
            points = centre = None
        else:
            depth_m = depth.astype(np.float64) / 1000.0
            valid = depth > 0
            points, centre = self._points(depth_m, record)
            cut |= self._depth_jumps(depth_m, valid)
        background = ~valid
        jumps = cut.copy() if depth is not None else np.zeros(rgb.shape[:2], bool)
        normals = None
        if points is not None:
            normals = self._normals(points, centre if centre is not None else np.zeros(3))
            creases = {step: _crease(points, normals, *step) for step in CREASE_STEPS}
            cut |= self._concave(creases)
            if centre is not None:  # world frame: z is height above the floor
                background |= (points[..., 2] < self.floor_height) & (normals[..., 2] > 0.8)
        open_ = ~background
        cut |= self._colour_edges(rgb)
        _, labels = cv2.connectedComponents((open_ & ~cut).astype(np.uint8), connectivity=4)
        labels = relabel_spatial(labels, self.min_pixels)
        labels = self._grow(labels, open_, depth_m)
        if normals is not None:
            labels = self._merge_convex(labels, creases, jumps)
        if centre is not None and normals is not None:
            drop = self._background_segments(labels, points, normals)
            if len(drop):
                labels[np.isin(labels, drop)] = 0
        return relabel_spatial(labels, self.min_pixels)
