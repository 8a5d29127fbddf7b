"""Train several retrieval variants on one dataset with its features loaded once; test-split R@K per mode.

Run:  HF_HUB_OFFLINE=1 PYTHONPATH=. python bench/retrieval_sweep.py DATASET 'VARIANTS_JSON'

VARIANTS_JSON is a list of {"train": TrainConfig fields, "streams": [...], "model": RelaXFormerConfig
overrides, "up": "none" | "oracle-truth" | "labeler"}. "labeler" takes its unlabeled positives from the
previous variant's model: the top 20 of each train query's gallery whose score reaches the median score of
the split's labelled images in that mode (the `score` verifier of `retrieval.labeler`, in tensors, so
nothing is re-read); precision / recall against visibility are printed. One JSON line per variant: best
epoch, validation R@10 (label protocol), test R@5/10/20 under both protocols, seconds. Why a bench and not
`eval ablation`: it sweeps training settings too (learning rate, epochs, positives), not only losses and
streams. Not part of `make bench` (minutes per variant).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time

import numpy as np
import torch

from retrieval import evaluation as ev
from retrieval.data import Dataset
from retrieval.runs import RunConfig, load_split, prepare, stream_overrides
from retrieval.train import SplitData, TrainConfig, train

MODEL = {"d_model": 256, "image_layers": 2, "text_layers": 2, "embed_dim": 256}


def score_labeled(model, data: SplitData, top_k: int = 20) -> SplitData:
    scorer = ev.EmbeddingScorer(model)
    rows, label_scores = {}, {0: [], 1: []}
    for world, idx in data.world_images.items():
        members = [i for i, w in enumerate(data.world) if w == world]
        scores = scorer.scores(data, members, idx).detach()
        for r, i in enumerate(members):
            mode = int(data.text_feats["mode"][i])
            label_scores[mode].append(float(scores[r, idx.index(int(data.label[i]))]))
            rows[i] = (scores[r], idx, mode)
    threshold = {m: float(np.median(v)) for m, v in label_scores.items() if v}
    positives, tp, accepted, true = [frozenset()] * len(data), 0, 0, 0
    for i, (row, idx, mode) in rows.items():
        top = torch.topk(row, min(top_k, len(idx)))
        ok = frozenset(idx[j] for s, j in zip(top.values.tolist(), top.indices.tolist(), strict=True)
                       if s >= threshold[mode])
        positives[i] = ok
        tp, accepted, true = tp + len(ok & data.relevant[i]), accepted + len(ok), true + len(data.relevant[i])
    print(json.dumps({"labeler_precision": round(tp / max(accepted, 1), 3), "labeler_recall":
                      round(tp / max(true, 1), 3), "thresholds": threshold}), flush=True)
    return dataclasses.replace(data, positives=positives)


def with_positives(up: str, tr: SplitData, previous) -> SplitData:
    if up == "oracle-truth":
        return dataclasses.replace(tr, positives=tr.relevant)
    if up == "labeler":
        return score_labeled(previous, tr)
    if up != "none":
        raise SystemExit(f"error: unknown up {up!r} (none, oracle-truth, labeler)")
    return tr


def main() -> None:
    dataset, variants = Dataset(sys.argv[1]), json.loads(sys.argv[2])
    torch.set_num_threads(1)
    run = RunConfig(unlabeled="none")
    t0 = time.perf_counter()
    fz, tr, va, _ = prepare(dataset, run, dataset.root / ".features-cache", 1)
    te = load_split(dataset, "test", fz, "none")
    print(json.dumps({"loaded_seconds": round(time.perf_counter() - t0)}), flush=True)
    last = None
    for v in variants:
        data = with_positives(v.get("up", "none"), tr, last)
        cfg = fz.model_config(**{**stream_overrides(v.get("streams", run.streams)), **MODEL, **v.get("model", {})})
        t0 = time.perf_counter()
        last, res = train(cfg, data, va, TrainConfig(**{"threads": 1, **v.get("train", {})}))
        s = ev.summary(ev.rank_split(ev.EmbeddingScorer(last), te))
        test = {m: {p: {k: round(s[m][p][k], 3) for k in ("R@5", "R@10", "R@20")} for p in s[m]} for m in s}
        print(json.dumps({"variant": v, "best_epoch": res.best_epoch, "val_R@10": round(res.best_metric, 3),
                          "test": test, "seconds": round(time.perf_counter() - t0)}), flush=True)


if __name__ == "__main__":
    main()
