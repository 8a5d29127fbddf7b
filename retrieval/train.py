"""Library-level training for the RelaX-Former-like model (the CLI/trainer program calls these).

`build_split` turns a dataset split into tensors once (frozen features through the cache, text features
memoised); `train` runs the loop: AdamW (β = (0.9, 0.98), eps 1e-6, weight decay 0.2, lr 1e-4), batch 128,
the chosen loss from `retrieval.losses`, the checkpoint kept at the best validation macro R@10, seeded
(same seed, same data -> same losses). Each epoch reports the mean loss over its batches (not the last
batch's, a defect of the seed code).

Samples: one per (instruction, mode) whose label image is in the gallery. In a batch of B samples, the
similarity matrix pairs each query with the B label images; (i, j) is an *unlabeled positive* when image j
is among query i's positives — the Dense Labeler's accepted images (`positives="labeler"`, see
`retrieval.labeler`), none (`"none"`), or the dataset's true images of the mode's entity
(`positives="oracle-truth"`: simulator visibility, an upper bound).
"""

from __future__ import annotations

import dataclasses
import json
import math
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from plugins.types import MODES
from retrieval.data import Dataset
from retrieval.encoders.base import torch_threads
from retrieval.features import Featurizer, take, to_torch
from retrieval.losses import build_loss
from retrieval.metrics import Report, Sample, evaluate
from retrieval.model import RelaXFormer, RelaXFormerConfig
from retrieval.packs import world_features


@dataclass
class SplitData:
    """A split as tensors: images of all its worlds, and one sample per (instruction, mode)."""

    image_ids: list[str]
    image_feats: dict[str, torch.Tensor]
    world_images: dict[str, list[int]]          # world -> its image indices (its gallery)
    text_feats: dict[str, torch.Tensor]         # [S, ...]
    label: torch.Tensor                         # [S] image index of the labeled positive
    positives: list[frozenset[int]]             # per sample: unlabeled-positive candidates (image indices)
    relevant: list[frozenset[int]]              # per sample: ground truth for Recall@K
    world: list[str]                            # per sample
    keys: list[tuple[str, str]] = field(default_factory=list)  # per sample: (instruction id, mode)

    def __len__(self) -> int:
        return len(self.label)


PHRASES = ("extracted", "dataset")


def build_split(dataset: Dataset, split: str, featurizer: Featurizer, positives: str = "none",
                labeler_positives: dict[tuple[str, str], Sequence[str]] | None = None,
                phrases: str = "extracted", categories: Sequence[str] = (), held_out: str = "exclude",
                ) -> SplitData:
    """Features and samples of `split`. `labeler_positives` maps (instruction id, mode) -> accepted image
    ids, used when `positives == "labeler"`. `phrases="extracted"` (default) gives the model the mode
    phrases the project's own extractor finds in the instruction, as `fetchcarry run` does; "dataset"
    gives it the generator's phrases (ground truth, for comparison).

    Open vocabulary: with `categories`, target-mode samples whose target is of one of those object
    categories are left out (`held_out="exclude"`, for training), or are the only samples kept
    (`held_out="only"`, for testing: the model never trained on such a target)."""
    if held_out not in ("exclude", "only"):
        raise ValueError(f"held_out must be exclude or only, got {held_out!r}")
    held = frozenset(categories)
    if phrases not in PHRASES:
        raise ValueError(f"phrases must be one of {', '.join(PHRASES)}, got {phrases!r}")
    if positives not in ("oracle-truth", "labeler", "none"):
        raise ValueError(f"positives must be oracle-truth, labeler or none, got {positives!r}")
    if positives == "labeler" and labeler_positives is None:
        raise ValueError("positives='labeler' needs labeler_positives")
    image_ids: list[str] = []
    world_images: dict[str, list[int]] = {}
    feats: list[dict[str, np.ndarray]] = []
    queries, labels, pos, rel, worlds, keys = [], [], [], [], [], []
    for world in dataset.worlds(split):
        start = len(image_ids)
        records = list(world.images)
        index = {r.image_id: start + n for n, r in enumerate(records)}
        image_ids += [r.image_id for r in records]
        world_images[world.world_id] = list(range(start, len(image_ids)))
        feats.append(_half(world_features(featurizer, world)))
        category = _object_categories(world.spec) if held else {}
        for ins in world.instructions:
            for mode in MODES:
                if held:
                    unseen = mode == "target" and category.get(ins.target_id) in held
                    if unseen != (held_out == "only"):
                        continue
                truth = frozenset(index[i] for i in ins.images(mode) if i in index)
                label = ins.label_image(mode) or (ins.images(mode)[0] if ins.images(mode) else "")
                if label not in index:
                    continue
                queries.append((ins.instruction, mode, ins.phrase(mode) if phrases == "dataset" else ""))
                labels.append(index[label])
                rel.append(truth or frozenset({index[label]}))
                if positives == "oracle-truth":
                    pos.append(truth)
                elif positives == "labeler":
                    accepted = labeler_positives.get((ins.id, mode), ())
                    pos.append(frozenset(index[i] for i in accepted if i in index))
                else:
                    pos.append(frozenset())
                worlds.append(world.world_id)
                keys.append((ins.id, mode))
    if not labels:
        raise ValueError(f"split {split!r} has no usable sample")
    image_feats = {}
    for k in list(feats[0]):  # one stream at a time, freeing the per-world pieces: peak = data + one stream
        image_feats[k] = torch.from_numpy(np.concatenate([f.pop(k) for f in feats]))
    return SplitData(image_ids, image_feats, world_images, to_torch(featurizer.text_features(queries)),
                     torch.tensor(labels), pos, rel, worlds, keys)


