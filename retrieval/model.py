"""A RelaX-Former-like dual encoder over precomputed frozen features.

Image side: per image, a token sequence built from the enabled visual streams — the projected CLIP-like
image embedding, the EfficientNet global vector and its map tokens, the segmentation-overlay (SOG)
vector and optional map tokens — each with a learned stream-type embedding (map tokens also a position
embedding), after a learned [CLS] token; a small transformer encoder; [CLS] output → `embed_dim`.

Text side (the OVP phrase encoder): a learned mode token (target / receptacle), then for each enabled
sentence encoder (MiniLM, CLIP text) the embeddings of the instruction, the standardized instruction, the
mode's phrase and up to `max_noun_phrases` noun phrases (padded, masked), each with a field-type
embedding; a small transformer; the mode token's output through an MLP → `embed_dim`.

Both outputs are L2-normalised, so a query–image score is a cosine and the image side does not depend
on the query: a gallery is embedded once (`embed_images`) and ranking is one matmul plus top-k
(`GalleryIndex`). Any stream is disabled by setting its dimension to 0 (ablations).

Feature dict keys (made by `retrieval.features`): images "clip" [B, Dc], "effnet" [B, 1280],
"effnet_tokens" [B, T, 1280], "sog" [B, 1280], "sog_tokens" [B, T, 1280]; text "mode" [Q] (0 target,
1 receptacle), "<enc>/instruction", "<enc>/standardized", "<enc>/phrase" [Q, D] and "<enc>/np" [Q, P, D]
with "np_mask" [Q, P] (True where a noun phrase is present), for enc in ("minilm", "clip").

Checkpoints: `save(dir)` writes config.json (schema, model config, any extra JSON such as the feature
spec) and model.safetensors; `load(dir)` raises `CheckpointError` with the reason when either is missing,
corrupt, or does not fit the config. No pickle anywhere.
"""

from __future__ import annotations

import dataclasses
import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import nn

CHECKPOINT_SCHEMA = 1
CHECKPOINT_KIND = "fetchcarry-relaxformer"
IMAGE_STREAMS = ("clip", "effnet", "effnet_tokens", "sog", "sog_tokens")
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
                "sog": self.sog_dim, "sog_tokens": self.sog_dim if self.sog_tokens else 0}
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
        self.image_type = nn.ParameterDict({k: nn.Parameter(torch.zeros(d)) for k in c.image_streams()})
        self.image_pos = nn.ParameterDict({
            k: nn.Parameter(torch.randn(n, d) * 0.02)
            for k, n in (("effnet_tokens", c.effnet_tokens), ("sog_tokens", c.sog_tokens)) if n})
        self.cls = nn.Parameter(torch.randn(d) * 0.02)
        self.image_encoder = _encoder(d, c.n_heads, c.image_layers, c.ff_mult, c.dropout)
        self.image_head = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, c.embed_dim))
        # text side
        self.mode_token = nn.Embedding(2, d)
        self.text_proj = nn.ModuleDict({k: _Proj(v, d) for k, v in c.text_encoders().items()})
        self.text_type = nn.ParameterDict({f"{e}/{f}": nn.Parameter(torch.randn(d) * 0.02)
                                           for e in c.text_encoders() for f in TEXT_FIELDS})
        self.text_encoder = _encoder(d, c.n_heads, c.text_layers, c.ff_mult, c.dropout)
        self.text_head = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, d), nn.GELU(), nn.Linear(d, c.embed_dim))

    # -- image side ---------------------------------------------------------------------------------------
    def embed_images(self, feats: dict[str, torch.Tensor]) -> torch.Tensor:
        """[B, embed_dim] unit vectors from the enabled image streams in `feats`."""
        tokens = []
        for name, proj in self.image_proj.items():
            x = _need(feats, name)
            t = proj(x if x.dim() == 3 else x.unsqueeze(1)) + self.image_type[name]
            if name in self.image_pos:
                if t.shape[1] != self.image_pos[name].shape[0]:
                    want = self.image_pos[name].shape[0]
                    raise ValueError(f"{name}: {t.shape[1]} tokens, model expects {want}")
                t = t + self.image_pos[name]
            tokens.append(t)
        batch = tokens[0].shape[0]
        seq = torch.cat([self.cls.expand(batch, 1, -1), *tokens], dim=1)
        out = self.image_encoder(seq)[:, 0]
        return F.normalize(self.image_head(out), dim=-1)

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
        """Cosine similarity matrix [Q, B]: rows = queries, columns = images (what the losses take)."""
        return self.embed_queries(text_feats) @ self.embed_images(image_feats).T

    # -- checkpoints --------------------------------------------------------------------------------------
    def save(self, directory: Path | str, extra: dict[str, Any] | None = None) -> Path:
        """Write config.json + model.safetensors into `directory` (each file atomically)."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        meta = {"schema": CHECKPOINT_SCHEMA, "kind": CHECKPOINT_KIND,
                "config": dataclasses.asdict(self.config), "extra": extra or {}}
        state = {k: v.detach().contiguous().cpu() for k, v in self.state_dict().items()}
        _atomic(directory / "model.safetensors", lambda tmp: save_file(state, tmp))
        _atomic(directory / "config.json", lambda tmp: Path(tmp).write_text(json.dumps(meta, indent=2)))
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


def _atomic(path: Path, write) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-")
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~current_umask())  # mkstemp's 0600 would make checkpoints private to their writer
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def current_umask() -> int:
    """The process umask (os.umask can only be read by setting it)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


@dataclass
class GalleryIndex:
    """Precomputed, normalised image embeddings of one gallery; ranking is one matmul + top-k."""

    image_ids: list[str]
    embeddings: torch.Tensor  # [N, E], unit rows
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if self.embeddings.dim() != 2 or self.embeddings.shape[0] != len(self.image_ids):
            shape = tuple(self.embeddings.shape)
            raise ValueError(f"{len(self.image_ids)} ids but embeddings of shape {shape}")

    def search(self, queries: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(scores [Q, k'], indices [Q, k']) with k' = min(k, N), best first."""
        scores = queries @ self.embeddings.T
        return torch.topk(scores, min(k, len(self.image_ids)), dim=1)
