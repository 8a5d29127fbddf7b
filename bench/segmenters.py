"""Segmenter quality against the simulator's instance masks, and speed.

Run:  PYTHONPATH=. python -m bench.segmenters [DATASET] [--segmenter rgbd] [--limit N]

Without DATASET a tiny one is built first (`dataset build --envs 3 --seed 1 --workers 1`, ≈ 1–2 min) under
artifacts/bench-seg-ds (reused when present). For every image and every ground-truth entity with at least
100 visible pixels: the best IoU of any predicted segment. Printed per segmenter and entity kind
(objects / receptacles): mean best-IoU, share with IoU ≥ 0.5, and milliseconds per image (segmentation
only: file reads not counted, except the mask file the oracle itself reads).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from PIL import Image

from plugins import Registry
from retrieval.data import Dataset, load_rgb, load_seg

MIN_GT_PIXELS = 100
DEFAULT_DATASET = Path("artifacts/bench-seg-ds")


def best_iou(gt: np.ndarray, pred: np.ndarray, min_pixels: int = MIN_GT_PIXELS) -> dict[int, float]:
    """For each gt label (> 0) with ≥ `min_pixels` pixels: the best IoU of any predicted label (> 0)."""
    g, p = gt.ravel().astype(np.int64), pred.ravel().astype(np.int64)
    ng, npred = int(g.max()) + 1, int(p.max()) + 1
    inter = np.bincount(g * npred + p, minlength=ng * npred).reshape(ng, npred)
    area_g, area_p = inter.sum(1), inter.sum(0)
    iou = inter / np.maximum(area_g[:, None] + area_p[None, :] - inter, 1)
    iou[:, 0] = 0.0
    return {int(lbl): float(iou[lbl].max()) for lbl in range(1, ng) if area_g[lbl] >= min_pixels}


def ensure_dataset(path: Path) -> Path:
    if (path / "manifest.json").exists():
        return path
    print(f"building a tiny dataset at {path} ...", file=sys.stderr, flush=True)
    subprocess.run([sys.executable, "-m", "orchestrator.cli", "dataset", "build", "--envs", "3", "--seed", "1",
                    "--out", str(path), "--workers", "1"], check=True)
    return path


def measure(dataset: Path, segmenter: str, limit: int | None = None, config: dict | None = None) -> dict:
    ds = Dataset(dataset)
    seg = Registry().create("segmenter", segmenter, config or {})
    ious: dict[str, list[float]] = {"object": [], "receptacle": []}
    seconds, images, segments = 0.0, 0, 0
    for world_id in sorted({w for ws in ds.splits.values() for w in ws}):
        world = ds.world(world_id)
        kind_of_label = {}
        for kind, key in (("receptacle", "receptacles"), ("object", "objects")):
            for e in world.spec.get(key, []):
                if e["id"] in world.seg_ids:
                    kind_of_label[world.seg_ids[e["id"]]] = kind
        for rec in world.images:
            if limit is not None and images >= limit:
                break
            rgb = load_rgb(world.image_path(rec))
            depth_path = world.root / rec.meta["depth"] if "depth" in rec.meta else None
            depth = np.asarray(Image.open(depth_path)).astype(np.uint16) if depth_path else None
            gt = load_seg(world.seg_path(rec))
            record = dataclasses.replace(rec.without_ground_truth(), path=str(world.image_path(rec)),
                                         meta={**rec.meta, "seg": str(world.seg_path(rec))})
            t = time.perf_counter()
            pred = seg.segment(rgb, depth, record)
            seconds += time.perf_counter() - t
            images += 1
            segments += int(pred.max())
            for lbl, v in best_iou(gt, pred).items():
                if lbl in kind_of_label:
                    ious[kind_of_label[lbl]].append(v)
    out = {"segmenter": segmenter, "images": images, "ms_per_image": 1000 * seconds / max(images, 1),
           "segments_per_image": segments / max(images, 1)}
    for kind, vals in ious.items():
        a = np.array(vals, float)
        out[kind] = {"n": int(a.size), "mean_best_iou": float(a.mean()) if a.size else float("nan"),
                     "share_iou_0.5": float((a >= 0.5).mean()) if a.size else float("nan")}
    return out


def run(quick: bool = False, smoke: bool = False) -> list:
    """`make bench` entry: both built-in segmenters on the tiny dataset (quick: first 60 images, smoke: 3)."""
    from bench.figures import Figure

    dataset = ensure_dataset(DEFAULT_DATASET)
    figures = []
    for name in ("oracle-masks", "rgbd"):
        m = measure(dataset, name, limit=3 if smoke else 60 if quick else None)
        what = f"{m['images']} images of {dataset.name}, GT entities ≥ {MIN_GT_PIXELS} px"
        for kind in ("object", "receptacle"):
            k = m[kind]
            figures.append(Figure("segmenters", f"{name} {kind} mean best-IoU", k["mean_best_iou"], "",
                                  f"{k['n']} {kind} views; {what}"))
            figures.append(Figure("segmenters", f"{name} {kind} share IoU≥0.5", k["share_iou_0.5"], "",
                                  f"{k['n']} {kind} views; {what}"))
        figures.append(Figure("segmenters", f"{name} time", m["ms_per_image"], "ms/image", "256² one process"))
    return figures


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", nargs="?", type=Path, default=None)
    ap.add_argument("--segmenter", action="append", help="name (repeatable); default both built-ins")
    ap.add_argument("--limit", type=int, default=None, help="first N images only")
    ap.add_argument("--config", default="{}", help="JSON config for the segmenter(s)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    dataset = args.dataset or ensure_dataset(DEFAULT_DATASET)
    for name in args.segmenter or ["oracle-masks", "rgbd"]:
        m = measure(dataset, name, args.limit, json.loads(args.config))
        if args.json:
            print(json.dumps(m))
            continue
        print(f"{name}: {m['images']} images, {m['ms_per_image']:.1f} ms/image, "
              f"{m['segments_per_image']:.1f} segments/image")
        for kind in ("object", "receptacle"):
            k = m[kind]
            print(f"  {kind:10s} n={k['n']:4d}  mean best-IoU {k['mean_best_iou']:.3f}  "
                  f"share IoU≥0.5 {k['share_iou_0.5']:.3f}")


if __name__ == "__main__":
    main()
