"""Train a small open_clip from scratch on a dataset's train split and save it as a local weights file.

Run:  PYTHONPATH=. python bench/clip_train.py DATASET OUT_PREFIX [--epochs 10] [--image-size 128]
Then: bench/retrieval_train.py DATASET --clip OUT_PREFIX.safetensors uses it as the CLIP-like stream.

Default model (the feasibility notes' tiny one): ModifiedResNet layers (1,1,1,1) width 16, text width 128
× 2 layers, embed 256. Prints the mean loss per epoch.
"""

from __future__ import annotations

import argparse

import torch

from retrieval.clip_train import ClipTrainConfig, clip_pairs, save_clip, tiny_clip_config, train_clip
from retrieval.data import Dataset
from retrieval.encoders import OpenCLIP


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("out")
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--batch-size", type=int, default=128)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--image-size", type=int, default=128)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg = tiny_clip_config(args.image_size)
    images, pairs = clip_pairs(Dataset(args.dataset), "train")
    print(f"{len(images)} images, {len(pairs)} (image, phrase) pairs")
    enc = OpenCLIP(arch=None, model_cfg=cfg, seed=0)
    tc = ClipTrainConfig(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr)
    train_clip(enc, images, pairs, tc, log=lambda r: print(f"  epoch {r['epoch']:>3}: loss {r['loss']:.4f} "
                                                             f"({r['seconds']} s)", flush=True))
    print("saved", save_clip(enc, args.out, cfg))


if __name__ == "__main__":
    main()
