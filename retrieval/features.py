"""From images and instructions to the feature dicts `RelaXFormer` takes.

`FeatureSpec` says which frozen encoders feed the model (and with what settings); it is saved in the
checkpoint so a retriever rebuilds exactly the encoders the model was trained on. `Featurizer` builds them
once, serves image features through the on-disk `FeatureCache`, and keeps text embeddings in memory
(instructions repeat across modes and epochs).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from retrieval.cache import FeatureCache, cached_features
from retrieval.model import RelaXFormerConfig
from retrieval.segmenters import make_segmenter

MODE_INDEX = {"target": 0, "receptacle": 1}


@dataclass
class FeatureSpec:
    """Encoders of each stream; None / False / 0 disables a stream.

    clip:        OpenCLIP kwargs (arch or model_cfg, pretrained = local file or None, seed); its image tower
                 feeds the "clip" stream, its text tower the text side when `clip_text`.
    effnet:      EfficientNetLite0 kwargs (image_size); `effnet_map` = side of the pooled token map (0: none).
    sog:         the segmentation-overlay stream through EfficientNet (`sog_map` token map side, 0: none).
    regions:     RegionEncoder kwargs (image_size, map_size, max_regions, min_pixels, fov_y): one backbone
                 pass gives the "effnet" global vector, its pooled "effnet_tokens" and the "regions" stream,
                 replacing the plain effnet pass (whose `effnet_map` is then unused).
    segmenter:   the `segmenter` plugin (name, config) whose masks the overlay paints and the regions pool.
    captions:    the caption stream (`retrieval/encoders/captions.py`): {"captioner": {"name", "config"}, a
                 `captioner` plugin such as `vlm-captions`; "max_marks", "min_pixels"}; needs `minilm` (its
                 text encoder). Saved in checkpoints, so its config may not hold an API key (use the
                 environment: FETCHCARRY_VLM_API_KEY, or name the variable with `api_key_env`).
    minilm:      MiniLM sentence embeddings on the text side.
    """

    clip: dict[str, Any] | None = None
    clip_text: bool = True
    effnet: dict[str, Any] | None = field(default_factory=lambda: {"image_size": 224})
    effnet_map: int = 7
    sog: bool = True
    sog_map: int = 0
    regions: dict[str, Any] | None = None
    captions: dict[str, Any] | None = None
    segmenter: dict[str, Any] = field(default_factory=lambda: {"name": "oracle-masks", "config": {}})
    minilm: bool = True
    max_noun_phrases: int = 4
    threads: int | None = None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FeatureSpec:
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


class Featurizer:
    """Builds the encoders of a `FeatureSpec`. `encoders` may supply ready ones by name ("clip", "effnet",
    "minilm", "segmenter") instead of building them — for sharing between models, or test doubles."""

    def __init__(self, spec: FeatureSpec, cache: FeatureCache | Path | str | None = None,
                 encoders: dict[str, Any] | None = None, phraser: Any = None):
        """`phraser`: a `phraser`-role object that finds the text side's phrases (None: the rules)."""
        from retrieval.encoders import EfficientNetLite0, MiniLM, OpenCLIP, RegionEncoder, SegOverlay
        from retrieval.phrasers import RulePhraser

        self.spec = spec
        self.cache = cache if isinstance(cache, FeatureCache) or cache is None else FeatureCache(cache)
        given = dict(encoders or {})
        self.clip = given.get("clip")
        if self.clip is None and spec.clip:
            self.clip = OpenCLIP(**{"threads": spec.threads, **spec.clip})
        if spec.effnet is None and spec.sog:
            raise ValueError("the overlay stream (sog) needs the effnet encoder")
        effnet = given.get("effnet")
        if effnet is None and spec.effnet is not None:
            kwargs = {"threads": spec.threads, **spec.effnet}
            kwargs.update(with_map=bool(spec.effnet_map), map_size=spec.effnet_map or 7)
            effnet = EfficientNetLite0(**kwargs)
        self.effnet = effnet
        segmenter = given.get("segmenter")
        if segmenter is None and (spec.sog or spec.regions is not None or spec.captions is not None):
            segmenter = make_segmenter(spec.segmenter)
        self.regions = given.get("regions")
        if self.regions is None and spec.regions is not None:
            if effnet is None:
                raise ValueError("the region stream needs the effnet encoder")
            self.regions = RegionEncoder(effnet, segmenter, threads=spec.threads, **spec.regions)
        if spec.sog:
            base = effnet.variant(bool(spec.sog_map), spec.sog_map) if hasattr(effnet, "variant") else effnet
            self.sog = SegOverlay(base, segmenter=segmenter)
        else:
            self.sog = None
        self.minilm = given.get("minilm") or (MiniLM(threads=spec.threads) if spec.minilm else None)
        self.captions = given.get("captions")
        if self.captions is None and spec.captions is not None:
            self.captions = _caption_encoder(spec.captions, self.minilm, segmenter)
        self.phraser = phraser if phraser is not None else RulePhraser()
        self._text_memo: dict[tuple[str, str], np.ndarray] = {}
        self._parse_memo: dict[str, Any] = {}

    def model_config(self, **overrides) -> RelaXFormerConfig:
        """A model config whose input dimensions match these encoders."""
        s = self.spec
        dims = dict(
            clip_image_dim=self.clip.dim if self.clip else 0,
            effnet_dim=self.effnet.dim if self.effnet else 0,
            effnet_tokens=(self.regions.map_size ** 2 if self.regions is not None
                           else s.effnet_map ** 2 if self.effnet and s.effnet_map else 0),
            region_dim=self.regions.region_dim if self.regions is not None else 0,
            max_regions=self.regions.max_regions if self.regions is not None else 16,
            sog_dim=self.sog.dim if self.sog else 0,
            sog_tokens=s.sog_map ** 2 if self.sog and s.sog_map else 0,
            caption_dim=self.captions.dim if self.captions is not None else 0,
            max_captions=self.captions.max_marks if self.captions is not None else 16,
            minilm_dim=self.minilm.dim if self.minilm else 0,
            clip_text_dim=self.clip.dim if self.clip and s.clip_text else 0,
            max_noun_phrases=s.max_noun_phrases,
        )
        return RelaXFormerConfig(**{**dims, **overrides}).validate()

    def versions(self) -> dict[str, str]:
        encs = {"clip": self.clip, "effnet": self.effnet, "regions": self.regions, "sog": self.sog,
                "captions": self.captions, "minilm": self.minilm}
        return {k: v.version for k, v in encs.items() if v is not None}

    # -- images ---------------------------------------------------------------------------------------------
    def image_features(self, images: Sequence[np.ndarray], paths: Sequence[Path | None] | None = None,
                       ) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        if self.clip is not None:
            out["clip"] = cached_features(self.clip, images, self.cache, paths)["global"]
        if self.regions is not None:
            f = cached_features(self.regions, images, self.cache, paths)
            out.update(effnet=f["global"], effnet_tokens=f["tokens"], regions=f["regions"],
                       region_mask=f["region_mask"])
        elif self.effnet is not None:
            f = cached_features(self.effnet, images, self.cache, paths)
            out["effnet"] = f["global"]
            if "tokens" in f:
                out["effnet_tokens"] = f["tokens"]
        if self.sog is not None:
            f = cached_features(self.sog, images, self.cache, paths)
            out["sog"] = f["global"]
            if "tokens" in f:
                out["sog_tokens"] = f["tokens"]
        if self.captions is not None:
            f = cached_features(self.captions, images, self.cache, paths)
            out.update(captions=f["tokens"], caption_mask=f["token_mask"])
        return out

    # -- text -----------------------------------------------------------------------------------------------
    def _encode(self, encoder, texts: list[str]) -> dict[str, np.ndarray]:
        todo = sorted({t for t in texts if (encoder.version, t) not in self._text_memo})
        if todo:
            for t, e in zip(todo, encoder.encode_texts(todo), strict=True):
                self._text_memo[(encoder.version, t)] = e
        return {t: self._text_memo[(encoder.version, t)] for t in texts}

    def parse(self, instructions: Sequence[str]) -> dict[str, Any]:
        """{instruction: its parse by the phraser}, each distinct instruction parsed once per featurizer
        (one batch for all new ones, so a remote phraser keeps several requests in flight)."""
        todo = list(dict.fromkeys(i for i in instructions if i not in self._parse_memo))
        if todo:
            self._parse_memo.update(zip(todo, self.phraser.parse_many(todo), strict=True))
        return {i: self._parse_memo[i] for i in instructions}

    def text_features(self, queries: Sequence[tuple[str, str, str]]) -> dict[str, np.ndarray]:
        """Features for (instruction, mode, phrase) triples; an empty phrase is extracted from the
        instruction. Raises ValueError for an empty instruction or an unknown mode."""
        p = self.spec.max_noun_phrases
        rows = []
        for _, mode, _ in queries:
            if mode not in MODE_INDEX:
                raise ValueError(f"unknown mode {mode!r}")
        parsed_by = self.parse([instruction for instruction, _, _ in queries])
        for instruction, mode, phrase in queries:
            parsed = parsed_by[instruction]
            nps = list(parsed.noun_phrases[:p])
            phrase = (phrase or parsed.phrase(mode)).lower()
            rows.append((parsed.instruction, parsed.standardized, phrase, nps))
        out: dict[str, np.ndarray] = {
            "mode": np.array([MODE_INDEX[m] for _, m, _ in queries], np.int64),
            "np_mask": np.array([[i < len(r[3]) for i in range(p)] for r in rows], bool).reshape(-1, p),
        }
        encoders = {"minilm": self.minilm, "clip": self.clip if self.spec.clip_text else None}
        for name, enc in encoders.items():
            if enc is None:
                continue
            texts = [t for r in rows for t in (r[0], r[1], r[2], *r[3])]
            memo = self._encode(enc, texts)
            for n, fld in enumerate(("instruction", "standardized", "phrase")):
                vals = [memo[r[n]] for r in rows]
                out[f"{name}/{fld}"] = np.stack(vals) if vals else np.zeros((0, enc.dim), np.float32)
            nps = np.zeros((len(rows), p, enc.dim), np.float32)
            for i, r in enumerate(rows):
                for j, t in enumerate(r[3]):
                    nps[i, j] = memo[t]
            out[f"{name}/np"] = nps
        return out