def _half(feats: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Image features held in float16, their cached precision: a 700-home train split is 7 GB in
    float32, too much for two trainings side by side on a 24 GB machine; `take` gives batches in float32."""
    return {k: v.astype(np.float16) if v.dtype == np.float32 else v for k, v in feats.items()}


def _object_categories(spec: dict) -> dict[str, str]:
    """Object id -> category from a world.json (WorldSpec "objects"; hand-made datasets list "entities")."""
    return {o.get("id"): o.get("category") for o in spec.get("objects") or spec.get("entities") or []}


def unlabeled_mask(data: SplitData, batch: torch.Tensor) -> torch.Tensor:
    """[B, B] bool: image of sample b is a positive candidate of query a (a ≠ b), or is the very image
    labeled for a (the same image can be the label of two samples, e.g. both modes of one instruction)."""
    labels = data.label[batch].tolist()
    rows = [[labels[b] in data.positives[a] or labels[b] == labels[n] for b in range(len(labels))]
            for n, a in enumerate(batch.tolist())]
    mask = torch.tensor(rows, dtype=torch.bool).reshape(len(labels), len(labels))
    mask.fill_diagonal_(False)
    return mask


@torch.no_grad()
def evaluate_model(model: RelaXFormer, data: SplitData, ks: Sequence[int] = (1, 5, 10, 20),
                   chunk: int = 512, modes: Sequence[str] = MODES, protocol: str = "visible") -> Report:
    """Macro Recall@K / MRR: each sample (of `modes`) ranked over its own world's gallery, against its
    true images (`protocol="visible"`) or its labelled image only ("label")."""
    model.eval()
    img = model.embed_split(data.image_feats, len(data.image_ids), chunk)
    txt = torch.cat([model.embed_queries(take(data.text_feats, slice(s, s + chunk)))
                     for s in range(0, len(data), chunk)])
    modes_of = data.text_feats["mode"]
    mix = model.mix()
    samples = []
    for world, idx in data.world_images.items():
        members = [i for i, w in enumerate(data.world) if w == world and data.keys[i][1] in modes]
        if not members:
            continue
        scores = img.take(idx).scores(txt[members], modes_of[members], mix)
        order = scores.argsort(dim=1, descending=True)
        for row, i in enumerate(members):
            ranked = [data.image_ids[idx[j]] for j in order[row].tolist()]
            truth = data.relevant[i] if protocol == "visible" else {int(data.label[i])}
            samples.append(Sample(world, ranked, {data.image_ids[j] for j in truth}))
    return evaluate(samples, ks=ks, environments=data.world_images)


@dataclass
class TrainConfig:
    loss: str = "drc"
    loss_args: dict[str, Any] = field(default_factory=dict)
    epochs: int = 20
    batch_size: int = 128
    lr: float = 1e-4
    betas: tuple[float, float] = (0.9, 0.98)
    eps: float = 1e-6
    weight_decay: float = 0.2
    seed: int = 46
    select_k: int = 10  # checkpoint selection: best validation macro R@select_k
    # ... against the labelled image ("label", the paper's protocol) or every true image ("visible", whose
    # R@10 is capped at 10 / #true images and so barely moves for objects seen in many views)
    select_protocol: str = "label"
    # "world": each batch holds whole worlds' samples, so the other label images of a batch are mostly views
    # of the same home (hard negatives: the same furniture, look-alike objects) as ranking meets them;
    # "random": samples shuffled across worlds (the seed code's batches).
    batching: str = "world"
    threads: int | None = None  # torch intra-op threads while training (None: leave as set). On a busy
    # 2-core machine small models run far faster with 1 thread (2 threads measured 20-70x slower per step).


def batch_order(data: SplitData, size: int, batching: str, gen: torch.Generator) -> list[torch.Tensor]:
    """One epoch's batches of sample indices (see `TrainConfig.batching`)."""
    if batching == "random":
        order = torch.randperm(len(data), generator=gen)
    elif batching == "world":
        by_world: dict[str, list[int]] = {}
        for i, w in enumerate(data.world):
            by_world.setdefault(w, []).append(i)
        groups = list(by_world.values())
        order = torch.tensor([groups[g][j] for g in torch.randperm(len(groups), generator=gen).tolist()
                              for j in torch.randperm(len(groups[g]), generator=gen).tolist()], dtype=torch.long)
    else:
        raise ValueError(f"batching must be world or random, got {batching!r}")
    return [order[s:s + size] for s in range(0, len(order), size)]


@dataclass
class TrainResult:
    history: list[dict[str, Any]]
    best_epoch: int
    best_metric: float
    checkpoint: Path | None


def _seed_all(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def train(model_config: RelaXFormerConfig, train_data: SplitData, val_data: SplitData | None,
          config: TrainConfig | None = None, out_dir: Path | str | None = None,
          extra: dict[str, Any] | None = None,
          log: Callable[[dict[str, Any]], None] | None = None) -> tuple[RelaXFormer, TrainResult]:
    """Train a model; returns the best model (by validation R@select_k; the last one without validation)
    and the history. With `out_dir`, the best checkpoint is saved there (with `extra`, e.g. the feature
    spec) and history.json beside it."""
    config = config or TrainConfig()
    with torch_threads(config.threads):
        return _train(model_config, train_data, val_data, config, out_dir, extra, log)


def _train(model_config, train_data, val_data, config, out_dir, extra, log):
    _seed_all(config.seed)
    model = RelaXFormer(model_config)
    model.set_input_stats(train_data.image_feats)
    loss_fn = build_loss(config.loss, **config.loss_args)
    params = list(model.parameters()) + list(loss_fn.parameters())
    opt = torch.optim.AdamW(params, lr=config.lr, betas=tuple(config.betas), eps=config.eps,
                            weight_decay=config.weight_decay)
    gen = torch.Generator().manual_seed(config.seed)
    out = Path(out_dir) if out_dir is not None else None
    history: list[dict[str, Any]] = []
    best_metric, best_epoch, best_state = -math.inf, -1, None
    for epoch in range(1, config.epochs + 1):
        model.train()
        t0 = time.perf_counter()
        losses = []
        for batch in batch_order(train_data, config.batch_size, config.batching, gen):
            if len(batch) < 2:
                continue  # a contrastive batch needs at least one negative column
            images = take(train_data.image_feats, train_data.label[batch])
            sim = model(take(train_data.text_feats, batch), images)
            loss = loss_fn(sim, unlabeled_mask(train_data, batch))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        row: dict[str, Any] = {"epoch": epoch, "loss": float(np.mean(losses)) if losses else float("nan"),
                               "batches": len(losses), "seconds": round(time.perf_counter() - t0, 3)}
        if val_data is not None:
            report = evaluate_model(model, val_data, protocol=config.select_protocol)
            row.update({f"val_{k}": v for k, v in report.to_dict().items() if k.startswith(("R@", "MRR"))})
            metric = report.recall.get(config.select_k, report.recall[max(report.recall)])
        else:
            metric = -row["loss"]
        if metric > best_metric:
            best_metric, best_epoch = metric, epoch
            best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
            if out is not None:
                info = {**dataclasses.asdict(config), "epoch": epoch, "val_metric": metric}
                model.save(out, extra={**(extra or {}), "train": info})
        history.append(row)
        if log:
            log(row)
    if out is not None:
        (out / "history.json").write_text(json.dumps(history, indent=2))
    if best_state is not None:
        model.load_state_dict(best_state)
    return model.eval(), TrainResult(history, best_epoch, best_metric, out)
