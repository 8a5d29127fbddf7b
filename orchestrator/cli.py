"""The `fetchcarry` command: a thin face over the orchestrator. Parse, call, print.

Errors a user can cause (bad spec, unknown plugin, unreachable Redis, unknown batch) are caught here and
printed as one line with exit code 2; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import sys
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from orchestrator.batch import (
    check_choices,
    check_entities,
    check_ground_truth,
    create_batch,
    episodes_from_spec,
    plugin_choices,
    read_dataset_episodes,
    read_spec_file,
)
from orchestrator.cli_retrieval import eval_app, train_app
from orchestrator.cli_worlds import dataset_app, worlds_app
from orchestrator.cluster import ClusterError
from orchestrator.episode import SpecError
from orchestrator.report import summarize
from orchestrator.runner import DEFAULT_TIMEOUTS, RunConfig
from orchestrator.session import RunDirError, open_store, run_dir
from orchestrator.store import Store, StoreError
from plugins import PluginError, Registry
from worlds.fetch import FLAT_MAX, MAX_OPENING

app = typer.Typer(help="Open-vocabulary fetch-and-carry: batch runs, reports, plugins.", no_args_is_help=True,
                  pretty_exceptions_enable=False)
plugins_app = typer.Typer(help="Installed plugins.", no_args_is_help=True)
app.add_typer(plugins_app, name="plugins")
app.add_typer(worlds_app, name="worlds")
app.add_typer(dataset_app, name="dataset")
app.add_typer(train_app, name="train")
app.add_typer(eval_app, name="eval")
console = Console()
err_console = Console(stderr=True)


class UserError(Exception):
    """A mistake in what the user asked for, reported as one line."""


USER_ERRORS = (UserError, SpecError, PluginError, StoreError, ClusterError, RunDirError)


def user_errors(fn):
    """Print user mistakes as `error: ...` and exit 2, without a traceback."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except USER_ERRORS as exc:
            err_console.print(f"error: {exc}", markup=False, highlight=False, soft_wrap=True)
            raise typer.Exit(2) from None

    return wrapper


RunDir = Annotated[str | None, typer.Option("--run-dir", help="Where runs, caches and the embedded Redis live "
                                            "(default ./runs or FETCHCARRY_RUN_DIR).")]
RedisUrl = Annotated[str | None, typer.Option("--redis-url", envvar="FETCHCARRY_REDIS_URL",
                                              help="Use this Redis (redis:// or rediss://) instead of the "
                                                   "embedded one.")]
RayAddress = Annotated[str | None, typer.Option("--ray-address", help="Join this Ray cluster instead of "
                                                "starting a local one.")]
Workers = Annotated[int, typer.Option("--workers", help="Episodes in flight (one world host each).")]
AsJson = Annotated[bool, typer.Option("--json", help="Print JSON for machines.")]


def _positive(name: str, value: int | None) -> None:
    if value is not None and value <= 0:
        raise UserError(f"{name} must be a positive integer, got {value}")


def _timeouts(pairs: list[str] | None) -> dict[str, float]:
    timeouts = dict(DEFAULT_TIMEOUTS)
    for pair in pairs or []:
        phase, _, seconds = pair.partition("=")
        if phase not in timeouts:
            raise UserError(f"--phase-timeout: unknown phase {phase!r}; phases: {', '.join(timeouts)}")
        try:
            timeouts[phase] = float(seconds)
        except ValueError:
            raise UserError(f"--phase-timeout {pair!r}: expected PHASE=SECONDS") from None
        if not timeouts[phase] > 0:
            raise UserError(f"--phase-timeout {pair!r}: seconds must be positive")
    return timeouts


def _plugin_configs(pairs: list[str] | None) -> dict[str, dict[str, Any]]:
    from plugins.roles import ROLES

    out: dict[str, dict[str, Any]] = {}
    for pair in pairs or []:
        key, sep, raw = pair.partition("=")
        role, dot, name = key.partition(".")
        if not sep or not dot or not name:
            raise UserError(f"--config {pair!r}: expected ROLE.KEY=VALUE")
        if role not in ROLES:
            raise UserError(f"--config {pair!r}: unknown role {role!r}; roles: {', '.join(ROLES)}")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        out.setdefault(role, {})[name] = value
    return out


