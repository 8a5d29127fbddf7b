"""`make demo`: the main job end to end, on embedded defaults (local Ray, embedded Redis), in runs/demo/.

1. build a small dataset of procedural homes (Fetch explores each; instructions with ground truth);
2. run the test split's episodes with 2 workers: retrieval with the project's shipped `relaxformer`
   checkpoint (no training step: `retrieval/checkpoints/default/`, trained on other homes as its
   provenance.json says) → oracle user selection → planar navigation → perception grasp → perception
   placement, recording every episode that reaches the simulator and printing the video of the first that
   reached placement;
3. print the per-phase report and where the artifacts are.

Each step is the CLI a user would type (shown before it runs), except the dataset build, which uses a
smaller exploration (fewer views per waypoint) than `dataset build`'s defaults so the demo stays within a
few minutes on 2 cores. Steps whose output exists are skipped, so a second `make demo` only reruns the
episodes.
"""

from __future__ import annotations

import json
import shlex
import sys
import time
from pathlib import Path

import typer

from orchestrator.cli import app

DEMO = Path("runs/demo")
WORLDS = 10  # 2 test worlds: about 15 instructions, 10 of them with targets the gripper can span
SEED = 3
EXPLORE = {"waypoints_per_room": 3, "headings": 8, "tilts": [0.3]}


def _cli(*args: str) -> None:
    print(f"\n$ fetchcarry {shlex.join(args)}", flush=True)
    # Not standalone: click returns the exit code of typer.Exit (a user error, already printed) instead.
    code = typer.main.get_command(app).main(list(args), prog_name="fetchcarry", standalone_mode=False)
    if code:
        sys.exit(code)


def build_dataset(out: Path) -> None:
    from orchestrator.cli_worlds import report_lines
    from orchestrator.dataset_build import build
    from worlds.dataset import BuildConfig

    print(f"\n# dataset: {WORLDS} procedural homes (seed {SEED}) into {out}", flush=True)
    start = time.perf_counter()
    manifest = build(WORLDS, str(out), BuildConfig(seed=SEED, explore=EXPLORE), workers=2,
                     progress=lambda s: print(f"  {s['world_id']}: {s['images']} images", flush=True))
    for line in report_lines(manifest):
        print(f"  {line}")
    print(f"  built in {time.perf_counter() - start:.1f} s", flush=True)


def first_placement_video(run_dir: Path, batch: str) -> Path | None:
    """The recording of the first episode (in batch order) that got as far as placing the object.

    Every episode is recorded (an episode that ends at selection never starts the simulator, so it costs
    nothing), because which one reaches placement is known only afterwards."""
    from orchestrator.session import open_store

    with open_store(run_dir, None) as store:
        results = {r["episode_id"]: r for r in store.results(batch)}
        order = store.episode_ids(batch)
    for episode_id in order:
        if (results.get(episode_id) or {}).get("phases", {}).get("placing"):
            path = run_dir / "work" / "recordings" / batch / f"{episode_id}.mp4"
            if path.is_file():
                return path
    return None


def main() -> None:
    start = time.perf_counter()
    DEMO.mkdir(parents=True, exist_ok=True)
    from retrieval.plugin import DEFAULT_CHECKPOINT

    dataset, model, run_dir = DEMO / "dataset", DEFAULT_CHECKPOINT, DEMO / "run"
    build_dataset(dataset)
    out = DEMO / "batch.json"
    print(f"\n$ fetchcarry run --dataset {dataset} --split test ... --json > {out}", flush=True)
    args = ["run", "--dataset", str(dataset), "--split", "test", "--limit", "10", "--workers", "2",
            "--retriever", "relaxformer", "--config", f"retriever.cache_dir={(dataset / '.features-cache').resolve()}",
            "--selector", "oracle", "--navigator", "planar", "--grasper", "perception", "--placer", "perception",
            "--k", "10", "--record", "10", "--run-dir", str(run_dir), "--json"]
    from contextlib import redirect_stdout
    from io import StringIO

    captured = StringIO()
    with redirect_stdout(captured):
        _cli(*args)
    out.write_text(captured.getvalue())
    batch = json.loads(captured.getvalue().strip().splitlines()[-1])["batch_id"]
    _cli("report", batch, "--run-dir", str(run_dir))
    video = first_placement_video(run_dir, batch)
    print("\nartifacts:")
    print(f"  dataset (images, instructions): {dataset.resolve()}")
    print(f"  retriever checkpoint:           {model.resolve()}")
    print(f"  report chart:                   {(run_dir / 'reports' / f'{batch}.png').resolve()}")
    if video is not None:
        print(f"  video of the first episode that reached placement: {video.resolve()}")
    else:
        print("  no episode reached placement, so there is no placement video")
    print(f"\ndemo finished in {time.perf_counter() - start:.0f} s (batch {batch})")


if __name__ == "__main__":
    main()
