"""Segmenter `oracle-masks`: the simulator's instance masks (the dataset's `.seg.png` beside each image),
made class- and identity-agnostic. An oracle: it reads ground truth, standing in for SEEM / SAM in the
paper. Its labels are ordered like every segmenter's (retrieval/segmenters.py `relabel_spatial`), so a label
says where a segment is, never which entity it is. Reads files, never imports worlds/.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from plugins.roles.segmentation import SegmentationError
from plugins.types import ImageRecord
from retrieval.data import DatasetError, load_seg
from retrieval.segmenters import check_images, relabel_spatial, sibling


class OracleMasks:
    """Ground-truth instance masks, class-agnostic: receptacles and objects alike become segments 1..N in
    raster order of their first pixel; segments under `min_pixels` are dropped.

    The mask file is `record.meta["seg"]` (absolute, or relative to `root`), else `<image>.seg.png`
    beside `record.path`."""

    def __init__(self, min_pixels: int = 8, root: str = ""):
        if isinstance(min_pixels, bool) or not isinstance(min_pixels, int) or min_pixels < 1:
            raise SegmentationError(f"oracle-masks: min_pixels must be a positive integer, got {min_pixels!r}")
        self.min_pixels = min_pixels
        self.root = Path(root) if root else Path()
        self.version = f"oracle-masks-v1-min{min_pixels}"

    def mask_path(self, record: ImageRecord) -> Path:
        given = record.meta.get("seg")
        if isinstance(given, str) and given:
            p = Path(given)
            return p if p.is_absolute() else self.root / p
        p = Path(record.path)
        return sibling(p if p.is_absolute() else self.root / p, ".seg.png")

    def segment(self, rgb: np.ndarray, depth: np.ndarray | None, record: ImageRecord) -> np.ndarray:
        check_images(rgb, depth)
        try:
            seg = load_seg(self.mask_path(record))
        except DatasetError as exc:
            raise SegmentationError(f"oracle-masks: {exc}") from None
        if seg.shape != rgb.shape[:2]:
            raise SegmentationError(f"oracle-masks: mask {seg.shape} does not match image {rgb.shape[:2]}")
        return relabel_spatial(seg, self.min_pixels)
