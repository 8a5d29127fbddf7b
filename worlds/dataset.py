"""The dataset: many worlds, each generated, explored and given instructions, split by environment.

Layout (read by the retrieval library without importing worlds/; see worlds/README.md):

    DIR/manifest.json
    DIR/worlds/<world_id>/world.json, exploration.json, instructions.json, images/..., .complete

`build_world` is a pure function of (world seed, world id, config) apart from the per-process simulator it
reuses; it builds into a temp dir next to the final one, writes `.complete` last and renames the dir into
place, so an interrupted build never leaves a world that looks complete. A world dir without `.complete`,
or whose `.complete` records another config, is rebuilt. Rerunning with a larger --envs keeps the worlds
already built (ids depend on the index only) but draws the splits anew for the new size.

`build_dataset` runs the worlds through any runner (sequential here, Ray in orchestrator/dataset_build.py),
then writes the manifest (atomically) with splits, counts, the paper-style statistics and the oracle
recalls on the test split.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from plugins.files import atomic_write_json

SCHEMA = 1
KIND = "fetchcarry-dataset"
COMPLETE = ".complete"
SPLIT_FRACTIONS = {"train": 0.7, "val": 0.15, "test": 0.15}
CAMERA_SIZE = 320  # = worlds.env.CAMERA_SIZE (not imported: that module starts the simulator)
TRAIN_EXPLORE = {"headings": 6}  # default BuildConfig.train_explore (see there)
WORD = re.compile(r"[a-z]+")
JSON_FORMAT = {"indent": 1, "sort_keys": True}  # how the dataset's JSON files are laid out (as exploration.json)


@dataclass(frozen=True)
class BuildConfig:
    """What every world of a dataset shares (stored in the manifest)."""

    seed: int = 0
    explore: dict[str, Any] = field(default_factory=dict)
    generator: dict[str, Any] = field(default_factory=dict)
    instructions_per_world: int = 20
    camera_size: int = CAMERA_SIZE
    # Clause slots instructions may use (worlds.instructions: names, or slot -> allowed values); None: all.
    slots: Any = None
    # Explorer overrides for train-split worlds only (merged over `explore`): train galleries need no oracle
    # margin (the hardness check runs on test), so fewer sweep headings there keep a 700-world build
    # inside 90 minutes on 2 cores; close views stay, since they are the pictures a model learns objects from.
    train_explore: dict[str, Any] = field(default_factory=lambda: dict(TRAIN_EXPLORE))
    # Environments held out for val and test ({"val": 42, "test": 42}, the paper's scale); None: the
    # SPLIT_FRACTIONS, which at 700 worlds would leave fewer than 600 for training.
    split_envs: dict[str, int] | None = None
    # The explorer plugin that takes each world's pictures: `waypoints` plans its stops from the spec (the
    # reference); `frontier` reads no spec. Its config is `explore` (and `train_explore` on train worlds).
    explorer: str = "waypoints"

    def to_dict(self) -> dict[str, Any]:
        d = {"seed": self.seed, "explore": self.explore, "generator": self.generator,
             "instructions_per_world": self.instructions_per_world, "camera_size": self.camera_size,
             "train_explore": self.train_explore}
        if self.slots is not None:  # absent when unrestricted, so datasets built before the field still match
            d["slots"] = ({k: (list(v) if v is not None else None) for k, v in self.slots.items()}
                          if isinstance(self.slots, dict) else list(self.slots))
        if self.split_envs is not None:  # likewise absent by default
            d["split_envs"] = dict(self.split_envs)
        if self.explorer != "waypoints":  # likewise
            d["explorer"] = self.explorer
        return d

    def explore_for(self, split: str | None) -> dict[str, Any]:
        """The explorer config of a world in `split` (None: not part of a split, e.g. a single world)."""
        return {**self.explore, **self.train_explore} if split == "train" else dict(self.explore)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> BuildConfig:
        return cls(**{k: v for k, v in d.items() if k in cls.__dataclass_fields__})


class DatasetError(ValueError):
    """The output dir cannot hold this dataset (another dataset's manifest, bad arguments)."""


WORLDS_PER_SEED = 100_000


def world_seed(dataset_seed: int, index: int) -> int:
    return dataset_seed * WORLDS_PER_SEED + index


def world_ids(dataset_seed: int, n: int) -> list[str]:
    return [f"w{world_seed(dataset_seed, i):06d}" for i in range(n)]


def splits(ids: list[str], seed: int, counts: dict[str, int] | None = None) -> dict[str, list[str]]:
    """Split worlds (not images) into train/val/test: no environment in two splits. val and test get at
    least one world each once there are three; `counts` ({"val": n, "test": n}) fixes their sizes."""
    order = list(np.random.default_rng(seed).permutation(len(ids)))
    shuffled = [ids[i] for i in order]
    n = len(ids)
    n_test = max(1, round(n * SPLIT_FRACTIONS["test"])) if n >= 3 else (1 if n >= 1 else 0)
    n_val = max(1, round(n * SPLIT_FRACTIONS["val"])) if n >= 3 else 0
    if counts is not None:
        n_val, n_test = int(counts.get("val", n_val)), int(counts.get("test", n_test))
    test, val, train = shuffled[:n_test], shuffled[n_test:n_test + n_val], shuffled[n_test + n_val:]
    return {"train": sorted(train), "val": sorted(val), "test": sorted(test)}


_LOADERS: dict[int, object] = {}  # one simulator per process (per camera size), reused by every world


def process_loader(camera_size: int = CAMERA_SIZE):
    """This process's WorldLoader for `camera_size` (built on first use; tests and the CLI share it)."""
    if camera_size not in _LOADERS:
        from worlds.env import WorldLoader

        _LOADERS[camera_size] = WorldLoader({"camera_size": camera_size})
    return _LOADERS[camera_size]


def is_complete(world_dir: Path) -> bool:
    return (world_dir / COMPLETE).is_file()


def build_world(seed: int, world_id: str, out_dir: str | Path, config: dict[str, Any] | None = None) -> dict:
    """Generate, explore and instruct one world into `out_dir/worlds/<world_id>`; return its summary.

    `config` is a `BuildConfig.to_dict()`, optionally with `split` (the world's split: train worlds take
    `train_explore`). Skips the work (and returns the stored summary) when the world is already complete
    with the same config and exploration."""
    from plugins import Registry
    from worlds.explore import load_cached
    from worlds.generator import GeneratorParams, generate

    cfg = BuildConfig.from_dict(config or {})
    split = (config or {}).get("split")
    explore = cfg.explore_for(split)
    root = Path(out_dir) / "worlds"
    final = root / world_id
    if is_complete(final):
        done = json.loads((final / COMPLETE).read_text())
        if done.get("config") == cfg.to_dict() and done.get("explore") == explore:
            return {**done, "split": split}
        # Built with other settings (e.g. an older tuning): rebuilt below, replaced atomically.
    start = time.perf_counter()
    root.mkdir(parents=True, exist_ok=True)
    tmp = root / f".tmp-{world_id}-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        spec = generate(seed, world_id, GeneratorParams.from_dict(cfg.generator))
        (tmp / "world.json").write_text(spec.to_json())
        loader = process_loader(cfg.camera_size)
        t0 = time.perf_counter()
        world = loader.load_spec(spec)
        t_load = time.perf_counter() - t0
        t0 = time.perf_counter()
        exploration = Registry().create("explorer", cfg.explorer, explore).explore(world, str(tmp))
        t_explore = time.perf_counter() - t0
        exploration = load_cached(tmp) or exploration
        instructions, fields = instruct(spec, exploration, seed, cfg)
        atomic_write_json(tmp / "instructions.json", instructions, **JSON_FORMAT)
        summary = {
            "world_id": world_id, "seed": seed, "images": len(exploration.images), **fields,
            "disk_bytes": sum(p.stat().st_size for p in tmp.rglob("*") if p.is_file()),
            "seconds": {"load": round(t_load, 3), "explore": round(t_explore, 3),
                        "total": round(time.perf_counter() - start, 3)},
            "config": cfg.to_dict(), "explore": explore,
        }
        atomic_write_json(tmp / COMPLETE, summary, **JSON_FORMAT)
        if final.exists():  # an incomplete leftover of an interrupted build
            shutil.rmtree(final)
        os.replace(tmp, final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {**summary, "split": split}


def instruct(spec, exploration, seed: int, cfg: BuildConfig) -> tuple[dict, dict]:
    """A world's instructions.json document and the summary fields that depend on it."""
    from worlds.instructions import make_instructions
    from worlds.oracles import world_oracle_recalls

    instructions = make_instructions(spec, exploration, seed, cfg.instructions_per_world, slots=cfg.slots)
    texts = [i["instruction"] for i in instructions["instructions"]]
    words = [WORD.findall(t.lower()) for t in texts]
    return instructions, {
        "instructions": len(texts), "words": sum(len(w) for w in words),
        "vocabulary": sorted({x for w in words for x in w}),
        "shapes": sorted({i["shape"] for i in instructions["instructions"]}),
        "requested": cfg.instructions_per_world, "short": instructions["stats"]["short"],
        "oracles": world_oracle_recalls(spec, exploration, instructions["instructions"], seed),
        "label_pixels": label_pixels(exploration, instructions["instructions"]),
    }


def reinstruct_world(world_dir: Path, cfg: BuildConfig) -> dict:
    """Rewrite one complete world's instructions under `cfg` (its slots); images and exploration stay.

    instructions.json is replaced first and the .complete summary (which names the config) last, so a
    killed run redoes this world and a finished one is skipped."""
    from worlds.explore import load_cached
    from worlds.spec import WorldSpec

    done = json.loads((world_dir / COMPLETE).read_text())
    if done.get("config") == cfg.to_dict():
        return done
    spec = WorldSpec.from_json((world_dir / "world.json").read_text())
    exploration = load_cached(world_dir)
    if exploration is None:
        raise DatasetError(f"{world_dir}: no readable exploration.json")
    instructions, fields = instruct(spec, exploration, int(done["seed"]), cfg)
    atomic_write_json(world_dir / "instructions.json", instructions, **JSON_FORMAT)
    summary = {**done, **fields, "config": cfg.to_dict()}
    atomic_write_json(world_dir / COMPLETE, summary, **JSON_FORMAT)
    return summary


def reinstruct_dataset(out_dir: str | Path, slots, progress: Callable[[dict], None] | None = None) -> dict:
    """Every world of a built dataset instructed again with referring expressions limited to `slots`
    (e.g. `worlds.check.usable_slots` of a check of this very dataset), then its manifest rewritten.

    Why: which attributes a camera can see is measured on the built images (`dataset check`), so the
    restriction can only be right after the build; re-rendering 700 homes for it would take an hour, while
    instructions take a fraction of a second per world. Images, depth, explorations and feature caches
    (keyed by image files) stay valid; the splits stay the same."""
    out = Path(out_dir)
    try:
        manifest = load_manifest(out)
    except (OSError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{out} is not a built dataset (manifest.json: {exc})") from None
    if manifest.get("kind") != KIND:
        raise DatasetError(f"{out}/manifest.json is not a fetchcarry dataset manifest")
    config = dataclasses.replace(BuildConfig.from_dict(manifest["config"]), slots=slots)
    ids = world_ids(config.seed, int(manifest["stats"]["environments"]))
    missing = [w for w in ids if not is_complete(out / "worlds" / w)]
    if missing:
        raise DatasetError(f"{len(missing)} world(s) are not built (first: {missing[0]}); finish `dataset build`")
    summaries = {}
    for wid in ids:
        summaries[wid] = reinstruct_world(out / "worlds" / wid, config)
        if progress:
            progress(summaries[wid])
    manifest = make_manifest(config, ids, summaries)
    atomic_write_json(out / "manifest.json", manifest, **JSON_FORMAT)
    return manifest


def label_pixels(exploration, instructions: list[dict]) -> dict[str, list[int]]:
    """Per instruction, the visible pixels of the target in its `target_label_image` and of the receptacle
    in its `receptacle_label_image` (how large the labelled best views show them)."""
    by_id = exploration.by_id()
    out: dict[str, list[int]] = {"target": [], "receptacle": []}
    for ins in instructions:
        for mode, entity in (("target", ins["target_id"]), ("receptacle", ins["receptacle_id"])):
            image = ins[f"{mode}_label_image"]
            out[mode].append(int(by_id[image].visible.get(entity, 0)) if image in by_id else 0)
    return out


def pixel_stats(values: list[int]) -> dict[str, float | int]:
    """Median and 10th percentile (numpy's linear interpolation) of pixel counts; zeros when empty."""
    if not values:
        return {"n": 0, "median": 0.0, "p10": 0.0}
    a = np.asarray(values, float)
    return {"n": len(values), "median": round(float(np.median(a)), 1),
            "p10": round(float(np.percentile(a, 10)), 1)}


Runner = Callable[[list[tuple[int, str, str, dict]]], Iterator[dict]]


def sequential_runner(jobs: list[tuple[int, str, str, dict]]) -> Iterator[dict]:
    """Run `build_world` for each job in this process (the `--workers 0` path and tests)."""
    for job in jobs:
        yield build_world(*job)


def check_target(n: int, out_dir: str | Path, config: BuildConfig) -> None:
    """Raise `DatasetError` when `n` worlds with `config` cannot go to `out_dir` (checked before any work)."""
    if n < 1:
        raise DatasetError("need at least one environment (--envs >= 1)")
    if n > WORLDS_PER_SEED:
        raise DatasetError(f"at most {WORLDS_PER_SEED} environments per dataset seed")
    if config.split_envs is not None:
        held = {k: int(v) for k, v in config.split_envs.items()}
        if set(held) - {"val", "test"} or any(v < 1 for v in held.values()):
            raise DatasetError(f"split sizes must name val and/or test, each >= 1 (got {config.split_envs})")
        if sum(held.values()) >= n:
            raise DatasetError(f"--val-envs + --test-envs ({sum(held.values())}) must leave training "
                               f"environments out of --envs {n}")
    manifest_path = Path(out_dir) / "manifest.json"
    if manifest_path.is_file():
        try:
            old = json.loads(manifest_path.read_text())
        except json.JSONDecodeError:
            old = {}
        if old.get("kind") != KIND or old.get("config") != config.to_dict():
            raise DatasetError(f"{out_dir} holds another dataset (built with seed {old.get('seed')!r} or "
                               "other settings); choose another --out")


def build_dataset(n: int, out_dir: str | Path, config: BuildConfig, runner: Runner = sequential_runner,
                  progress: Callable[[dict], None] | None = None) -> dict:
    """Build `n` worlds (skipping complete ones) and write the manifest; return it."""
    check_target(n, out_dir, config)
    out = Path(out_dir)
    manifest_path = out / "manifest.json"
    out.mkdir(parents=True, exist_ok=True)
    ids = world_ids(config.seed, n)
    split_of = {w: name for name, members in splits(ids, config.seed, config.split_envs).items()
                for w in members}
    jobs = [(world_seed(config.seed, i), wid, str(out), {**config.to_dict(), "split": split_of[wid]})
            for i, wid in enumerate(ids)]
    summaries: dict[str, dict] = {}
    for summary in runner(jobs):
        summaries[summary["world_id"]] = summary
        if progress:
            progress(summary)
    manifest = make_manifest(config, ids, summaries)
    atomic_write_json(manifest_path, manifest, **JSON_FORMAT)
    return manifest


def make_manifest(config: BuildConfig, ids: list[str], summaries: dict[str, dict]) -> dict:
    from worlds.oracles import macro

    split = splits(ids, config.seed, config.split_envs)
    counts = {}
    for name, members in split.items():
        counts[name] = {"environments": len(members),
                        "images": sum(summaries[w]["images"] for w in members),
                        "instructions": sum(summaries[w]["instructions"] for w in members)}
    total_words = sum(s["words"] for s in summaries.values())
    n_instr = sum(s["instructions"] for s in summaries.values())
    vocab = {w for s in summaries.values() for w in s["vocabulary"]}
    from worlds.instructions import SHAPES

    per_world = [s["instructions"] for s in summaries.values()]
    stats = {"environments": len(ids), "images": sum(s["images"] for s in summaries.values()),
             "instructions": n_instr, "vocabulary": len(vocab), "total_words": total_words,
             "mean_instruction_length": round(total_words / n_instr, 2) if n_instr else 0.0,
             "sentence_shapes_used": len({x for s in summaries.values() for x in s.get("shapes", [])}),
             "sentence_shapes": len(SHAPES),
             "instructions_per_world": {"requested": config.instructions_per_world,
                                        "min": min(per_world, default=0), "max": max(per_world, default=0),
                                        "mean": round(n_instr / len(per_world), 2) if per_world else 0.0},
             # worlds with fewer visible, referable (target, receptacle) pairs than requested
             "worlds_short": sum(1 for s in summaries.values() if s.get("short")),
             "label_pixels": {mode: pixel_stats([v for s in summaries.values()
                                                 for v in s.get("label_pixels", {}).get(mode, [])])
                              for mode in ("target", "receptacle")}}
    test = [summaries[w]["oracles"] for w in split["test"]]
    oracles = {"k": 10, "split": "test", "recall": macro(test),
               "tie_break": "permutation from default_rng(sha256('<world seed>:<oracle>:<instruction id>'))",
               "threshold": 0.5}
    return {"schema": SCHEMA, "kind": KIND, "seed": config.seed, "config": config.to_dict(), "splits": split,
            "counts": counts, "stats": stats, "oracles": oracles}


def load_manifest(out_dir: str | Path) -> dict:
    return json.loads((Path(out_dir) / "manifest.json").read_text())


def iter_complete(out_dir: str | Path) -> Iterable[Path]:
    root = Path(out_dir) / "worlds"
    return sorted(p for p in root.iterdir() if p.is_dir() and is_complete(p)) if root.is_dir() else []
