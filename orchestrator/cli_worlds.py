"""CLI faces of worlds/: `worlds show` and `dataset build` (mounted by orchestrator/cli.py with add_typer).

Thin: parse, call worlds/ (and the Ray fan-out), print. Mistakes a user can make (bad numbers, an --out that
holds another dataset, an invalid world) end in one `error: ...` line and exit code 2, without traceback.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path
from typing import Annotated

import typer

worlds_app = typer.Typer(help="Procedural worlds: look at one.", no_args_is_help=True)
dataset_app = typer.Typer(help="Datasets of worlds, exploration images and instructions.",
                          no_args_is_help=True)


def _fail(message: str) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(2)


@worlds_app.command("show")
def show(seed: Annotated[int, typer.Option("--seed", help="world seed (the world id is w<seed>)")],
         out: Annotated[Path, typer.Option("--out", help="folder for overview.png, montage.png, the world")],
         camera_size: Annotated[int, typer.Option("--camera-size", help="image size, pixels")] = 256) -> None:
    """Generate world w<seed>, explore it and write an overview and a montage of its images."""
    if seed < 0:
        _fail("--seed must be >= 0")
    if camera_size < 32 or camera_size > 1024:
        _fail("--camera-size must be between 32 and 1024")
    from plugins.roles.worlds import WorldError
    from worlds.dataset import process_loader
    from worlds.explore import WaypointExplorer, load_cached
    from worlds.floorplan import FloorPlan
    from worlds.overview import montage, overview_image, write_png_atomic

    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        _fail(f"cannot create --out {out}: {exc.strerror}")
    world_id = f"w{seed:06d}"
    loader = process_loader(camera_size)
    try:
        world = loader.load(world_id)
    except WorldError as exc:
        _fail(str(exc))
    explorer = WaypointExplorer({})
    world_dir = out / world_id
    tmp = Path(tempfile.mkdtemp(prefix=f".{world_id}-", dir=out))
    try:
        cached = world_dir if (world_dir / "exploration.json").is_file() else tmp
        if cached is tmp:
            (tmp / "world.json").write_text(world.spec.to_json())
        exploration = explorer.explore(world, str(cached))
        if cached is tmp:
            if world_dir.exists():
                shutil.rmtree(world_dir)
            tmp.rename(world_dir)
            exploration = load_cached(world_dir)  # paths into the final folder, not the renamed temp one
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    waypoints = FloorPlan(world.spec).waypoints(explorer.config.waypoints_per_room)
    write_png_atomic(out / "overview.png", overview_image(world, waypoints=waypoints))
    write_png_atomic(out / "montage.png", montage(exploration, world_dir))
    spec = world.spec
    typer.echo(f"{world_id}: {len(spec.rooms)} rooms ({', '.join(r.name for r in spec.rooms)}), "
               f"{len(spec.receptacles)} receptacles, {len(spec.objects)} objects, "
               f"{len(exploration.images)} images")
    typer.echo(f"wrote {out / 'overview.png'}, {out / 'montage.png'}, {world_dir}/")


@dataset_app.command("build")
def build(envs: Annotated[int, typer.Option("--envs", help="number of environments (worlds)")],
          out: Annotated[Path, typer.Option("--out", help="dataset folder (resumable)")],
          seed: Annotated[int, typer.Option("--seed", help="dataset seed")] = 0,
          workers: Annotated[int, typer.Option("--workers", help="Ray workers; 0: in this process")] = 2,
          instructions: Annotated[int, typer.Option("--instructions", help="instructions per world")] = 20,
          ) -> None:
    """Generate, explore and instruct N worlds in parallel; skip finished ones; write manifest.json."""
    if envs < 1:
        _fail("--envs must be >= 1")
    if workers < 0:
        _fail("--workers must be >= 0")
    if seed < 0 or seed > 9999:
        _fail("--seed must be between 0 and 9999")
    if out.exists() and not out.is_dir():
        _fail(f"--out {out} exists and is not a folder")
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from orchestrator.dataset_build import build as run_build
    from worlds.dataset import BuildConfig, DatasetError, check_target

    config = BuildConfig(seed=seed, instructions_per_world=instructions)
    try:
        check_target(envs, out, config)  # before the progress bar, so an error is one line
    except DatasetError as exc:
        _fail(str(exc))
    start = time.perf_counter()
    with Progress(TextColumn("[bold]worlds"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  TextColumn("{task.description}")) as bar:
        task = bar.add_task("", total=envs)

        def step(summary: dict) -> None:
            bar.update(task, advance=1, description=f"{summary['world_id']} ({summary['images']} images)")

        try:
            manifest = run_build(envs, str(out), config, workers, progress=step)
        except DatasetError as exc:
            _fail(str(exc))
        except PermissionError as exc:
            _fail(f"cannot write {exc.filename or out}: permission denied")
    elapsed = time.perf_counter() - start
    for line in report_lines(manifest):
        typer.echo(line)
    typer.echo(f"built in {elapsed:.1f} s with {workers} worker(s); manifest: {out / 'manifest.json'}")


def report_lines(manifest: dict) -> list[str]:
    """The paper-style statistics and the oracle check, one figure per line."""
    s = manifest["stats"]
    lines = [f"environments: {s['environments']}", f"images: {s['images']}",
             f"instructions: {s['instructions']}", f"vocabulary size: {s['vocabulary']}",
             f"total words: {s['total_words']}",
             f"mean instruction length: {s['mean_instruction_length']} words"]
    if "sentence_shapes_used" in s:
        per = s["instructions_per_world"]
        lines.append(f"sentence shapes: {s['sentence_shapes_used']} of {s['sentence_shapes']}; instructions per "
                     f"world: {per['min']}-{per['max']} (mean {per['mean']}, asked {per['requested']}), "
                     f"{s['worlds_short']} world(s) short of pairs")
    splits = manifest["splits"]
    lines.append("splits (environments): " + ", ".join(f"{k} {len(v)}" for k, v in splits.items()))
    o = manifest["oracles"]
    for name, value in o["recall"].items():
        verdict = "ok" if value <= o["threshold"] else "TOO EASY"
        lines.append(f"oracle R@{o['k']} ({o['split']}) {name}: {value:.3f} "
                     f"({verdict}, must be <= {o['threshold']})")
    return lines
