"""The region stream: one EfficientNet-Lite0 pass per image gives a global vector, a pooled token map and
one feature vector per segment (region), so the model can match "the yellow banana" to the few hundred
pixels where the banana is.

Why mask pooling over a shared feature map rather than cropping: a crop per segment costs one backbone
pass per segment (≈ 10 per image here), mask pooling costs nothing beyond the image's own pass. Small
objects keep their identity because regions pool the stride-16 (112-channel) and stride-32
(320-channel) block outputs, and because each region also carries what a frozen ImageNet network keeps
poorly: masked colour statistics (Lab mean/std and an RGB 4×4×4 histogram) and geometry from the mask and
depth (box, area, median depth, metric width and height).

Segments come from a `segmenter(image, path) -> int H×W` callable (0 = background; labels carry no
identity: they are only used as masks). Depth is read from `<name>.depth.png` beside `<name>.png`
(16-bit millimetres; missing depth gives zero metric features).

Output per image: "global" [1280], "tokens" [map², 1280], "regions" [R, REGION_DIM], "region_mask" [R]
(1.0 where a region is present), regions sorted by area, largest first, at most `max_regions`.
Everything is float16 on the way to the cache (≈ 40 KB per image at the defaults).
"""

from __future__ import annotations

import copy
import hashlib
import math
from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from retrieval.data import DatasetError
from retrieval.data import load_depth as read_depth
from retrieval.encoders.base import ENCODER_CODE_VERSION, batches, check_images, content_hash, to_batch, torch_threads
from retrieval.encoders.efficientnet import IMAGENET_MEAN, IMAGENET_STD, EfficientNetLite0
from retrieval.encoders.overlay import PathSegmenter, SegFileSegmenter

MID_DIM, LATE_DIM = 112, 320
COLOUR_DIM = 3 + 3 + 64
GEOM_DIM = 10
REGION_DIM = MID_DIM + LATE_DIM + COLOUR_DIM + GEOM_DIM
REGION_VERSION = "3"
MEMO = 64  # images whose segmentation and depth are kept (twice `cache.CHUNK`)


def depth_path(path: Path) -> Path:
    return path.with_name(path.name.removesuffix(".png") + ".depth.png")


def load_depth(path: Path | None, shape: tuple[int, int]) -> np.ndarray:
    """Depth in metres (float32) beside the image, zeros when it is missing or does not match the image:
    metric features then read 0 and the "depth known" flag says so."""
    try:
        depth = read_depth(depth_path(Path(path))) if path is not None else None
    except DatasetError:
        depth = None
    return depth if depth is not None and depth.shape == shape else np.zeros(shape, np.float32)


