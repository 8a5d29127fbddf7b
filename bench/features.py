"""Feature extraction speed of the shipped image streams (regions over EfficientNet-Lite0 at 256², oracle
masks): the backbone in torch eager vs ONNX Runtime side by side at one thread in one process, then the
whole `fetchcarry dataset features` path (cache writes included) with 2 Ray workers, on a synthetic
dataset at 320² in the worlds layout built here (retrieval/synth.py), so no simulator is needed.
Real-data figures: `fetchcarry dataset features DIR --workers 2` prints images/s (retrieval/README.md).

    python -m bench.features [--quick]
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

from bench.doubles import use_test_doubles
from bench.figures import Figure, main_for

use_test_doubles()  # this checkout first on every process's import path (the code measured)

BENCH = "features"
SPEC = {"effnet": {"image_size": 256}, "sog": False, "regions": {"image_size": 256, "map_size": 3},
        "segmenter": {"name": "oracle-masks", "config": {}}}


def _images(dataset: Path):
    from retrieval.data import Dataset

    ds = Dataset(dataset)
    images, paths = [], []
    for wid in ds.split("train"):
        world = ds.world(wid)
        for record in world.images:
            images.append(world.load_rgb(record))
            paths.append(world.image_path(record))
    return ds, images, paths


def _per_second(runtime: str, images, paths) -> float:
    import torch

    from retrieval.encoders import EfficientNetLite0, RegionEncoder
    from retrieval.segmenters import make_segmenter

    torch.set_num_threads(1)
    encoder = RegionEncoder(EfficientNetLite0(image_size=256, threads=1, runtime=runtime),
                            make_segmenter(SPEC["segmenter"]), threads=1, **SPEC["regions"])
    encoder.features(images[:2], paths[:2])  # warm-up (and the ONNX export)
    t0 = time.perf_counter()
    encoder.features(images, paths)
    return len(images) / (time.perf_counter() - t0)


def run(quick: bool = False, smoke: bool = False) -> list[Figure]:
    from orchestrator import features_build
    from retrieval.synth import make_dataset

    worlds, per_world = (1, 4) if smoke else (4, 24) if quick else (12, 64)
    tmp = Path(tempfile.mkdtemp(prefix="fcbench-feat-", dir="/tmp"))
    try:
        root = make_dataset(tmp / "ds", n_worlds=worlds, images_per_world=per_world, size=320, seed=5,
                            splits={"train": list(range(worlds)), "val": [0], "test": [0]}, n_objects=6)
        ds, images, paths = _images(root)
        what = (f"synthetic 320² images ({len(images)}), regions over EfficientNet-Lite0 256² + 3x3 tokens, "
                "oracle masks, 1 thread, one process, no cache")
        speeds = {rt: _per_second(rt, images, paths) for rt in ("torch", "onnx")}
        figures = [Figure(BENCH, f"images/s, backbone in {rt}", v, "img/s", what) for rt, v in speeds.items()]
        figures.append(Figure(BENCH, "onnx / torch speed-up", speeds["onnx"] / speeds["torch"], "x",
                              "same images, same process, measured side by side"))
        worlds_done: list[dict] = []
        summary = features_build.run(root, ds.split("train"), {**SPEC, "threads": 1}, tmp / "cache", workers=2,
                                     progress=worlds_done.append)
        figures.append(Figure(BENCH, "images/s, dataset features --workers 2", summary["computed_per_second"],
                              "img/s", f"{summary['computed']} synthetic 320² images, default runtime (onnx), "
                              "cache writes, Ray start and the ONNX export included"))
        steady = worlds_done[2:]  # each worker's first world carries its start-up (weights, ONNX export)
        if steady:
            rate = 2 * sum(w["images"] for w in steady) / sum(w["seconds"] for w in steady)
            figures.append(Figure(BENCH, "images/s, dataset features --workers 2, steady state", rate, "img/s",
                                  "the same run without each worker's first world: what a long build gets"))
        return figures
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main_for(run, __doc__)
