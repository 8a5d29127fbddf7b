"""open_clip image and text towers, any architecture, without any hub download.

`arch` names an open_clip model config ("ViT-B-32", "RN50", ...) or `model_cfg` gives one inline
(`{"embed_dim": ..., "vision_cfg": {...}, "text_cfg": {...}}`, handy for tiny test models). Weights:
`pretrained=None` is a random initialisation from `seed` (deterministic, and part of the version), or a
path to a local checkpoint file (its sha256 is part of the version). Hub tags are refused because they
would download at run time. Embeddings are L2-normalised.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from retrieval.encoders.base import (
    ENCODER_CODE_VERSION,
    batches,
    check_images,
    content_hash,
    file_sha256,
    to_batch,
    torch_threads,
)


class OpenCLIP:
    def __init__(self, arch: str | None = "ViT-B-32", model_cfg: dict | None = None,
                 pretrained: str | None = None, seed: int = 0, batch_size: int = 16,
                 threads: int | None = None):
        import open_clip

        if (arch is None) == (model_cfg is None):
            raise ValueError("give exactly one of arch and model_cfg")
        if pretrained is not None and not os.path.isfile(pretrained):
            raise ValueError(f"pretrained must be a local weights file (no hub downloads): {pretrained!r}")
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            if model_cfg is not None:
                cfg = dict(model_cfg)
                self.model = open_clip.CLIP(cfg.pop("embed_dim"), cfg.pop("vision_cfg"), cfg.pop("text_cfg"),
                                            **cfg)
                context = dict(model_cfg["text_cfg"]).get("context_length", 77)
                self.tokenizer = open_clip.SimpleTokenizer(context_length=context)
                blob = json.dumps(model_cfg, sort_keys=True).encode()
                name = "cfg-" + hashlib.sha256(blob).hexdigest()[:10]
            else:
                self.model = open_clip.create_model(arch, pretrained=None)
                self.tokenizer = open_clip.get_tokenizer(arch)
                name = arch
        if pretrained is not None:
            open_clip.load_checkpoint(self.model, pretrained, weights_only=True)
            weights = "file-" + file_sha256(pretrained)[:12]
        else:
            weights = f"random-seed{seed}"
        self.model.eval()
        visual = self.model.visual
        size = getattr(visual, "image_size", 224)
        self.image_size = size[0] if isinstance(size, tuple | list) else int(size)
        self.mean = getattr(visual, "image_mean", None) or open_clip.OPENAI_DATASET_MEAN
        self.std = getattr(visual, "image_std", None) or open_clip.OPENAI_DATASET_STD
        with torch.no_grad():
            self.dim = int(self.model.encode_text(self.tokenizer(["x"])).shape[-1])
        self.batch_size, self.threads = batch_size, threads
        self.version = f"openclip/{name}/{weights}/{self.image_size}px/v{ENCODER_CODE_VERSION}"

    def content_key(self, image: np.ndarray, path: Path | None = None) -> str:
        return content_hash(image)

    @torch.no_grad()
    def features(self, images: Sequence[np.ndarray], paths=None) -> dict[str, np.ndarray]:
        check_images(images)
        out = []
        with torch_threads(self.threads):
            for s in batches(len(images), self.batch_size):
                x = to_batch(images[s], self.image_size, self.mean, self.std)
                out.append(torch.nn.functional.normalize(self.model.encode_image(x), dim=-1))
        return {"global": torch.cat(out).float().numpy() if out else np.zeros((0, self.dim), np.float32)}

    def encode_images(self, images: Sequence[np.ndarray]) -> np.ndarray:
        return self.features(images)["global"]

    @torch.no_grad()
    def encode_texts(self, texts: Sequence[str]) -> np.ndarray:
        if not texts:
            return np.zeros((0, self.dim), np.float32)
        out = []
        with torch_threads(self.threads):
            for s in batches(len(texts), 64):
                emb = self.model.encode_text(self.tokenizer(list(texts[s])))
                out.append(torch.nn.functional.normalize(emb, dim=-1))
        return torch.cat(out).float().numpy()
