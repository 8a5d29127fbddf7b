"""Training cost: feature extraction per image and training seconds per epoch of `fetchcarry train
relaxformer`, on a synthetic dataset in the worlds layout (retrieval/synth.py) built here, so the
figure needs no simulator. The real-data timings are in retrieval/README.md.

    python -m bench.training [--quick]
"""

from __future__ import annotations

import json
import statistics
import tempfile
import time
from pathlib import Path

from bench.doubles import use_test_doubles
from bench.figures import Figure, main_for

use_test_doubles()  # this checkout first on every process's import path (the code measured)

BENCH = "training"


def run(quick: bool = False, smoke: bool = False) -> list[Figure]:
    import typer

    from orchestrator.cli import app
    from retrieval.synth import make_dataset

    worlds, per_world, epochs = (6, 4, 1) if smoke else (8, 16, 2) if quick else (20, 24, 5)
    tmp = Path(tempfile.mkdtemp(prefix="fcbench-train-", dir="/tmp"))
    dataset = make_dataset(tmp / "ds", n_worlds=worlds, images_per_world=per_world, size=128, seed=3,
                           splits={"train": list(range(worlds - 4)), "val": [worlds - 4, worlds - 3],
                                   "test": [worlds - 2, worlds - 1]})
    out = tmp / "model"
    t0 = time.perf_counter()
    code = typer.main.get_command(app).main(
        ["train", "relaxformer", "--dataset", str(dataset), "--loss", "drc", "--out", str(out), "--epochs",
         str(epochs), "--batch-size", "32", "--threads", "1"], prog_name="fetchcarry", standalone_mode=False)
    total = time.perf_counter() - t0
    if code:
        raise RuntimeError(f"train relaxformer exited {code}")
    history = json.loads((out / "history.json").read_text())
    seconds = [row["seconds"] for row in history if "seconds" in row]
    images = worlds * per_world
    what = (f"synthetic dataset, {worlds} worlds x {per_world} images at 128², DRC, batch 32, EfficientNet-Lite0 "
            "224² + 7x7 tokens + SOG + MiniLM, 1 thread")
    return [Figure(BENCH, "training time per epoch (median)", statistics.median(seconds), "s",
                   what + ", validation included"),
            Figure(BENCH, "train command wall, cold feature cache", total, "s", f"{what}, {epochs} epochs, "
                   f"{images} images featurised")]


if __name__ == "__main__":
    main_for(run, __doc__)