def _check_batch(store: Store, batch_id: str) -> dict[str, Any]:
    try:
        return store.batch_meta(batch_id)
    except KeyError:
        known = store.batch_ids()[-5:]
        raise UserError(f"unknown batch {batch_id!r}" + (f"; recent: {', '.join(known)}" if known else "")) \
            from None


def _execute(store: Store, batch_id: str, run_path: Path, workers: int, ray_address: str | None,
             timeouts: dict[str, float], quiet: bool) -> dict[str, int]:
    from orchestrator.cluster import ray_session
    from orchestrator.runner import BatchRunner

    total = len(store.episode_ids(batch_id))
    cfg = RunConfig(work_dir=str(run_path / "work"), workers=workers, timeouts=timeouts)
    with ray_session(address=ray_address), Progress(
            TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
            TextColumn("{task.fields[counts]}"), TimeElapsedColumn(), console=err_console,
            disable=quiet) as progress:
        initial = store.counts(batch_id)
        task = progress.add_task(batch_id, total=total, completed=sum(initial.values()),
                                 counts=_counts_text(initial))

        def on_finish(episode_id: str, outcome: str) -> None:
            counts = store.counts(batch_id)
            progress.update(task, completed=sum(counts.values()), counts=_counts_text(counts))

        return BatchRunner(store, batch_id, cfg, on_finish).run()


def _counts_text(counts: dict[str, int]) -> str:
    return f"done {counts.get('done', 0)}  failed {counts.get('failed', 0)}"


@app.command()
@user_errors
def run(
    spec_file: Annotated[Path | None, typer.Argument(help="Batch spec (JSON): episodes, plugins, k.")] = None,
    dataset: Annotated[Path | None, typer.Option("--dataset", help="Run a dataset's instructions instead "
                                                 "of a spec file.")] = None,
    split: Annotated[str, typer.Option("--split", help="Dataset split to run.")] = "test",
    limit: Annotated[int | None, typer.Option("--limit", help="At most this many episodes.")] = None,
    all_targets: Annotated[bool, typer.Option(
        "--all-targets", help="With --dataset: also run instructions whose target no grasp of Fetch's "
                              "gripper fits (wider than it opens, no rim to pinch, too thick to pinch by "
                              "its edge; skipped by default, and counted).")] = False,
    instruction: Annotated[str | None, typer.Option(
        "--instruction", help="Run this one instruction in --world-id (no SPEC_FILE; with --dataset, a world of "
                              "the dataset): no target or receptacle ids, so unscored; the report says what "
                              "the robot moved. Needs a selector that reads no ground truth (not oracle).")] = None,
    world_id: Annotated[str | None, typer.Option("--world-id", help="The world of --instruction.")] = None,
    workers: Workers = 1,
    k: Annotated[int | None, typer.Option("--k", help="Top-K shown to the selector.")] = None,
    world: Annotated[str | None, typer.Option("--world", help="The world plugin (its id is --world-id).")] = None,
    explorer: Annotated[str | None, typer.Option("--explorer")] = None,
    mapper: Annotated[str | None, typer.Option("--mapper", help="The robot's map: rgbd (from the exploration's "
                                                               "RGB-D) or oracle-spec (the world's spec).")] = None,
    retriever: Annotated[str | None, typer.Option("--retriever")] = None,
    selector: Annotated[str | None, typer.Option("--selector")] = None,
    navigator: Annotated[str | None, typer.Option("--navigator")] = None,
    grasper: Annotated[str | None, typer.Option("--grasper", "--grasp")] = None,
    placer: Annotated[str | None, typer.Option("--placer")] = None,
    phase_timeout: Annotated[list[str] | None, typer.Option("--phase-timeout", help="PHASE=SECONDS")] = None,
    plugin_config: Annotated[list[str] | None, typer.Option(
        "--config", help="ROLE.KEY=VALUE for a chosen plugin's config (VALUE read as JSON, else text), "
                         "e.g. retriever.checkpoint=runs/model")] = None,
    record: Annotated[int, typer.Option("--record", help="Record a video of the first N episodes.")] = 0,
    run_dir_opt: RunDir = None,
    redis_url: RedisUrl = None,
    ray_address: RayAddress = None,
    as_json: AsJson = False,
) -> None:
    """Create a batch from SPEC_FILE (or --dataset DIR, or one --instruction in --world-id) and run it; prints
    the batch id."""
    _positive("--workers", workers)
    _positive("--k", k)
    _positive("--limit", limit)
    timeouts = _timeouts(phase_timeout)
    if (instruction is None) != (world_id is None):
        raise UserError("--instruction and --world-id go together: one instruction in one world")
    if instruction is not None:
        if spec_file is not None:
            raise UserError("give either a SPEC_FILE or --instruction, not both")
        if dataset is not None:
            _check_dataset_world(dataset, world_id)
        data = {"episodes": [{"world_id": world_id, "instruction": instruction}]}
    elif (spec_file is None) == (dataset is None):
        raise UserError("give either a SPEC_FILE or --dataset DIR (or --instruction TEXT --world-id W)")
    elif spec_file:
        data = read_spec_file(spec_file)
    else:
        data = read_dataset_episodes(dataset, split, limit, None if all_targets else MAX_OPENING)
        if data["skipped"] and not as_json:
            err_console.print(f"skipped {data['skipped']} instructions whose target no grasp fits (wider than the "
                              f"gripper's {MAX_OPENING * 100:.1f} cm opening, no rim, thicker than "
                              f"{FLAT_MAX * 100:.0f} cm; --all-targets runs them)")
    roles = {"world": world, "explorer": explorer, "mapper": mapper, "retriever": retriever, "selector": selector,
             "navigator": navigator, "grasper": grasper, "placer": placer}
    _, batch_id, counts = _run_batch(data, dataset, spec_file, roles, plugin_config, k, record, workers, timeouts,
                                     run_dir_opt, redis_url, ray_address, as_json)
    if as_json:
        print(json.dumps({"batch_id": batch_id, "counts": counts}))
    else:
        print(batch_id)


