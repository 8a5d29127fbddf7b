"""Train the RelaX-Former-like model on a dataset directory and print its figures.

Run:  HF_HUB_OFFLINE=1 PYTHONPATH=. python bench/retrieval_train.py DATASET [--epochs 20] [--loss drc]
          [--cache DIR] [--out CHECKPOINT_DIR] [--effnet-size 224] [--no-sog] [--no-minilm] [--threads 1]

Frozen encoders: EfficientNet-Lite0 (ImageNet, global + 7×7 map), the segmentation-overlay stream,
MiniLM, and with `--clip` a CLIP-like model trained by bench/clip_train.py (no pretrained CLIP weights
exist offline). Prints feature-extraction time, the
per-epoch mean loss and validation R@10, then test Recall@K / MRR per mode against the random-ranking
expectation (the same model untrained, seed 0).
"""

from __future__ import annotations

import argparse
import os
import time

import torch

from retrieval.clip_train import clip_spec
from retrieval.data import Dataset
from retrieval.features import FeatureSpec, Featurizer
from retrieval.model import RelaXFormer
from retrieval.train import TrainConfig, build_split, evaluate_model, train


def _fmt(rep) -> str:
    return " ".join(f"{k} {v:.3f}" for k, v in rep.to_dict().items() if k.startswith(("R@", "MRR")))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--epochs", type=int, default=20)
    ap.add_argument("--loss", default="drc")
    ap.add_argument("--batch-size", type=int, default=128)
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--cache", default=None)
    ap.add_argument("--out", default=None)
    ap.add_argument("--effnet-size", type=int, default=224)
    ap.add_argument("--no-sog", action="store_true")
    ap.add_argument("--no-minilm", action="store_true")
    ap.add_argument("--clip", default=None, help="weights from bench/clip_train.py: adds the CLIP stream")
    ap.add_argument("--no-effnet", action="store_true", help="drop the EfficientNet stream (and SOG)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    torch.set_num_threads(args.threads)
    spec = FeatureSpec(effnet=None if args.no_effnet else {"image_size": args.effnet_size}, effnet_map=7,
                       sog=not (args.no_sog or args.no_effnet), minilm=not args.no_minilm,
                       threads=args.threads, clip=clip_spec(args.clip) if args.clip else None)
    ds = Dataset(args.dataset)
    t = time.perf_counter()
    fz = Featurizer(spec, cache=args.cache)
    tr, va, te = (build_split(ds, s, fz) for s in ("train", "val", "test"))
    n_img = len(tr.image_ids) + len(va.image_ids) + len(te.image_ids)
    print(f"features: {n_img} images, {len(tr)}/{len(va)}/{len(te)} samples (train/val/test), "
          f"{time.perf_counter() - t:.1f} s (cache {args.cache or 'off'})")
    cfg = fz.model_config()
    tc = TrainConfig(loss=args.loss, epochs=args.epochs, batch_size=args.batch_size, lr=args.lr)
    t = time.perf_counter()
    def log(r):
        val = r.get("val_R@10", float("nan"))
        print(f"  epoch {r['epoch']:>3}: loss {r['loss']:.4f} val R@10 {val:.3f} ({r['seconds']} s)")

    model, result = train(cfg, tr, va, tc, out_dir=args.out, extra={"features": spec.to_dict()}, log=log)
    print(f"training: {time.perf_counter() - t:.1f} s, best epoch {result.best_epoch} "
          f"(val R@{tc.select_k} {result.best_metric:.3f})")
    torch.manual_seed(0)
    untrained = RelaXFormer(cfg)
    for mode in ("target", "receptacle"):
        print(f"test {mode:>10}: trained   {_fmt(evaluate_model(model, te, modes=(mode,)))}")
        print(f"test {mode:>10}: untrained {_fmt(evaluate_model(untrained, te, modes=(mode,)))}")


if __name__ == "__main__":
    main()
