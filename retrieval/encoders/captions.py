"""The caption stream: each segment of an image captioned by a vision-language model, the captions embedded
by the project's text encoder — the paper's SOG dense captions, as region tokens.

Why captions as tokens: a caption names what a frozen ImageNet network may not separate ("a yellow banana on
a white plate"), in the same sentence space as the query's phrases (MiniLM), so a region can match the phrase
by meaning. The pipeline per image: the segmenter's masks → the largest `max_marks` segments (≥ `min_pixels`,
by area, as the region stream orders its regions) → a set-of-mark overlay (`mark_overlay`: rank colours, a
numbered label at each segment's most interior pixel) → a `captioner`-role plugin (e.g. `vlm-captions`) →
one caption per mark → the text encoder.

Output per image: "global" [D] (mean of the caption embeddings, L2-normalised), "tokens" [M, D] (mark k's
caption at row k − 1), "token_mask" [M] (1.0 where a caption exists) and "ok" [1] — 0 when the captioner
failed for that image: `cached_features` does not store such an entry, so a rerun asks again, and the
image's caption tokens are all masked meanwhile. Cached as float16 features keyed by the pixels and the
masks (`content_key`) and a version naming segmenter, captioner (model and prompt version) and text encoder.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from retrieval.encoders.base import ENCODER_CODE_VERSION, check_images, content_hash
from retrieval.encoders.overlay import PathSegmenter, SegFileSegmenter, overlay_masks

log = logging.getLogger("fetchcarry.captions")
CAPTION_VERSION = "1"


def mark_masks(seg: np.ndarray, max_marks: int, min_pixels: int) -> list[np.ndarray]:
    """The segments that get a mark, largest first (ties by label), at most `max_marks`."""
    labels, counts = np.unique(seg[seg > 0], return_counts=True)
    order = [lab for lab, n in sorted(zip(labels.tolist(), counts.tolist(), strict=True),
                                      key=lambda t: (-t[1], t[0])) if n >= min_pixels]
    return [seg == lab for lab in order[:max_marks]]


def mark_overlay(image: np.ndarray, masks: Sequence[np.ndarray], alpha: float = 0.4) -> np.ndarray:
    """Masks painted in rank colours with the number k (1-based, the mask's index + 1) written in white on a
    black box at the mask's most interior pixel (distance-transform peak), so the label sits on its region."""
    seg = np.zeros(image.shape[:2], np.int32)
    for k, m in enumerate(masks, 1):
        seg[m] = k
    out = overlay_masks(image, seg, alpha).copy()
    h = image.shape[0]
    scale = max(0.3, h / 400)
    thick = max(1, round(scale * 1.5))
    for k, m in enumerate(masks, 1):
        dist = cv2.distanceTransform(np.pad(m, 1).astype(np.uint8), cv2.DIST_L2, 3)[1:-1, 1:-1]
        y, x = np.unravel_index(int(np.argmax(dist)), dist.shape)
        text = str(k)
        (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
        x0 = int(np.clip(x - tw // 2, 0, max(0, out.shape[1] - tw - 2)))
        y0 = int(np.clip(y + th // 2, th + 1, out.shape[0] - base - 1))
        cv2.rectangle(out, (x0 - 1, y0 - th - 1), (x0 + tw + 1, y0 + base), (0, 0, 0), -1)
        cv2.putText(out, text, (x0, y0), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), thick, cv2.LINE_AA)
    return out


class CaptionEncoder:
    """segmenter → set-of-mark overlay → `captioner` → text encoder (see the module docstring)."""

    def __init__(self, captioner, text_encoder, segmenter=None, max_marks: int = 16, min_pixels: int = 20):
        if segmenter is None:
            segmenter = SegFileSegmenter()
        elif hasattr(segmenter, "segment"):  # a `segmenter`-role plugin object
            segmenter = PathSegmenter(segmenter)
        self.captioner, self.text, self.segmenter = captioner, text_encoder, segmenter
        self.max_marks, self.min_pixels = max_marks, min_pixels
        self.dim = text_encoder.dim
        seg_version = getattr(self.segmenter, "version", type(self.segmenter).__name__)
        self.version = (f"captions{CAPTION_VERSION}({seg_version},m{max_marks}p{min_pixels})/{captioner.version}"
                        f"/{text_encoder.version}/v{ENCODER_CODE_VERSION}")
        self.errors: dict[str, str] = {}  # image (path or content hash) -> why it has no captions

    def content_key(self, image: np.ndarray, path: Path | None = None) -> str:
        return content_hash(image, self.segmenter(image, path).astype(np.int32))

    def overlays(self, images: Sequence[np.ndarray], paths: Sequence[Path | None]) -> list[tuple[np.ndarray, int]]:
        out = []
        for im, p in zip(images, paths, strict=True):
            masks = mark_masks(self.segmenter(im, p), self.max_marks, self.min_pixels)
            out.append((mark_overlay(im, masks) if masks else im, len(masks)))
        return out

    def features(self, images: Sequence[np.ndarray], paths: Sequence[Path | None] | None = None,
                 ) -> dict[str, np.ndarray]:
        check_images(images)
        paths = list(paths) if paths is not None else [None] * len(images)
        n, m, d = len(images), self.max_marks, self.dim
        out = {"global": np.zeros((n, d), np.float16), "tokens": np.zeros((n, m, d), np.float16),
               "token_mask": np.zeros((n, m), np.float16), "ok": np.ones((n, 1), np.float16)}
        overlays = self.overlays(images, paths)
        results = self.captioner.caption(overlays)
        if len(results) != n:
            raise TypeError(f"captioner {self.captioner.version!r} gave {len(results)} results for {n} overlays")
        texts: list[str] = []
        where: list[tuple[int, int]] = []
        for i, ((_, marks), r) in enumerate(zip(overlays, results, strict=True)):
            if r.error or len(r.texts) != marks:
                name = str(paths[i]) if paths[i] is not None else content_hash(images[i])[:12]
                reason = r.error or f"{len(r.texts)} captions for {marks} marks"
                self.errors[name] = reason
                log.warning("no captions for %s: %s", name, reason)
                out["ok"][i] = 0
                continue
            for k, t in enumerate(r.texts):
                texts.append(t)
                where.append((i, k))
        if texts:
            emb = np.asarray(self.text.encode_texts(texts), np.float32)
            for (i, k), e in zip(where, emb, strict=True):
                out["tokens"][i, k] = e
                out["token_mask"][i, k] = 1.0
            for i in {i for i, _ in where}:
                rows = out["tokens"][i][out["token_mask"][i] > 0].astype(np.float32)
                mean = rows.mean(0)
                out["global"][i] = mean / max(float(np.linalg.norm(mean)), 1e-6)
        return out

    def encode_images(self, images: Sequence[np.ndarray], paths=None) -> np.ndarray:
        return self.features(images, paths)["global"].astype(np.float32)