def _check_dataset_world(dataset: Path, world_id: str) -> None:
    """A world of the dataset, or a UserError naming some that are (else `w<seed>` would be generated and
    its exploration be missing from the dataset only once the episode runs)."""
    if not (dataset / "manifest.json").is_file():
        raise UserError(f"{dataset} is not a dataset: no manifest.json")
    worlds = dataset / "worlds"
    if "/" in world_id or world_id in ("", ".", "..") or not (worlds / world_id / "world.json").is_file():
        known = sorted(p.name for p in worlds.iterdir() if (p / "world.json").is_file()) if worlds.is_dir() else []
        some = ", ".join(known[:8]) + (", ..." if len(known) > 8 else "") if known else "none"
        raise UserError(f"unknown world {world_id!r} in dataset {dataset} (its worlds: {some})")


def _run_batch(data: dict[str, Any], dataset: Path | None, spec_file: Path | None, roles: dict[str, str | None],
               plugin_config: list[str] | None, k: int | None, record: int, workers: int,
               timeouts: dict[str, float], run_dir_opt: Path | None, redis_url: str | None,
               ray_address: str | None, quiet: bool) -> tuple[Path, str, dict[str, int]]:
    """Create a batch from a spec dict and run it to the end: (run dir, batch id, outcome counts)."""
    # A dataset's worlds and explorations are loaded from the dataset itself (no re-rendering).
    configs = {"world": {"dataset": str(dataset.resolve())}, "explorer": {"dataset": str(dataset.resolve())}} \
        if dataset else {}
    for role, values in _plugin_configs(plugin_config).items():
        configs[role] = {**configs.get(role, {}), **values}
    choices = plugin_choices(data.get("plugins") or {}, roles, configs)
    specs = episodes_from_spec(data, choices, k)
    if record < 0:
        raise UserError(f"--record must be >= 0, got {record}")
    specs = [dataclasses.replace(s, record=True) if i < record else s for i, s in enumerate(specs)]
    registry = Registry()
    check_choices(registry, choices)
    check_entities(registry, specs)
    check_ground_truth(registry, specs)
    path = run_dir(run_dir_opt)
    with open_store(path, redis_url) as store:
        batch_id = create_batch(store, registry, specs, {"spec_file": str(spec_file or ""),
                                                         "dataset": str(dataset or ""), "workers": workers})
        if not quiet:
            err_console.print(f"batch {batch_id}: {len(specs)} episodes")
        counts = _execute(store, batch_id, path, workers, ray_address, timeouts, quiet=quiet)
    return path, batch_id, counts