def colour_stats(image: np.ndarray, mask: np.ndarray, lab_image: np.ndarray | None = None) -> np.ndarray:
    """Lab mean and std (scaled to about unit range) and a normalised RGB 4×4×4 histogram of the mask.
    `lab_image` (the image in Lab, converted once for all its regions: the conversion is per pixel, so the
    values are the same) saves a conversion per region."""
    px = image[mask]
    if lab_image is None:
        lab = cv2.cvtColor(px.reshape(-1, 1, 3), cv2.COLOR_RGB2LAB).reshape(-1, 3)
    else:
        lab = lab_image[mask]
    lab = lab.astype(np.float32) / 255.0
    bins = (px // 64).astype(np.int64)
    hist = np.bincount(bins[:, 0] * 16 + bins[:, 1] * 4 + bins[:, 2], minlength=64).astype(np.float32)
    return np.concatenate([lab.mean(0), lab.std(0), hist / max(len(px), 1)])


def geometry(mask: np.ndarray, depth: np.ndarray, focal: float) -> np.ndarray:
    """Box (x0, y0, x1, y1 as fractions), area fraction, sqrt area, median depth (m), metric width and
    height (m), and whether depth was known."""
    h, w = mask.shape
    ys, xs = np.nonzero(mask)
    x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
    d = depth[mask]
    d = d[d > 0]
    z = float(np.median(d)) if len(d) else 0.0
    area = len(xs) / (h * w)
    return np.array([x0 / w, y0 / h, x1 / w, y1 / h, area, math.sqrt(area), z,
                     (x1 - x0) * z / focal, (y1 - y0) * z / focal, float(len(d) > 0)], np.float32)


def pool_mask(fmap: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
    """[R, C] mask-weighted means of `fmap` [C, h, w] under `masks` [R, H, W] (area-resampled to h×w);
    a region smaller than one cell falls back to the cell it covers most."""
    weights = F.adaptive_avg_pool2d(masks.unsqueeze(1).float(), fmap.shape[-2:]).flatten(1)  # [R, h*w]
    flat = fmap.flatten(1).T  # [h*w, C]
    total = weights.sum(1, keepdim=True)
    peak = F.one_hot(weights.argmax(1), weights.shape[1]).float()
    weights = torch.where(total > 0.25, weights / total.clamp_min(1e-6), peak)
    return weights @ flat


class RegionEncoder:
    """EfficientNet-Lite0 (shared weights) + a segmenter -> global, token map and region features."""

    dim = 1280
    region_dim = REGION_DIM

    def __init__(self, base: EfficientNetLite0 | None = None, segmenter=None, image_size: int = 256,
                 map_size: int = 3, max_regions: int = 16, min_pixels: int = 20, fov_y: float = 1.3,
                 batch_size: int = 16, threads: int | None = None):
        self.base = base or EfficientNetLite0(image_size=image_size, threads=threads)
        if segmenter is None:
            segmenter = SegFileSegmenter()
        elif hasattr(segmenter, "segment"):  # a `segmenter`-role plugin object
            segmenter = PathSegmenter(segmenter)
        self.segmenter = segmenter
        self.image_size, self.map_size = image_size, map_size
        self.max_regions, self.min_pixels, self.fov_y = max_regions, min_pixels, fov_y
        self.batch_size, self.threads = batch_size, threads
        seg_version = getattr(self.segmenter, "version", type(self.segmenter).__name__)
        tag = self.base.version.split("/")[1]
        self.version = (f"regions{REGION_VERSION}({seg_version})/effnet-lite0/{tag}/{image_size}px/map{map_size}"
                        f"/r{max_regions}m{min_pixels}f{fov_y:g}/v{ENCODER_CODE_VERSION}")

    def with_segmenter(self, segmenter) -> RegionEncoder:
        """The same network with another segmenter (and so another version)."""
        other = copy.copy(self)
        other.__dict__.pop("_memo", None)  # another segmenter: other masks
        RegionEncoder.__init__(other, self.base, segmenter, self.image_size, self.map_size, self.max_regions,
                               self.min_pixels, self.fov_y, self.batch_size, self.threads)
        return other

    def _inputs(self, image: np.ndarray, path: Path | None) -> tuple[np.ndarray, np.ndarray]:
        """(segmentation, depth) of an image, memoised for the last `MEMO` images: the cache path asks for
        them twice (key, then features), and a segmenter that works from RGB-D is not cheap."""
        memo = self.__dict__.setdefault("_memo", OrderedDict())
        key = (str(path), hashlib.blake2b(np.ascontiguousarray(image).data, digest_size=16).digest())
        if key in memo:
            memo.move_to_end(key)
            return memo[key]
        value = (self.segmenter(image, path).astype(np.int32), load_depth(path, image.shape[:2]))
        memo[key] = value
        while len(memo) > MEMO:
            memo.popitem(last=False)
        return value

    def content_key(self, image: np.ndarray, path: Path | None = None) -> str:
        return content_hash(image, *self._inputs(image, path))

    def _masks(self, seg: np.ndarray) -> list[np.ndarray]:
        labels, counts = np.unique(seg[seg > 0], return_counts=True)
        order = [lab for lab, n in sorted(zip(labels.tolist(), counts.tolist(), strict=True),
                                          key=lambda t: (-t[1], t[0])) if n >= self.min_pixels]
        return [seg == lab for lab in order[: self.max_regions]]

    @torch.no_grad()
    def features(self, images: Sequence[np.ndarray], paths: Sequence[Path | None] | None = None,
                 ) -> dict[str, np.ndarray]:
        check_images(images)
        paths = list(paths) if paths is not None else [None] * len(images)
        n, r = len(images), self.max_regions
        out = {"global": np.zeros((n, self.dim), np.float16),
               "tokens": np.zeros((n, self.map_size ** 2, self.dim), np.float16),
               "regions": np.zeros((n, r, REGION_DIM), np.float16),
               "region_mask": np.zeros((n, r), np.float16)}
        with torch_threads(self.threads):
            for s in batches(n, self.batch_size):
                x = to_batch(images[s], self.image_size, IMAGENET_MEAN, IMAGENET_STD)
                mid, late, head = self.base.stages(x)
                out["global"][s] = head.mean(dim=(2, 3)).numpy()
                out["tokens"][s] = F.adaptive_avg_pool2d(head, self.map_size).flatten(2).transpose(1, 2).numpy()
                for j, i in enumerate(range(s.start, s.stop)):
                    self._regions(images[i], paths[i], mid[j], late[j], out, i)
        return out

    def _regions(self, image, path, mid, late, out, i) -> None:
        seg, depth = self._inputs(image, path)
        masks = self._masks(seg)
        if not masks:
            return
        focal = (image.shape[0] / 2) / math.tan(self.fov_y / 2)
        stack = torch.from_numpy(np.stack(masks))
        pooled = torch.cat([pool_mask(mid, stack), pool_mask(late, stack)], dim=1).numpy()
        lab_image = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2LAB)
        extra = np.stack([np.concatenate([colour_stats(image, m, lab_image), geometry(m, depth, focal)])
                          for m in masks])
        out["regions"][i, : len(masks)] = np.concatenate([pooled, extra], axis=1)
        out["region_mask"][i, : len(masks)] = 1.0

    def encode_images(self, images: Sequence[np.ndarray], paths=None) -> np.ndarray:
        return self.features(images, paths)["global"].astype(np.float32)
