"""A RelaX-Former-like dual encoder over precomputed frozen features.

Image side: per image, a token sequence built from the enabled visual streams — the projected CLIP-like
image embedding, the EfficientNet global vector and its map tokens, the segmentation-overlay (SOG)
vector and optional map tokens — each with a learned stream-type embedding (map tokens also a position
embedding), after a learned [CLS] token; a small transformer encoder; [CLS] output → `embed_dim`.

Text side (the OVP phrase encoder): a learned mode token (target / receptacle), then for each enabled
sentence encoder (MiniLM, CLIP text) the embeddings of the instruction, the standardized instruction, the
mode's phrase and up to `max_noun_phrases` noun phrases (padded, masked), each with a field-type
embedding; a small transformer; the mode token's output through an MLP → `embed_dim`.

Caption stream (`caption_dim` > 0): each image's region captions (from a vision-language captioner,
embedded by the text encoder; `retrieval/encoders/captions.py`) enter the same transformer as tokens, padding
masked by "caption_mask" — extra context for the [CLS] output, in the phrases' sentence space.

Region stream (`region_dim` > 0): each image's segments enter the same transformer as tokens (padding
masked); their outputs go through a region head. A query's score for an image is then
(1 − w)·cos(query, whole image) + w·max over regions cos(query, region), w = sigmoid of a learned weight
per mode — so a small object can decide an image's rank, and the region's output still saw the rest of
the image (its support, the room).

All outputs are L2-normalised and the image side does not depend on the query: a gallery is embedded
once (`embed_gallery`) and ranking is one matmul (and a max over regions) plus top-k (`GalleryIndex`).
Any stream is disabled by setting its dimension to 0 (ablations).

Feature dict keys (made by `retrieval.features`): images "clip" [B, Dc], "effnet" [B, 1280],
"effnet_tokens" [B, T, 1280], "sog" [B, 1280], "sog_tokens" [B, T, 1280],
"regions" [B, R, D] with "region_mask" [B, R], "captions" [B, M, Dt] with "caption_mask" [B, M];
text "mode" [Q] (0 target, 1 receptacle), "<enc>/instruction", "<enc>/standardized", "<enc>/phrase" [Q, D]
and "<enc>/np" [Q, P, D] with "np_mask" [Q, P] (True where a noun phrase is present), for enc in ("minilm", "clip").

Checkpoints: `save(dir)` writes config.json (schema, model config, any extra JSON such as the feature
spec) and model.safetensors; `load(dir)` raises `CheckpointError` with the reason when either is missing,
corrupt, or does not fit the config. No pickle anywhere.
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import nn

from plugins.files import atomic_write, atomic_write_json

CHECKPOINT_SCHEMA = 1
CHECKPOINT_KIND = "fetchcarry-relaxformer"
IMAGE_STREAMS = ("clip", "effnet", "effnet_tokens", "sog", "sog_tokens", "captions", "regions")
# token streams with padding: stream -> its mask key (1.0 where a token is present)
STREAM_MASKS = {"captions": "caption_mask", "regions": "region_mask"}
TEXT_ENCODERS = ("minilm", "clip")
TEXT_FIELDS = ("instruction", "standardized", "phrase", "np")


class CheckpointError(ValueError):
    """A checkpoint directory is missing, corrupt, or does not match its config."""


@dataclass
class RelaXFormerConfig:
    """Dimensions of the model; a stream or text encoder whose dimension is 0 is disabled."""

    clip_image_dim: int = 512
    effnet_dim: int = 1280
    effnet_tokens: int = 49
    sog_dim: int = 1280
    sog_tokens: int = 0
    region_dim: int = 0
    max_regions: int = 16
    caption_dim: int = 0
    max_captions: int = 16
    minilm_dim: int = 384
    clip_text_dim: int = 512
    max_noun_phrases: int = 4
    d_model: int = 256
    n_heads: int = 4
    image_layers: int = 2
    text_layers: int = 2
    ff_mult: int = 2
    embed_dim: int = 256
    dropout: float = 0.1

    def image_streams(self) -> dict[str, int]:
        """Enabled image streams -> input dimension."""
        dims = {"clip": self.clip_image_dim, "effnet": self.effnet_dim,
                "effnet_tokens": self.effnet_dim if self.effnet_tokens else 0,
                "sog": self.sog_dim, "sog_tokens": self.sog_dim if self.sog_tokens else 0,
                "captions": self.caption_dim, "regions": self.region_dim}  # regions last: see embed_gallery
        return {k: v for k, v in dims.items() if v}

    def text_encoders(self) -> dict[str, int]:
        dims = {"minilm": self.minilm_dim, "clip": self.clip_text_dim}
        return {k: v for k, v in dims.items() if v}

    def validate(self) -> RelaXFormerConfig:
        if not self.image_streams():
            raise ValueError("RelaXFormerConfig: every image stream is disabled")
        if not self.text_encoders():
            raise ValueError("RelaXFormerConfig: every text encoder is disabled")
        if self.d_model % self.n_heads:
            raise ValueError(f"d_model {self.d_model} is not divisible by n_heads {self.n_heads}")
        return self

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RelaXFormerConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise ValueError(f"RelaXFormerConfig: unknown fields {sorted(unknown)}")
        return cls(**data).validate()


def _encoder(d: int, heads: int, layers: int, ff_mult: int, dropout: float) -> nn.TransformerEncoder:
    layer = nn.TransformerEncoderLayer(d, heads, d * ff_mult, dropout, batch_first=True, norm_first=True,
                                       activation="gelu")
    return nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)


class _Proj(nn.Sequential):
    def __init__(self, d_in: int, d: int):
        super().__init__(nn.Linear(d_in, d), nn.LayerNorm(d))


class RelaXFormer(nn.Module):
    def __init__(self, config: RelaXFormerConfig):
        super().__init__()
        self.config = config.validate()
        c = config
        d = c.d_model
        # image side
        self.image_proj = nn.ModuleDict({k: _Proj(v, d) for k, v in c.image_streams().items()})
        # Per-dimension standardisation of each image stream, from the training set (`set_input_stats`):
        # frozen features mix scales (block activations in the tens, colour histograms in [0, 1], depths in
        # metres), and one Linear over the raw concatenation would hear only the loudest group.
        for k, v in c.image_streams().items():
            self.register_buffer(f"in_mean_{k}", torch.zeros(v))
            self.register_buffer(f"in_std_{k}", torch.ones(v))
        self.image_type = nn.ParameterDict({k: nn.Parameter(torch.zeros(d)) for k in c.image_streams()})
        self.image_pos = nn.ParameterDict({
            k: nn.Parameter(torch.randn(n, d) * 0.02)
            for k, n in (("effnet_tokens", c.effnet_tokens), ("sog_tokens", c.sog_tokens)) if n})
        self.cls = nn.Parameter(torch.randn(d) * 0.02)
        self.image_encoder = _encoder(d, c.n_heads, c.image_layers, c.ff_mult, c.dropout)
        self.image_head = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, c.embed_dim))
        if c.region_dim:
            self.region_head = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, c.embed_dim))
            # Per mode, the weight of the best region's score against the whole image's (sigmoid of it).
            self.region_mix = nn.Parameter(torch.zeros(2))
        # text side
        self.mode_token = nn.Embedding(2, d)
        self.text_proj = nn.ModuleDict({k: _Proj(v, d) for k, v in c.text_encoders().items()})
        self.text_type = nn.ParameterDict({f"{e}/{f}": nn.Parameter(torch.randn(d) * 0.02)
                                           for e in c.text_encoders() for f in TEXT_FIELDS})
        self.text_encoder = _encoder(d, c.n_heads, c.text_layers, c.ff_mult, c.dropout)
        self.text_head = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, d), nn.GELU(), nn.Linear(d, c.embed_dim))

    # -- image side ---------------------------------------------------------------------------------------
    def embed_gallery(self, feats: dict[str, torch.Tensor]) -> Gallery:
        """Unit vectors of the whole images [B, E] and, with the region stream, of each region [B, R, E]
        (their outputs of the same transformer, so a region sees the rest of the image) with its mask."""
        tokens, pad = [], []
        for name, proj in self.image_proj.items():
            x = _need(feats, name)
            x = (x - getattr(self, f"in_mean_{name}")) / getattr(self, f"in_std_{name}")
            t = proj(x if x.dim() == 3 else x.unsqueeze(1)) + self.image_type[name]
            if name in self.image_pos:
                if t.shape[1] != self.image_pos[name].shape[0]:
                    want = self.image_pos[name].shape[0]
                    raise ValueError(f"{name}: {t.shape[1]} tokens, model expects {want}")
                t = t + self.image_pos[name]
            tokens.append(t)
            if name in STREAM_MASKS:
                present = _need(feats, STREAM_MASKS[name])[:, : t.shape[1]] > 0.5
                pad.append(~present)
            else:
                pad.append(torch.zeros(t.shape[:2], dtype=torch.bool, device=t.device))
        batch = tokens[0].shape[0]
        seq = torch.cat([self.cls.expand(batch, 1, -1), *tokens], dim=1)
        mask = torch.cat([torch.zeros(batch, 1, dtype=torch.bool, device=seq.device), *pad], dim=1)
        out = self.image_encoder(seq, src_key_padding_mask=mask)
        whole = F.normalize(self.image_head(out[:, 0]), dim=-1)
        if "regions" not in self.image_proj:
            return Gallery(whole)
        r = tokens[list(self.image_proj).index("regions")].shape[1]
        regions = F.normalize(self.region_head(out[:, -r:]), dim=-1)
        return Gallery(whole, regions, ~mask[:, -r:])

    @torch.no_grad()
    def set_input_stats(self, feats: dict[str, torch.Tensor]) -> None:
        """Set each image stream's standardisation from (training) features; regions count where present."""
        for name in self.image_proj:
            data = _need(feats, name)
            n, total, squares = 0, 0.0, 0.0
            for s in range(0, len(data), 4096):  # in chunks: a 700-home split's tokens are GBs in float32
                x = data[s:s + 4096].double()
                if name in STREAM_MASKS:
                    x = x[_need(feats, STREAM_MASKS[name])[s:s + 4096] > 0.5]
                x = x.reshape(-1, x.shape[-1])
                n, total, squares = n + len(x), total + x.sum(0), squares + (x * x).sum(0)
            if n < 2:
                continue
            mean = total / n
            std = ((squares - n * mean * mean) / (n - 1)).clamp_min(0).sqrt()  # unbiased, as Tensor.std
            getattr(self, f"in_mean_{name}").copy_(mean.float())
            getattr(self, f"in_std_{name}").copy_(std.float().clamp_min(1e-3))

    def embed_images(self, feats: dict[str, torch.Tensor]) -> torch.Tensor:
        """[B, embed_dim] unit vectors of the whole images (the [CLS] output)."""
        return self.embed_gallery(feats).whole

    @torch.no_grad()
    def embed_split(self, feats: dict[str, torch.Tensor], n: int, chunk: int = 512) -> Gallery:
        """`embed_gallery` over `n` images in chunks (eval mode is the caller's business)."""
        def rows(v: torch.Tensor, s: int) -> torch.Tensor:  # float16-held features computed in float32
            return v[s:s + chunk].float() if v.dtype == torch.float16 else v[s:s + chunk]

        return Gallery.cat([self.embed_gallery({k: rows(v, s) for k, v in feats.items()}) for s in range(0, n, chunk)])

    def mix(self) -> torch.Tensor | None:
        """[2] weight of the best region's score per mode (target, receptacle); None without regions."""
        return torch.sigmoid(self.region_mix) if hasattr(self, "region_mix") else None

    # -- text side ----------------------------------------------------------------------------------------
    def embed_queries(self, feats: dict[str, torch.Tensor]) -> torch.Tensor:
        """[Q, embed_dim] unit vectors for queries (mode + text fields in `feats`)."""
        mode = _need(feats, "mode").long()
        tokens = [self.mode_token(mode).unsqueeze(1)]
        pad = [torch.zeros(mode.shape[0], 1, dtype=torch.bool, device=mode.device)]
        for enc, proj in self.text_proj.items():
            for fld in ("instruction", "standardized", "phrase"):
                t = proj(_need(feats, f"{enc}/{fld}")) + self.text_type[f"{enc}/{fld}"]
                tokens.append(t.unsqueeze(1))
                pad.append(pad[0])
            nps = _need(feats, f"{enc}/np")[:, : self.config.max_noun_phrases]
            present = _need(feats, "np_mask")[:, : nps.shape[1]].bool()
            tokens.append(proj(nps) + self.text_type[f"{enc}/np"])
            pad.append(~present)
        out = self.text_encoder(torch.cat(tokens, dim=1), src_key_padding_mask=torch.cat(pad, dim=1))[:, 0]
        return F.normalize(self.text_head(out), dim=-1)

    def forward(self, text_feats: dict[str, torch.Tensor], image_feats: dict[str, torch.Tensor],
                ) -> torch.Tensor:
        """Similarity matrix [Q, B] in [-1, 1]: rows = queries, columns = images (what the losses take)."""
        q = self.embed_queries(text_feats)
        return self.embed_gallery(image_feats).scores(q, _need(text_feats, "mode"), self.mix())

    # -- checkpoints --------------------------------------------------------------------------------------
    def save(self, directory: Path | str, extra: dict[str, Any] | None = None) -> Path:
        """Write config.json + model.safetensors into `directory` (each file atomically)."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        meta = {"schema": CHECKPOINT_SCHEMA, "kind": CHECKPOINT_KIND,
                "config": dataclasses.asdict(self.config), "extra": extra or {}}
        state = {k: v.detach().contiguous().cpu() for k, v in self.state_dict().items()}
        atomic_write(directory / "model.safetensors", lambda tmp: save_file(state, str(tmp)))
        atomic_write_json(directory / "config.json", meta, indent=2)
        return directory

    @classmethod
    def load(cls, directory: Path | str) -> tuple[RelaXFormer, dict[str, Any]]:
        """(model in eval mode, the `extra` dict saved with it)."""
        directory = Path(directory)
        meta = read_checkpoint_config(directory)
        try:
            config = RelaXFormerConfig.from_dict(meta["config"])
        except (TypeError, ValueError) as exc:
            raise CheckpointError(f"{directory / 'config.json'}: bad model config ({exc})") from None
        model = cls(config)
        weights = directory / "model.safetensors"
        if not weights.is_file():
            raise CheckpointError(f"{weights}: missing")
        try:
            state = load_file(str(weights))
        except (SafetensorError, OSError, ValueError) as exc:
            raise CheckpointError(f"{weights}: corrupt ({exc})") from None
        try:
            model.load_state_dict(state, strict=True)
        except RuntimeError as exc:
            reason = str(exc).splitlines()[0]
            raise CheckpointError(f"{weights}: does not fit config.json ({reason})") from None
        return model.eval(), meta.get("extra", {})


def read_checkpoint_config(directory: Path | str) -> dict[str, Any]:
    """The checkpoint's config.json, checked for schema and kind."""
    path = Path(directory) / "config.json"
    if not Path(directory).is_dir():
        raise CheckpointError(f"{directory}: checkpoint directory missing")
    try:
        meta = json.loads(path.read_text())
    except FileNotFoundError:
        raise CheckpointError(f"{path}: missing") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{path}: corrupt ({exc})") from None
    if not isinstance(meta, dict) or meta.get("kind") != CHECKPOINT_KIND or "config" not in meta:
        raise CheckpointError(f"{path}: not a {CHECKPOINT_KIND} checkpoint")
    if meta.get("schema") != CHECKPOINT_SCHEMA:
        raise CheckpointError(f"{path}: schema {meta.get('schema')!r} not supported")
    return meta