@app.command()
@user_errors
def resume(batch_id: str, workers: Workers = 1,
           phase_timeout: Annotated[list[str] | None, typer.Option("--phase-timeout")] = None,
           run_dir_opt: RunDir = None, redis_url: RedisUrl = None, ray_address: RayAddress = None,
           as_json: AsJson = False) -> None:
    """Finish a batch: episodes already done are not rerun."""
    _positive("--workers", workers)
    timeouts = _timeouts(phase_timeout)
    path = run_dir(run_dir_opt)
    with open_store(path, redis_url) as store:
        _check_batch(store, batch_id)
        counts = _execute(store, batch_id, path, workers, ray_address, timeouts, quiet=as_json)
        _print_outcome(store, batch_id, counts, as_json)


def _print_outcome(store: Store, batch_id: str, counts: dict[str, int], as_json: bool) -> None:
    if as_json:
        print(json.dumps({"batch_id": batch_id, "counts": counts}))
    else:
        print(batch_id)


@app.command()
@user_errors
def status(batch_id: str, run_dir_opt: RunDir = None, redis_url: RedisUrl = None, as_json: AsJson = False):
    """Where each episode of a batch stands."""
    with open_store(run_dir(run_dir_opt), redis_url) as store:
        meta = _check_batch(store, batch_id)
        phases = store.phases(batch_id)
        by_phase: dict[str, int] = {}
        for phase in phases.values():
            by_phase[phase] = by_phase.get(phase, 0) + 1
        if as_json:
            print(json.dumps({"batch_id": batch_id, "episodes": len(phases), "phases": by_phase,
                              "created": meta.get("created")}))
            return
        table = Table(title=f"batch {batch_id}")
        table.add_column("phase")
        table.add_column("episodes", justify="right")
        for phase, n in sorted(by_phase.items()):
            table.add_row(phase, str(n))
        console.print(table)


def _fmt(value: Any) -> str:
    if value is None:
        return "–"
    return f"{value:.1%}" if isinstance(value, float) else str(value)


@app.command()
@user_errors
def report(batch_id: str, run_dir_opt: RunDir = None, redis_url: RedisUrl = None, as_json: AsJson = False,
           png: Annotated[Path | None, typer.Option("--png", help="Bar chart path (default "
                                                   "RUN_DIR/reports/BATCH.png).")] = None):
    """Per-phase success and timing of a batch, and its bar chart as a PNG."""
    from orchestrator.report_chart import write_chart

    path = run_dir(run_dir_opt)
    with open_store(path, redis_url) as store:
        meta = _check_batch(store, batch_id)
        summary = summarize(store.results(batch_id), meta["episodes"])
    chart = write_chart(summary, f"batch {batch_id}: {summary['finished']}/{summary['episodes']} episodes",
                        png or path / "reports" / f"{batch_id}.png")
    summary["provenance"] = meta.get("provenance", {})
    summary["chart"] = str(chart)
    if as_json:
        print(json.dumps({"batch_id": batch_id, **summary}))
        return
    table = Table(title=f"batch {batch_id}: {summary['finished']}/{summary['episodes']} finished")
    table.add_column("measure")
    table.add_column("value", justify="right")
    rows = [("target found in top-K", summary["target_in_topk"]),
            ("receptacle found in top-K", summary["receptacle_in_topk"]),
            (f"grasp success (of {summary['grasp_attempts']} attempts)", summary["grasp_success"]),
            (f"place success (of {summary['place_attempts']} attempts)", summary["place_success"]),
            ("overall success (of episodes)", summary["success_rate"])]
    for label, value in rows:
        table.add_row(label, _fmt(value))
    for label, key in (("grasps after a wrong target image", "grasps_after_wrong_target"),
                       ("placements after a wrong receptacle image", "places_after_wrong_receptacle"),
                       ("unscored episodes (no ids)", "unscored")):
        if summary[key]:
            table.add_row(label, str(summary[key]))
    for label, key, unit in (("mean rank chosen, target", "mean_target_rank_chosen", ""),
                             ("mean rank chosen, receptacle", "mean_receptacle_rank_chosen", ""),
                             ("mean time a person took", "mean_person_s", " s")):
        if summary[key] is not None:
            table.add_row(label, f"{summary[key]:.2f}{unit}")
    for phase, seconds in summary["mean_wall_s"].items():
        table.add_row(f"mean time {phase}", "–" if seconds is None else f"{seconds:.2f} s")
    console.print(table)
    for node_id, node in summary["nodes"].items():
        label = node["name"] or node["ip"] or "?"
        console.print(f"  node {label} {node_id[:12]}: {node['episodes']} episodes, {node['done']} done",
                      markup=False, highlight=False)
    for reason, n in summary["failures"].items():
        console.print(f"  failed ×{n}: {reason}", markup=False, highlight=False)
    for episode_id, account in summary["outcomes"].items():
        console.print(f"  unscored {episode_id}: {account}", markup=False, highlight=False)
    console.print(f"chart: {chart}", markup=False, highlight=False)


