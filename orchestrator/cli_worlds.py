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

from orchestrator.cluster import ClusterError

worlds_app = typer.Typer(help="Procedural worlds: look at one.", no_args_is_help=True)
dataset_app = typer.Typer(help="Datasets of worlds, exploration images and instructions.",
                          no_args_is_help=True)


def _fail(message: str) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(2)


@worlds_app.command("show")
def show(seed: Annotated[int, typer.Option("--seed", help="world seed (the world id is w<seed>)")],
         out: Annotated[Path, typer.Option("--out", help="folder for overview.png, montage.png, the world")],
         camera_size: Annotated[int, typer.Option("--camera-size", help="image size, pixels")] = 320) -> None:
    """Generate world w<seed>, explore it and write an overview and a montage of its images."""
    if seed < 0:
        _fail("--seed must be >= 0")
    if camera_size < 32 or camera_size > 1024:
        _fail("--camera-size must be between 32 and 1024")
    from plugins.files import atomic_write_bytes
    from plugins.roles.worlds import WorldError
    from worlds.dataset import process_loader
    from worlds.explore import WaypointExplorer, load_cached
    from worlds.floorplan import FloorPlan
    from worlds.overview import montage, overview_image, png_bytes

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
    atomic_write_bytes(out / "overview.png", png_bytes(overview_image(world, waypoints=waypoints)))
    atomic_write_bytes(out / "montage.png", png_bytes(montage(exploration, world_dir)))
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
          slots_from: Annotated[Path | None, typer.Option("--slots-from", help="a `dataset check --out` JSON: "
                                                          "referring expressions use only the attribute values "
                                                          "it found visible (>= 0.9)")] = None,
          val_envs: Annotated[int | None, typer.Option("--val-envs", help="validation environments "
                                                       "(default: 15 % of --envs)")] = None,
          test_envs: Annotated[int | None, typer.Option("--test-envs", help="test environments "
                                                        "(default: 15 % of --envs)")] = None,
          ray_address: Annotated[str | None, typer.Option("--ray-address", help="build on this Ray cluster's "
                                                          "nodes (OUT shared by all of them) instead of a "
                                                          "local one")] = None,
          explorer: Annotated[str, typer.Option("--explorer", help="explorer plugin that takes the pictures: "
                                                "waypoints (planned from the spec) or frontier (reads no "
                                                "spec)")] = "waypoints",
          ) -> None:
    """Generate, explore and instruct N worlds in parallel; skip finished ones; write manifest.json."""
    if envs < 1:
        _fail("--envs must be >= 1")
    if workers < 0:
        _fail("--workers must be >= 0")
    if instructions < 1:
        _fail("--instructions must be >= 1")
    if seed < 0 or seed > 9999:
        _fail("--seed must be between 0 and 9999")
    if out.exists() and not out.is_dir():
        _fail(f"--out {out} exists and is not a folder")
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from orchestrator.dataset_build import build as run_build
    from plugins import PluginError, Registry
    from worlds.dataset import BuildConfig, DatasetError, check_target

    try:
        Registry().get("explorer", explorer)
    except PluginError as exc:
        _fail(f"--explorer: {exc}")

    slots = _read_slots(slots_from) if slots_from is not None else None
    held = {k: v for k, v in (("val", val_envs), ("test", test_envs)) if v is not None}
    config = BuildConfig(seed=seed, instructions_per_world=instructions, slots=slots, split_envs=held or None,
                         explorer=explorer)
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
            manifest = run_build(envs, str(out), config, workers, progress=step, address=ray_address)
        except (DatasetError, ClusterError) as exc:
            _fail(str(exc))
        except PermissionError as exc:
            _fail(f"cannot write {exc.filename or out}: permission denied")
    elapsed = time.perf_counter() - start
    for line in report_lines(manifest):
        typer.echo(line)
    typer.echo(f"built in {elapsed:.1f} s with {workers} worker(s); manifest: {out / 'manifest.json'}")


def _read_slots(path: Path) -> dict:
    """The usable slots of a `dataset check --out` JSON (printed), or a one-line error."""
    import json

    from worlds.check import usable_slots

    try:
        slots = usable_slots(json.loads(path.read_text()))
    except (OSError, ValueError, AttributeError) as exc:
        _fail(f"--slots-from {path}: not a readable `dataset check` JSON ({exc})")
    typer.echo(f"referring expressions limited to {', '.join(f'{k}: {v}' for k, v in slots.items())}")
    return slots


