"""Train a small open_clip model from scratch on a dataset's (image, phrase) pairs.

No pretrained CLIP weights exist offline, and the ImageNet / sentence encoders we do have know colours
poorly, so the multimodal ("CLIP-like") stream must be learned on the project's own world data (the
feasibility notes: a tiny open_clip trained from scratch reached R@10 0.93 on rendered scenes, best at
colour). The result is an ordinary local weights file: `save_clip` writes `<name>.safetensors` plus
`<name>.json` (the open_clip model config), and `OpenCLIP(arch=None, model_cfg=..., pretrained=<file>)`
(or `FeatureSpec(clip=clip_spec(path))`) loads it as a frozen encoder, its sha256 in the encoder version.

Pairs: every image that truly shows the mode's entity, with the mode's phrase. In a batch, pairs with the
same phrase or the same image are positives of each other (UP-as-positive InfoNCE), so look-alike
duplicates are not pushed apart. Augmentation: horizontal flip and a multiplicative colour gain (additive
noise shifted black furniture to other hues in the notes' experiment).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import save_file

from plugins.types import MODES
from retrieval.data import Dataset
from retrieval.encoders.base import to_batch, torch_threads
from retrieval.encoders.openclip import OpenCLIP
from retrieval.losses import UPAsPositiveLoss


@dataclass
class ClipTrainConfig:
    epochs: int = 10
    batch_size: int = 128
    lr: float = 1e-3
    weight_decay: float = 0.1
    seed: int = 0
    colour_gain: float = 0.15  # per-channel multiplicative gain in [1 - g, 1 + g]
    flip: bool = True
    threads: int | None = None


def tiny_clip_config(image_size: int = 128) -> dict[str, Any]:
    """The feasibility notes' tiny open_clip (ModifiedResNet layers (1,1,1,1) width 16, text width 128 x 2
    layers, embed 256): small enough to train from scratch on 2 CPU cores in minutes."""
    return {"embed_dim": 256,
            "vision_cfg": {"layers": [1, 1, 1, 1], "width": 16, "image_size": image_size},
            "text_cfg": {"context_length": 32, "vocab_size": 49408, "width": 128, "heads": 2, "layers": 2}}


def clip_pairs(dataset: Dataset, split: str) -> tuple[list[np.ndarray], list[tuple[int, str]]]:
    """(images, [(image index, phrase)]) of a split, the phrase lowercased."""
    images: list[np.ndarray] = []
    pairs: list[tuple[int, str]] = []
    for world in dataset.worlds(split):
        index = {}
        for rec in world.images:
            index[rec.image_id] = len(images)
            images.append(world.load_rgb(rec))
        for ins in world.instructions:
            for mode in MODES:
                phrase = ins.phrase(mode).strip().lower()
                if phrase:
                    pairs += [(index[i], phrase) for i in ins.images(mode) if i in index]
    if not pairs:
        raise ValueError(f"split {split!r} has no (image, phrase) pair")
    return images, pairs


def train_clip(encoder: OpenCLIP, images: list[np.ndarray], pairs: list[tuple[int, str]],
               config: ClipTrainConfig | None = None,
               log: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Train `encoder.model` in place; returns the history (mean loss per epoch)."""
    config = config or ClipTrainConfig()
    with torch_threads(config.threads):
        return _train(encoder, images, pairs, config, log)


def _train(encoder, images, pairs, config, log):
    torch.manual_seed(config.seed)
    gen = torch.Generator().manual_seed(config.seed)
    model = encoder.model
    pixels = to_batch(images, encoder.image_size, (0.0, 0.0, 0.0), (1.0, 1.0, 1.0), channels_last=False)
    mean = torch.tensor(encoder.mean).view(1, 3, 1, 1)
    std = torch.tensor(encoder.std).view(1, 3, 1, 1)
    texts = sorted({t for _, t in pairs})
    tokens = encoder.tokenizer(texts)
    text_id = {t: n for n, t in enumerate(texts)}
    img_idx = torch.tensor([i for i, _ in pairs])
    txt_idx = torch.tensor([text_id[t] for _, t in pairs])
    loss_fn = UPAsPositiveLoss(temperature=0.07, learnable=True)
    opt = torch.optim.AdamW(list(model.parameters()) + list(loss_fn.parameters()), lr=config.lr,
                            betas=(0.9, 0.98), eps=1e-6, weight_decay=config.weight_decay)
    history = []
    for epoch in range(1, config.epochs + 1):
        model.train()
        t0 = time.perf_counter()
        order = torch.randperm(len(pairs), generator=gen)
        losses = []
        for s in range(0, len(order), config.batch_size):
            b = order[s:s + config.batch_size]
            if len(b) < 2:
                continue
            x = pixels[img_idx[b]]
            if config.colour_gain:
                gain = 1 + (torch.rand(len(b), 3, 1, 1, generator=gen) * 2 - 1) * config.colour_gain
                x = (x * gain).clamp(0, 1)
            if config.flip:
                flip = torch.rand(len(b), generator=gen) < 0.5
                x = torch.where(flip.view(-1, 1, 1, 1), x.flip(-1), x)
            img = F.normalize(model.encode_image((x - mean) / std), dim=-1)
            txt = F.normalize(model.encode_text(tokens[txt_idx[b]]), dim=-1)
            same = (txt_idx[b][:, None] == txt_idx[b][None, :]) | (img_idx[b][:, None] == img_idx[b][None, :])
            loss = loss_fn(txt @ img.T, same)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        row = {"epoch": epoch, "loss": float(np.mean(losses)) if losses else float("nan"),
               "batches": len(losses), "seconds": round(time.perf_counter() - t0, 3)}
        history.append(row)
        if log:
            log(row)
    model.eval()
    return history


def save_clip(encoder: OpenCLIP, path: Path | str, model_cfg: dict[str, Any]) -> Path:
    """Write `<path>.safetensors` (weights) and `<path>.json` (model config); returns the weights path."""
    path = Path(path).with_suffix(".safetensors")
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().contiguous().cpu() for k, v in encoder.model.state_dict().items()}
    save_file(state, str(path))
    path.with_suffix(".json").write_text(json.dumps({"model_cfg": model_cfg}, indent=2))
    return path


def clip_spec(weights: Path | str) -> dict[str, Any]:
    """The `FeatureSpec.clip` / `OpenCLIP` kwargs for weights written by `save_clip`."""
    weights = Path(weights)
    meta_path = weights.with_suffix(".json")
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{meta_path}: missing or corrupt open_clip config ({exc})") from None
    return {"arch": None, "model_cfg": meta["model_cfg"], "pretrained": str(weights)}