@eval_app.command("episodes")
@user_errors
def eval_episodes(
    dataset: Annotated[Path, typer.Option("--dataset", help="dataset folder (from `fetchcarry dataset build`)")],
    protocol: Annotated[str, typer.Option("--protocol", help="paper: setups x repeated episodes, top-K 10, "
                                          "conditional attempts (orchestrator/protocol.py)")] = "paper",
    split: Annotated[str, typer.Option("--split", help="dataset split the setups come from")] = "test",
    setups: Annotated[int, typer.Option("--setups", help="(world, target, receptacle) setups")] = 20,
    repeats: Annotated[int, typer.Option("--repeats", help="episodes per setup: the instruction and its "
                                         "rewordings")] = 5,
    seed: Annotated[int, typer.Option("--seed", help="which setups and rewordings")] = 0,
    all_targets: Annotated[bool, typer.Option(
        "--all-targets", help="also draw setups whose target no grasp of Fetch's gripper fits")] = False,
    workers: Workers = 1,
    mapper: Annotated[str | None, typer.Option("--mapper", help="rgbd or oracle-spec, as in run")] = None,
    retriever: Annotated[str | None, typer.Option("--retriever")] = None,
    selector: Annotated[str | None, typer.Option("--selector")] = None,
    navigator: Annotated[str | None, typer.Option("--navigator")] = None,
    grasper: Annotated[str | None, typer.Option("--grasper", "--grasp")] = None,
    placer: Annotated[str | None, typer.Option("--placer")] = None,
    plugin_config: Annotated[list[str] | None, typer.Option("--config", help="ROLE.KEY=VALUE, as in run")] = None,
    phase_timeout: Annotated[list[str] | None, typer.Option("--phase-timeout", help="PHASE=SECONDS")] = None,
    png: Annotated[Path | None, typer.Option("--png", help="bar chart (default RUN_DIR/reports/BATCH.png)")] = None,
    run_dir_opt: RunDir = None,
    redis_url: RedisUrl = None,
    ray_address: RayAddress = None,
    as_json: AsJson = False,
) -> None:
    """The paper's episode protocol on a dataset: per-phase success (target and receptacle in the top-K,
    grasp over attempts, place over attempts, overall SR) as a table, JSON and a PNG chart."""
    from orchestrator.protocol import PROTOCOLS, paper_batch, paper_rows
    from orchestrator.report_chart import write_chart

    if protocol not in PROTOCOLS:
        raise UserError(f"unknown --protocol {protocol!r} (known: {', '.join(PROTOCOLS)})")
    _positive("--workers", workers)
    _positive("--setups", setups)
    _positive("--repeats", repeats)
    timeouts = _timeouts(phase_timeout)
    data = paper_batch(dataset, split, setups, repeats, seed, None if all_targets else MAX_OPENING)
    roles = {"world": None, "explorer": None, "mapper": mapper, "retriever": retriever, "selector": selector,
             "navigator": navigator, "grasper": grasper, "placer": placer}
    path, batch_id, _ = _run_batch(data, dataset, None, roles, plugin_config, None, 0, workers, timeouts,
                                   run_dir_opt, redis_url, ray_address, as_json)
    with open_store(path, redis_url) as store:
        summary = summarize(store.results(batch_id), store.batch_meta(batch_id)["episodes"])
    title = f"{protocol} protocol, {data['setups']} setups x {repeats}: batch {batch_id}"
    chart = write_chart(summary, title, png or path / "reports" / f"{batch_id}.png")
    result = {"batch_id": batch_id, "protocol": protocol, "setups": data["setups"], "repeats": repeats,
              "skipped_instructions": data["skipped"], "columns": {name: rate for name, rate, _ in paper_rows(summary)},
              "success_given_right_selections": summary["success_given_selection"], "chart": str(chart),
              "summary": summary}
    if as_json:
        print(json.dumps(result))
        return
    table = Table(title=title)
    for name, _, over in paper_rows(summary):
        table.add_column(f"{name}\n({over})", justify="right")
    table.add_row(*(_fmt(rate) for _, rate, _ in paper_rows(summary)))
    console.print(table)
    given = summary["success_given_selection"]
    console.print(f"overall SR of the {summary['right_selections']} episodes whose selections were right: "
                  f"{_fmt(given)}", markup=False, highlight=False)
    for reason, n in summary["failures"].items():
        console.print(f"  failed ×{n}: {reason}", markup=False, highlight=False)
    console.print(f"chart: {chart}", markup=False, highlight=False)