def _need(feats: dict[str, torch.Tensor], key: str) -> torch.Tensor:
    try:
        return feats[key]
    except KeyError:
        raise KeyError(f"features lack {key!r} (have {sorted(feats)})") from None


def current_umask() -> int:
    """The process umask (os.umask can only be read by setting it)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


@dataclass
class Gallery:
    """Embeddings of a set of images: whole images [N, E]; with regions, [N, R, E] and a mask [N, R]."""

    whole: torch.Tensor
    regions: torch.Tensor | None = None
    mask: torch.Tensor | None = None

    def __len__(self) -> int:
        return self.whole.shape[0]

    def scores(self, queries: torch.Tensor, modes: torch.Tensor | None = None,
               mix: torch.Tensor | None = None) -> torch.Tensor:
        """[Q, N]: the cosine with the whole image, blended per query's mode with the cosine of the image's
        best region (weight `mix[mode]`): an image scores high when any one region matches the phrase."""
        whole = queries @ self.whole.T
        if self.regions is None or mix is None:
            return whole
        per_region = torch.einsum("qe,nre->qnr", queries, self.regions)
        present = self.mask.bool() if self.mask is not None else torch.ones(per_region.shape[1:], dtype=torch.bool)
        best = per_region.masked_fill(~present.unsqueeze(0), -1.0).amax(dim=2)
        best = torch.where(present.any(dim=1).unsqueeze(0), best, whole)
        w = mix[modes.long()].unsqueeze(1) if modes is not None else mix.mean()
        return (1 - w) * whole + w * best

    def take(self, index) -> Gallery:
        return Gallery(self.whole[index], None if self.regions is None else self.regions[index],
                       None if self.mask is None else self.mask[index])

    @staticmethod
    def cat(parts: list[Gallery]) -> Gallery:
        regions = None if parts[0].regions is None else torch.cat([p.regions for p in parts])
        mask = None if parts[0].mask is None else torch.cat([p.mask for p in parts])
        return Gallery(torch.cat([p.whole for p in parts]), regions, mask)


@dataclass
class GalleryIndex:
    """Precomputed, normalised embeddings of one gallery (a tensor [N, E] of whole images, or a `Gallery`
    with regions and the model's per-mode `mix`); ranking is one matmul (+ a max over regions) + top-k."""

    image_ids: list[str]
    embeddings: torch.Tensor | Gallery
    meta: dict[str, Any] = field(default_factory=dict)
    mix: torch.Tensor | None = None

    def __post_init__(self):
        if isinstance(self.embeddings, torch.Tensor):
            self.embeddings = Gallery(self.embeddings)
        whole = self.embeddings.whole
        if whole.dim() != 2 or whole.shape[0] != len(self.image_ids):
            raise ValueError(f"{len(self.image_ids)} ids but embeddings of shape {tuple(whole.shape)}")

    def search(self, queries: torch.Tensor, k: int, modes: torch.Tensor | None = None,
               ) -> tuple[torch.Tensor, torch.Tensor]:
        """(scores [Q, k'], indices [Q, k']) with k' = min(k, N), best first; `modes` [Q] (0 target,
        1 receptacle) picks each query's region weight."""
        scores = self.embeddings.scores(queries, modes, self.mix)
        return torch.topk(scores, min(k, len(self.image_ids)), dim=1)