@dataset_app.command("reinstruct")
def reinstruct(directory: Annotated[Path, typer.Argument(metavar="DIR", help="a built dataset folder")],
               slots_from: Annotated[Path, typer.Option("--slots-from", help="a `dataset check --out` JSON "
                                                        "(of this dataset): use only what it found visible")],
               ) -> None:
    """Rewrite a built dataset's instructions with referring expressions limited to the attribute values
    a check found visible; images, explorations, splits and feature caches stay. Resumable."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from worlds.dataset import DatasetError, reinstruct_dataset

    if not (directory / "manifest.json").is_file():
        _fail(f"{directory} is not a built dataset (no manifest.json)")
    slots = _read_slots(slots_from)
    start = time.perf_counter()
    with Progress(TextColumn("[bold]worlds"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn()) as bar:
        task = bar.add_task("", total=None)
        try:
            manifest = reinstruct_dataset(directory, slots, progress=lambda _: bar.update(task, advance=1))
        except DatasetError as exc:
            _fail(str(exc))
    for line in report_lines(manifest):
        typer.echo(line)
    typer.echo(f"reinstructed in {time.perf_counter() - start:.1f} s; manifest: {directory / 'manifest.json'}")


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
    for mode, p in (s.get("label_pixels") or {}).items():
        lines.append(f"{mode} pixels in its label image: median {p['median']:.0f}, 10th percentile {p['p10']:.0f} "
                     f"({p['n']} instructions)")
    splits = manifest["splits"]
    lines.append("splits (environments): " + ", ".join(f"{k} {len(v)}" for k, v in splits.items()))
    o = manifest["oracles"]
    for name, value in o["recall"].items():
        verdict = "ok" if value <= o["threshold"] else "TOO EASY"
        lines.append(f"oracle R@{o['k']} ({o['split']}) {name}: {value:.3f} "
                     f"({verdict}, must be <= {o['threshold']})")
    return lines


@dataset_app.command("features")
def features(directory: Annotated[Path, typer.Argument(metavar="DIR", help="dataset folder")],
             workers: Annotated[int, typer.Option("--workers", help="Ray workers (0: this process)")] = 2,
             streams: Annotated[str | None, typer.Option("--streams", help="image streams, as in train "
                                                         "relaxformer (default: its default)")] = None,
             effnet_size: Annotated[int, typer.Option("--effnet-size", help="EfficientNet input side")] = 256,
             segmenter: Annotated[str, typer.Option("--segmenter", help="segmenter plugin for the region "
                                                    "and overlay streams")] = "oracle-masks",
             split: Annotated[list[str] | None, typer.Option("--split", help="only these splits "
                                                             "(repeatable; default all)")] = None,
             cache: Annotated[Path | None, typer.Option("--cache", help="feature cache folder (default: "
                                                        "DIR/.features-cache, as train/eval use)")] = None,
             ray_address: Annotated[str | None, typer.Option("--ray-address", help="extract on this Ray "
                                                             "cluster's nodes (DIR and the cache shared by all "
                                                             "of them) instead of a local one")] = None,
             ) -> None:
    """Fill the feature cache of a dataset (what `train relaxformer` and `eval retrieval` read) over Ray
    workers, one world per task; resumable: cached images are not recomputed."""
    if workers < 0:
        _fail("--workers must be >= 0")
    if effnet_size < 32 or effnet_size > 1024:
        _fail("--effnet-size must be between 32 and 1024")
    from plugins import Registry
    from retrieval.data import Dataset, DatasetError
    from retrieval.runs import DEFAULT_STREAMS, RunError, feature_spec

    if segmenter not in Registry().names("segmenter"):
        _fail(f"unknown --segmenter {segmenter!r}; known: {', '.join(Registry().names('segmenter'))}")
    try:
        ds = Dataset(directory)
        names = split or sorted(ds.splits)
        unknown = [s for s in names if s not in ds.splits]
        if unknown:
            _fail(f"unknown split(s) {', '.join(unknown)}; the dataset has {', '.join(sorted(ds.splits))}")
        world_ids = [w for s in names for w in ds.split(s)]
        chosen = tuple(x.strip() for x in streams.split(",") if x.strip()) if streams else DEFAULT_STREAMS
        spec = feature_spec(chosen, None, effnet_size, segmenter={"name": segmenter, "config": {}})
    except (DatasetError, RunError) as exc:
        _fail(str(exc))
    if not world_ids:
        _fail(f"{directory}: no worlds in split(s) {', '.join(names)}")
    from orchestrator.features_build import run

    folder = cache if cache is not None else directory / ".features-cache"
    typer.echo(f"features ({', '.join(chosen)}; segmenter {segmenter}) of {len(world_ids)} worlds into {folder}, "
               f"{workers} worker(s)")
    done = [0]

    def progress(summary: dict) -> None:
        done[0] += 1
        typer.echo(f"  [{done[0]}/{len(world_ids)}] {summary['world_id']}: {summary['images']} images, "
                   f"{summary['computed']} computed, {summary['seconds']:.1f} s")

    try:
        totals = run(directory, world_ids, spec.to_dict(), folder, workers, progress, address=ray_address)
    except ClusterError as exc:
        _fail(str(exc))
    typer.echo(f"{totals['images']} images ({totals['computed']} computed, {totals['cached']} cached) in "
               f"{totals['seconds']:.1f} s: {totals['computed_per_second']:.1f} computed images/s")


@dataset_app.command("check")
def check(directory: Annotated[Path, typer.Argument(metavar="DIR", help="dataset folder")],
          as_json: Annotated[bool, typer.Option("--json", help="print the figures as JSON")] = False,
          out: Annotated[Path | None, typer.Option("--out", help="also write the JSON here (atomically)")] = None,
          max_crops: Annotated[int, typer.Option("--max-crops-per-split",
                                                 help="crops per split and entity group, drawn at random")] = 2000,
          crop_size: Annotated[int, typer.Option("--crop-size", help="encoder input, pixels")] = 96,
          seed: Annotated[int, typer.Option("--seed", help="crop sampling and probe seed")] = 0,
          threads: Annotated[int, typer.Option("--threads", help="torch threads")] = 1) -> None:
    """Perceptual check: can a probe on crop features tell each attribute slot (category, colour, material,
    size) on unseen homes? Plus label-image pixels, instruction and vocabulary counts, the oracles."""
    if max_crops < 1:
        _fail("--max-crops-per-split must be >= 1")
    if crop_size < 32 or crop_size > 512:
        _fail("--crop-size must be between 32 and 512")
    if threads < 1:
        _fail("--threads must be >= 1")
    if out is not None and not out.parent.is_dir():
        _fail(f"--out {out}: folder {out.parent} does not exist")
    import json

    from plugins.files import atomic_write_json
    from worlds.check import CheckConfig, CheckError, run_check

    config = CheckConfig(max_crops_per_split=max_crops, crop_size=crop_size, seed=seed, threads=threads)
    from rich.console import Console

    # A transient status line on a terminal only: an error stays the one line on stderr.
    with Console(stderr=True).status("checking: reading the dataset") as status:
        try:
            result = run_check(directory, config, progress=lambda line: status.update(f"checking: {line}"))
        except CheckError as exc:
            status.stop()
            _fail(str(exc))
    if out is not None:
        try:
            atomic_write_json(out, result, indent=1)
        except OSError as exc:
            _fail(f"cannot write --out {out}: {exc.strerror}")
    if as_json:
        typer.echo(json.dumps(result))
        return
    _print_check(result)
    if out is not None:
        typer.echo(f"wrote {out}")


def _print_check(r: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    for key, title in (("attributes", "objects"), ("receptacle_attributes", "receptacles")):
        if not r.get(key):
            continue
        crops = r["crops"] if key == "attributes" else r.get("receptacle_crops", {})
        slots = r[key]
        groups = list(dict.fromkeys(g for s in slots.values() for g in s["by_features"] if g != "all"))
        table = Table(title=f"{title}: balanced accuracy on the test split "
                            f"({crops.get('train', 0)} train / {crops.get('test', 0)} test crops); "
                            "then each feature group alone")
        for col in ["slot", "all", "chance", "usable", *[g.replace("_", " ") for g in groups]]:
            table.add_column(col)
        for slot, s in slots.items():
            table.add_row(slot, f"{s['balanced_accuracy']:.3f}", f"{s['chance']:.3f}",
                          "yes" if s["usable"] else "no",
                          *[f"{s['by_features'][g]:.3f}" if g in s["by_features"] else "" for g in groups])
        console.print(table)
        for slot, s in slots.items():
            values = ", ".join(f"{v} {a:.2f}{'*' if a >= 0.9 else ''}" for v, a in s["values"].items())
            unseen = f" (not in train: {', '.join(s['unseen_in_train'])})" if s["unseen_in_train"] else ""
            console.print(f"  {title} {slot} per value (* usable): {values}{unseen}", markup=False,
                          highlight=False)
    lp = r["label_pixels"]
    ins = r["instructions"]
    lines = [f"label-image pixels: target median {lp['target']['median']}, p10 {lp['target']['p10']}; "
             f"receptacle median {lp['receptacle']['median']}, p10 {lp['receptacle']['p10']}",
             f"instructions: train {ins['train']}, val {ins['val']}, test {ins['test']}, "
             f"per world {ins['per_world_mean']}",
             f"vocabulary: {r['vocabulary']} words; mean instruction length {r['mean_length']} words"]
    recall = r["oracles"].get("recall", {})
    lines += [f"oracle R@{r['oracles'].get('k', 10)} {name}: {v if v is None else round(v, 3)}"
              for name, v in recall.items()]
    lines.append(f"checked in {r['seconds']} s")
    for line in lines:
        console.print(line, markup=False, highlight=False)
