"""The segmentation-overlay stream: masks painted over the image, then encoded by a visual encoder.

The overlay makes object extents visible to a frozen encoder that never saw masks (RelaX-Former's
segmentation stream). Masks come from a segmenter of the `segmenter` role (`plugins/roles/segmentation.py`;
default `oracle-masks`, the dataset's ground-truth masks made class-agnostic) through `PathSegmenter`,
which finds the image's depth and record from its path. Colours carry no identity: each image's segments
are renumbered by their first pixel in raster order and take the palette colour of that rank, so the same
object gets different colours in different images and two images with the same layout the same colours.

A plain `segmenter(image, path) -> int H×W` callable with a `version` attribute still works.
"""

from __future__ import annotations

import colorsys
import json
from collections import OrderedDict
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from plugins.types import ImageRecord, Pose2D
from retrieval.encoders.base import check_images, content_hash

Segmenter = Callable[[np.ndarray, Path | None], np.ndarray]

PALETTE_SIZE = 24


def _records_beside(root: Path) -> dict[str, dict[str, Any]]:
    """The records of `root/exploration.json` (dataset and explorer cache layout) by image file name."""
    try:
        data = json.loads((root / "exploration.json").read_text())
        return {Path(r["path"]).name: r for r in data.get("images", []) if isinstance(r, dict) and "path" in r}
    except (OSError, ValueError, TypeError, KeyError):
        return {}


class PathSegmenter:
    """`(image, path) -> labels` through a segmenter of the `segmenter` role.

    From `<dir>/images/<name>.png` it reads `<name>.depth.png` (when present) and the image's record from
    `<dir>/exploration.json` (camera pose, meta), with `visible` / `bbox` removed and `meta.seg` /
    `meta.depth` made absolute; an image without one gets a bare record. Masks are memoised for the last
    `memo` (path, pixels) pairs, because the feature cache asks for a key before it asks for features."""

    def __init__(self, segmenter, memo: int = 64):
        self.segmenter = segmenter
        self.version = segmenter.version
        self._records: dict[Path, dict[str, dict[str, Any]]] = {}
        self._memo: OrderedDict[tuple[str, str], np.ndarray] = OrderedDict()
        self._memo_size = memo

    def record(self, path: Path) -> ImageRecord:
        root = path.parent.parent
        if root not in self._records:
            self._records[root] = _records_beside(root)
        found = self._records[root].get(path.name)
        base = path.with_name(path.name.removesuffix(".png"))
        meta = {"seg": f"{base}.seg.png", "depth": f"{base}.depth.png"}
        if found is None:
            return ImageRecord(image_id=base.name, path=str(path), base_pose=Pose2D(0.0, 0.0, 0.0), meta=meta)
        rec = ImageRecord.from_dict(found).without_ground_truth()
        for k in ("seg", "depth"):
            if isinstance(rec.meta.get(k), str):
                meta[k] = str(root / rec.meta[k])
        return ImageRecord(image_id=rec.image_id, path=str(path), base_pose=rec.base_pose,
                           waypoint=rec.waypoint, camera_pose=rec.camera_pose, meta={**rec.meta, **meta})

    def __call__(self, image: np.ndarray, path: Path | None) -> np.ndarray:
        if path is None:
            raise ValueError("the overlay's segmenter needs the image's path to find its depth and record")
        path = Path(path)
        key = (str(path), content_hash(image))
        if key in self._memo:
            self._memo.move_to_end(key)
            return self._memo[key]
        record = self.record(path)
        depth_path = Path(record.meta["depth"])
        depth = None
        if depth_path.exists():
            with Image.open(depth_path) as im:
                depth = np.asarray(im).astype(np.uint16)
        labels = np.asarray(self.segmenter.segment(image, depth, record))
        if labels.shape != image.shape[:2]:
            raise ValueError(f"{path}: segmenter {self.version} gave labels {labels.shape} for an image "
                             f"{image.shape[:2]}")
        self._memo[key] = labels
        while len(self._memo) > self._memo_size:
            self._memo.popitem(last=False)
        return labels


def SegFileSegmenter() -> PathSegmenter:  # the former class name, kept for callers
    """The ground-truth masks of the dataset (`oracle-masks`), as the overlay's default."""
    from retrieval.oracle_masks import OracleMasks

    return PathSegmenter(OracleMasks())


def _palette(n: int) -> np.ndarray:
    """A fixed, well-spread colour per rank 1..n (golden-ratio hues, repeating after PALETTE_SIZE)."""
    colours = np.zeros((n + 1, 3), np.float32)
    for i in range(1, n + 1):
        colours[i] = colorsys.hsv_to_rgb((((i - 1) % PALETTE_SIZE + 1) * 0.618033988749895) % 1.0, 0.9, 1.0)
    return colours * 255


def overlay_masks(image: np.ndarray, seg: np.ndarray, alpha: float = 0.5, edges: bool = True) -> np.ndarray:
    """Blend each segment (label > 0) with the palette colour of its rank in this image (segments ordered
    by first pixel in raster order, whatever their labels); optionally darken segment boundaries."""
    from retrieval.segmenters import relabel_spatial

    seg = relabel_spatial(seg)
    img = image.astype(np.float32)
    fg = seg > 0
    colours = _palette(int(seg.max()) if seg.size else 0)[seg]
    img[fg] = (1 - alpha) * img[fg] + alpha * colours[fg]
    if edges:
        edge = np.zeros_like(fg)
        edge[:-1] |= seg[:-1] != seg[1:]
        edge[:, :-1] |= seg[:, :-1] != seg[:, 1:]
        img[edge] *= 0.3
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)


class SegOverlay:
    """Image encoder for the overlay stream: `segmenter` → `overlay_masks` → `base` encoder."""

    def __init__(self, base, segmenter=None, alpha: float = 0.5):
        """`segmenter`: a `segmenter`-role object (has `segment`), a `(image, path)` callable, or None for
        `oracle-masks`."""
        self.base = base
        if segmenter is None:
            segmenter = SegFileSegmenter()
        elif hasattr(segmenter, "segment"):
            segmenter = PathSegmenter(segmenter)
        self.segmenter = segmenter
        self.alpha = alpha
        self.dim = base.dim
        seg_version = getattr(self.segmenter, "version", type(self.segmenter).__name__)
        self.version = f"sog2({seg_version},a{alpha})/{base.version}"  # 2: rank colours, not entity ids

    def _masks(self, images, paths) -> list[np.ndarray]:
        paths = list(paths) if paths is not None else [None] * len(images)
        if len(paths) != len(images):
            raise ValueError(f"{len(images)} images but {len(paths)} paths")
        return [self.segmenter(im, p) for im, p in zip(images, paths, strict=True)]

    def content_key(self, image: np.ndarray, path: Path | None = None) -> str:
        return content_hash(image, self.segmenter(image, path).astype(np.int32))

    def features(self, images: Sequence[np.ndarray], paths: Sequence[Path | None] | None = None,
                 ) -> dict[str, np.ndarray]:
        check_images(images)
        masks = self._masks(images, paths)
        painted = [overlay_masks(im, m, self.alpha) for im, m in zip(images, masks, strict=True)]
        return self.base.features(painted)

    def encode_images(self, images: Sequence[np.ndarray], paths=None) -> np.ndarray:
        return self.features(images, paths)["global"]