@app.command()
@user_errors
def batches(run_dir_opt: RunDir = None, redis_url: RedisUrl = None, as_json: AsJson = False) -> None:
    """Batches in the store, oldest first."""
    with open_store(run_dir(run_dir_opt), redis_url) as store:
        rows = [{"batch_id": b, **store.counts(b), "episodes": store.batch_meta(b)["episodes"]}
                for b in store.batch_ids()]
    if as_json:
        print(json.dumps(rows))
        return
    for row in rows:
        print(f"{row['batch_id']}  episodes {row['episodes']}  done {row.get('done', 0)}  "
              f"failed {row.get('failed', 0)}")


@app.command()
@user_errors
def answer(batch_id: str, run_dir_opt: RunDir = None, redis_url: RedisUrl = None) -> None:
    """Answer the `terminal` selector's questions for BATCH at this terminal."""
    from orchestrator.terminal_ui import answer_loop

    path = run_dir(run_dir_opt)
    with open_store(path, redis_url) as store:
        _check_batch(store, batch_id)
        answer_loop(store, batch_id, path / "selection", sys.stdin, sys.stdout)


@app.command()
@user_errors
def serve(batch_id: str,
          host: Annotated[str, typer.Option(help="Address to bind (loopback by default).")] = "127.0.0.1",
          port: Annotated[int, typer.Option(help="Port to listen on.")] = 8765,
          run_dir_opt: RunDir = None, redis_url: RedisUrl = None) -> None:
    """Serve the web page where a person answers the `web` selector for BATCH."""
    import uvicorn

    from orchestrator.asks import Asks
    from orchestrator.web import create_app, serve_url

    if not 0 < port < 65536:
        raise UserError(f"--port must be 1-65535, got {port}")
    with open_store(run_dir(run_dir_opt), redis_url) as store:
        _check_batch(store, batch_id)
        err_console.print(f"open {serve_url(host, port, batch_id, Asks(store).token(batch_id))}", markup=False)
        try:
            uvicorn.run(create_app(store, batch_id), host=host, port=port, log_level="warning")
        except OSError as exc:
            raise UserError(f"cannot listen on {host}:{port}: {exc}") from None


@plugins_app.command("list")
@user_errors
def plugins_list(as_json: AsJson = False) -> None:
    """Every plugin implementation by role: name, version, where it comes from."""
    entries = [e.describe() for e in Registry().entries()]
    if as_json:
        print(json.dumps(entries))
        return
    table = Table()
    for column in ("role", "name", "version", "source"):
        table.add_column(column)
    for e in entries:
        table.add_row(e["role"], e["name"], e["version"], e["source"])
    console.print(table)


if __name__ == "__main__":
    app()