def _caption_encoder(choice: dict[str, Any], text_encoder, segmenter):
    """The caption stream's encoder from its FeatureSpec entry (module docstring of encoders/captions.py)."""
    from plugins import Registry
    from retrieval.encoders.captions import CaptionEncoder

    if text_encoder is None:
        raise ValueError("the caption stream needs the minilm text encoder")
    unknown = sorted(set(choice) - {"captioner", "max_marks", "min_pixels"})
    if unknown:
        raise ValueError(f"FeatureSpec.captions: unknown keys {unknown}")
    captioner = choice.get("captioner") or {"name": "vlm-captions", "config": {}}
    if isinstance(captioner, str):
        captioner = {"name": captioner, "config": {}}
    if "api_key" in (captioner.get("config") or {}):
        raise ValueError("FeatureSpec.captions: the captioner's config is saved with the model; give the API key "
                         "in the environment (FETCHCARRY_VLM_API_KEY, or name a variable with api_key_env)")
    made = Registry().create("captioner", captioner["name"], captioner.get("config") or {})
    return CaptionEncoder(made, text_encoder, segmenter, max_marks=int(choice.get("max_marks", 16)),
                          min_pixels=int(choice.get("min_pixels", 20)))


def to_torch(feats: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    """numpy feature dict -> torch (float32 except integer / bool arrays)."""
    out = {}
    for k, v in feats.items():
        t = torch.from_numpy(np.ascontiguousarray(v))
        out[k] = t.float() if t.is_floating_point() else t
    return out


def take(feats: dict[str, torch.Tensor] | dict[str, np.ndarray], index) -> dict:
    """Rows `index` of every array in a feature dict; float16 tensors (features held at their cached
    precision, see `retrieval.train`) come out as float32, what the model computes in."""
    return {k: _float32(v[index]) for k, v in feats.items()}


def _float32(v):
    return v.float() if isinstance(v, torch.Tensor) and v.dtype == torch.float16 else v
