"""Retrievers for the plugin contract (`plugins.roles.retrieval.Retriever`).

Both embed a gallery once (image features through the on-disk cache, embeddings memoised per gallery in
memory, so an instruction's two modes and many instructions over one world cost one gallery pass) and rank
each query with one matmul + top-k.

- `ClipRetriever` ("clip"): zero-shot; cosine between the open_clip text embedding of the mode's phrase and
  the open_clip image embedding. Offline there are no pretrained CLIP weights: pass `pretrained` = a local
  weights file, otherwise the towers are randomly initialised (a baseline, not a useful ranker).
- `RelaXFormerRetriever` ("relaxformer"): a trained checkpoint directory; rebuilds the checkpoint's
  encoders from the `FeatureSpec` saved in it.

The mode's phrase is `Query.phrase` when given, else extracted from the instruction by the retriever's
`phraser` (a `phraser`-role plugin: `rules` by default, `retrieval.text`; `llm` asks an endpoint).
Image paths are resolved against `image_root` unless absolute. `ImageRecord.visible` is never read.
Gallery embeddings are memoised in memory by (image id, path) for the retriever's lifetime (the last 8
galleries); image files are assumed not to change under the same path while a retriever lives (the disk
cache itself is keyed by content, so a new retriever sees changed images).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from plugins import PluginError
from plugins.roles.retrieval import RetrievalError
from plugins.types import MODES, ImageRecord, Query, Ranked, Ranking
from retrieval.cache import FeatureCache, cached_features
from retrieval.data import DatasetError, load_rgb
from retrieval.encoders.base import torch_threads
from retrieval.features import FeatureSpec, Featurizer, to_torch
from retrieval.model import CheckpointError, Gallery, GalleryIndex, RelaXFormer
from retrieval.phrasers import make_phraser
from retrieval.segmenters import SegmentationError


def _check_queries(queries: Sequence[Query], k: int) -> None:
    if k < 1:
        raise RetrievalError(f"k must be ≥ 1, got {k}")
    for q in queries:
        if not isinstance(q.instruction, str) or not q.instruction.strip(" .!?,"):
            raise RetrievalError("empty instruction")
        if q.mode not in MODES:
            raise RetrievalError(f"unknown mode {q.mode!r}")


def _finite(array: np.ndarray | torch.Tensor, what: str) -> None:
    ok = torch.isfinite(array).all() if isinstance(array, torch.Tensor) else np.isfinite(array).all()
    if not bool(ok):
        raise RetrievalError(f"non-finite values in {what}")


class GalleryRetriever:
    """`rank` for any retriever that embeds images and queries into one space of unit vectors."""

    version = "0"

    def __init__(self, image_root: str | Path = "", memo_galleries: int = 8, threads: int | None = None):
        self.image_root = Path(image_root) if image_root else Path()
        self.threads = threads  # torch intra-op threads while ranking (None: leave the process setting)
        self._galleries: OrderedDict[tuple, GalleryIndex] = OrderedDict()
        self._memo = memo_galleries

    # subclasses provide these two
    def embed_images(self, images: list[np.ndarray], paths: list[Path]) -> torch.Tensor | Gallery:
        raise NotImplementedError

    def mix(self) -> torch.Tensor | None:
        """Per-mode region weight of a region model (None: whole-image scores only)."""
        return None

    def embed_queries(self, queries: Sequence[Query]) -> torch.Tensor:
        raise NotImplementedError

    def resolve(self, record: ImageRecord) -> Path:
        p = Path(record.path)
        return p if p.is_absolute() else self.image_root / p

    def gallery(self, images: Sequence[ImageRecord]) -> GalleryIndex:
        if not images:
            raise RetrievalError("no images to rank")
        key = tuple((im.image_id, im.path) for im in images)
        if key in self._galleries:
            self._galleries.move_to_end(key)
            return self._galleries[key]
        paths = [self.resolve(im) for im in images]
        try:
            pixels = [load_rgb(p) for p in paths]
        except DatasetError as exc:
            raise RetrievalError(str(exc)) from None
        emb = self.embed_images(pixels, paths)
        _finite(emb.whole if isinstance(emb, Gallery) else emb, "image features")
        index = GalleryIndex([im.image_id for im in images], emb, mix=self.mix())
        self._galleries[key] = index
        while len(self._galleries) > self._memo:
            self._galleries.popitem(last=False)
        return index

    def rank(self, queries: Sequence[Query], images: Sequence[ImageRecord], k: int) -> list[Ranking]:
        with torch_threads(self.threads):
            return self._rank(queries, images, k)

    def _rank(self, queries: Sequence[Query], images: Sequence[ImageRecord], k: int) -> list[Ranking]:
        _check_queries(queries, k)
        index = self.gallery(images)
        if not queries:
            return []
        with torch.no_grad():
            q = self.embed_queries(queries)
            _finite(q, "query features")
            modes = torch.tensor([MODES.index(query.mode) for query in queries])
            scores, idx = index.search(q, k, modes)
        rankings = []
        for query, srow, irow in zip(queries, scores.tolist(), idx.tolist(), strict=True):
            items = tuple(Ranked(index.image_ids[i], float(s)) for s, i in zip(srow, irow, strict=True))
            rankings.append(Ranking(mode=query.mode, items=items))
        return rankings


def _phraser(choice):
    from plugins import PluginError

    try:
        return make_phraser(choice)
    except PluginError as exc:
        raise RetrievalError(f"phraser: {exc}") from None


class ClipRetriever(GalleryRetriever):
    def __init__(self, arch: str | None = "ViT-B-32", model_cfg: dict | None = None,
                 pretrained: str | None = None, seed: int = 0, image_root: str = "",
                 cache_dir: str | None = None, threads: int | None = None, phraser: Any = "rules"):
        from retrieval.encoders import OpenCLIP

        super().__init__(image_root, threads=threads)
        try:
            self.encoder = OpenCLIP(arch=arch, model_cfg=model_cfg, pretrained=pretrained, seed=seed,
                                    threads=threads)
        except (ValueError, RuntimeError, OSError) as exc:
            raise RetrievalError(f"clip retriever: {exc}") from None
        self.cache = FeatureCache(cache_dir) if cache_dir else None
        self.version = self.encoder.version
        self.phraser = _phraser(phraser)

    def embed_images(self, images, paths):
        return torch.from_numpy(cached_features(self.encoder, images, self.cache, paths)["global"])

    def embed_queries(self, queries):
        need = list(dict.fromkeys(q.instruction for q in queries if not q.phrase.strip()))
        try:
            parsed = dict(zip(need, self.phraser.parse_many(need), strict=True)) if need else {}
        except ValueError as exc:
            raise RetrievalError(str(exc)) from None
        phrases = [q.phrase.strip() or parsed[q.instruction].phrase(q.mode) for q in queries]
        return torch.from_numpy(self.encoder.encode_texts(phrases))


SERVING_SEGMENTER = "rgbd"


class RelaXFormerRetriever(GalleryRetriever):
    """`segmenter`: the segmenter whose segments the region and overlay streams pool at serving time — by
    default `rgbd` (RGB-D only), whatever the checkpoint was trained with: a robot has no instance masks, and
    the shipped checkpoint's `oracle-masks` read the simulator's. None serves the checkpoint's own."""

    def __init__(self, checkpoint: str, image_root: str = "", cache_dir: str | None = None,
                 threads: int | None = None, encoders: dict[str, Any] | None = None, batch_size: int = 256,
                 phraser: Any = "rules", segmenter: Any = SERVING_SEGMENTER):
        super().__init__(image_root, threads=threads)
        try:
            self.model, extra = RelaXFormer.load(checkpoint)
        except CheckpointError as exc:
            raise RetrievalError(f"relaxformer retriever: {exc}") from None
        if "features" not in extra:
            raise RetrievalError(f"relaxformer retriever: {checkpoint} has no feature spec in config.json")
        spec = FeatureSpec.from_dict(extra["features"])
        if threads:
            spec.threads = threads
        if segmenter is not None:
            spec.segmenter = {"name": segmenter, "config": {}} if isinstance(segmenter, str) else segmenter
        try:
            self.featurizer = Featurizer(spec, cache=cache_dir, encoders=encoders, phraser=_phraser(phraser))
        except (PluginError, SegmentationError) as exc:
            raise RetrievalError(f"relaxformer retriever: segmenter: {exc}") from None
        self.batch_size = batch_size
        self.version = f"relaxformer/{Path(checkpoint).name}"

    def embed_images(self, images, paths):
        feats = to_torch(self.featurizer.image_features(images, paths))
        return self.model.embed_split(feats, len(images), self.batch_size)

    def mix(self):
        return self.model.mix()

    def embed_queries(self, queries):
        try:
            feats = self.featurizer.text_features([(q.instruction, q.mode, q.phrase) for q in queries])
        except ValueError as exc:
            raise RetrievalError(str(exc)) from None
        return self.model.embed_queries(to_torch(feats))
