"""The segmentation-overlay stream: masks painted over the image, then encoded by a visual encoder.

The overlay makes object extents visible to a frozen encoder that never saw masks (RelaX-Former's
segmentation stream). Masks come from a `segmenter(image, path) -> int H×W` callable with a `version`
attribute; the default, `SegFileSegmenter`, reads the dataset's `<image>.seg.png`. A segmenter model
(e.g. an open-vocabulary segmenter) can be plugged in the same way.
"""

from __future__ import annotations

import colorsys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from retrieval.data import load_seg
from retrieval.encoders.base import check_images, content_hash

Segmenter = Callable[[np.ndarray, Path | None], np.ndarray]


class SegFileSegmenter:
    """Reads `<name>.seg.png` beside `<name>.png` (entity indices, 0 = background)."""

    version = "segfile-v1"

    def __call__(self, image: np.ndarray, path: Path | None) -> np.ndarray:
        if path is None:
            raise ValueError("SegFileSegmenter needs the image's path to find its .seg.png")
        path = Path(path)
        seg = load_seg(path.with_name(path.name.removesuffix(".png") + ".seg.png"))
        if seg.shape != image.shape[:2]:
            raise ValueError(f"{path}: segmentation {seg.shape} does not match image {image.shape[:2]}")
        return seg


def _palette(index: np.ndarray) -> np.ndarray:
    """A fixed, well-spread colour per segment index (golden-ratio hues)."""
    colours = np.zeros((int(index.max()) + 1 if index.size else 1, 3), np.float32)
    for i in range(1, len(colours)):
        colours[i] = colorsys.hsv_to_rgb((i * 0.618033988749895) % 1.0, 0.9, 1.0)
    return colours * 255


def overlay_masks(image: np.ndarray, seg: np.ndarray, alpha: float = 0.5, edges: bool = True) -> np.ndarray:
    """Blend each segment (index > 0) with its palette colour; optionally darken segment boundaries."""
    seg = seg.astype(np.int64)
    img = image.astype(np.float32)
    fg = seg > 0
    colours = _palette(seg)[seg]
    img[fg] = (1 - alpha) * img[fg] + alpha * colours[fg]
    if edges:
        edge = np.zeros_like(fg)
        edge[:-1] |= seg[:-1] != seg[1:]
        edge[:, :-1] |= seg[:, :-1] != seg[:, 1:]
        img[edge] *= 0.3
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)


class SegOverlay:
    """Image encoder for the overlay stream: `segmenter` → `overlay_masks` → `base` encoder."""

    def __init__(self, base, segmenter: Segmenter | None = None, alpha: float = 0.5):
        self.base = base
        self.segmenter = segmenter or SegFileSegmenter()
        self.alpha = alpha
        self.dim = base.dim
        seg_version = getattr(self.segmenter, "version", type(self.segmenter).__name__)
        self.version = f"sog({seg_version},a{alpha})/{base.version}"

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
