"""A training run, from a dataset directory to a checkpoint directory, and the checkpoints a run leaves.

Why a module apart from `train`: `train` is the loop over tensors; a run also chooses the frozen encoders
from stream names, builds the splits through the feature cache, and writes its directory atomically (it
trains into a temp dir beside `out` and renames it into place, so a crashed run never leaves a directory
that looks like a checkpoint). The CLI (`fetchcarry train relaxformer`) parses options into a `RunConfig`
and calls `train_run`; a notebook can do the same.

Streams are the model's image streams: `clip` (a CLIP-like image tower; needs weights from
`fetchcarry train clip` since no pretrained CLIP exists offline), `effnet` (EfficientNet-Lite0 global
vector), `effnet_tokens` (its pooled map; needs `effnet`), `sog` (the segmentation-overlay vector, a
second backbone pass), `regions` (one token per segment, see `retrieval.encoders.regions`; with it the
effnet vector and a 3×3 map come from the same single pass), `captions` (one caption token per segment
from a `captioner` plugin such as `vlm-captions`, embedded by MiniLM; not a default: it needs an endpoint,
see `retrieval.encoders.captions`). The text
side is always MiniLM, plus the CLIP text tower when clip weights are given.

Checkpoint directory: config.json + model.safetensors (`RelaXFormer.save`, with the FeatureSpec, the
training config and the dataset in `extra`), history.json (per epoch: mean loss, validation R@K, seconds)
run.json (timings) and provenance.json (the command, the dataset and its seed, a hash of the model and
feature config, the source commit: what it takes to train the same checkpoint again). With `seeds > 1`
the directory holds one such checkpoint per seed, in `seed-<n>/` subdirectories; `checkpoints(dir)` lists either form.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from retrieval.clip_train import clip_spec
from retrieval.data import Dataset
from retrieval.features import FeatureSpec, Featurizer
from retrieval.model import CheckpointError, RelaXFormer, current_umask, read_checkpoint_config
from retrieval.train import SplitData, TrainConfig, TrainResult, build_split, train

STREAMS = ("clip", "effnet", "effnet_tokens", "sog", "regions", "captions")
DEFAULT_STREAMS = ("effnet", "effnet_tokens", "regions")
UNLABELED = ("labeler", "none", "oracle-truth")
CLIP_WEIGHTS_FILE = "clip.safetensors"


class RunError(ValueError):
    """A run cannot start with what was asked (bad streams, missing weights, empty split, busy --out)."""


def resolve_clip_weights(path: Path | str | None) -> Path | None:
    """A `fetchcarry train clip` output: its directory or the .safetensors file in it."""
    if path is None:
        return None
    path = Path(path)
    if path.is_dir():
        path = path / CLIP_WEIGHTS_FILE
    if not path.is_file() or not path.with_suffix(".json").is_file():
        raise RunError(f"{path}: no clip weights (expected <name>.safetensors and <name>.json from "
                       "`fetchcarry train clip`)")
    return path


def check_streams(streams: Sequence[str], clip_weights: Path | None) -> tuple[str, ...]:
    unknown = [s for s in streams if s not in STREAMS]
    if unknown:
        raise RunError(f"unknown stream(s) {', '.join(unknown)}; known: {', '.join(STREAMS)}")
    if not streams:
        raise RunError("at least one image stream is needed")
    if "clip" in streams and clip_weights is None:
        raise RunError("stream clip needs --clip-weights (from `fetchcarry train clip`)")
    if "effnet_tokens" in streams and "effnet" not in streams:
        raise RunError("stream effnet_tokens needs stream effnet")
    if "regions" in streams and "effnet" not in streams:
        raise RunError("stream regions needs stream effnet (they share one backbone pass)")
    return tuple(s for s in STREAMS if s in streams)


def feature_spec(streams: Sequence[str], clip_weights: Path | None = None, effnet_size: int = 224,
                 threads: int | None = None, segmenter: dict[str, Any] | None = None,
                 captioner: dict[str, Any] | None = None) -> FeatureSpec:
    """The frozen encoders that feed `streams` (MiniLM always; CLIP text too when clip weights are given);
    `captioner` ({"name", "config"}, default `vlm-captions`) writes the captions of the `captions` stream."""
    streams = check_streams(streams, clip_weights)
    needs_effnet = any(s in streams for s in ("effnet", "effnet_tokens", "sog", "regions"))
    regions = {"image_size": effnet_size, "map_size": 3} if "regions" in streams else None
    captions = ({"captioner": captioner or {"name": "vlm-captions", "config": {}}, "max_marks": 16,
                 "min_pixels": 20} if "captions" in streams else None)
    return FeatureSpec(clip=clip_spec(clip_weights) if clip_weights else None, clip_text=True,
                       effnet={"image_size": effnet_size} if needs_effnet else None,
                       effnet_map=7 if "effnet_tokens" in streams else 0, sog="sog" in streams,
                       regions=regions, captions=captions,
                       segmenter=segmenter or {"name": "oracle-masks", "config": {}}, minilm=True, threads=threads)


def stream_overrides(streams: Sequence[str]) -> dict[str, int]:
    """RelaXFormerConfig fields that switch off the image streams not in `streams` (the encoders may
    still compute them: ablations share one featurizer)."""
    off: dict[str, int] = {}
    if "clip" not in streams:
        off["clip_image_dim"] = 0
    if "effnet" not in streams:
        off.update(effnet_dim=0, effnet_tokens=0)
    if "effnet_tokens" not in streams:
        off["effnet_tokens"] = 0
    if "sog" not in streams:
        off.update(sog_dim=0, sog_tokens=0)
    if "regions" not in streams:
        off["region_dim"] = 0
    if "captions" not in streams:
        off["caption_dim"] = 0
    return off


def require_split(dataset: Dataset, split: str) -> list[str]:
    """The split's world ids; RunError when it has none (checked before any encoder loads)."""
    worlds = dataset.split(split)
    if not worlds:
        raise RunError(f"{dataset.root}: split {split!r} is empty (no environments)")
    return worlds


def load_split(dataset: Dataset, split: str, featurizer: Featurizer, positives: str = "none",
               labeler_positives: dict | None = None, phrases: str = "extracted", categories: Sequence[str] = (),
               held_out: str = "exclude") -> SplitData:
    """`build_split`, its input mistakes (no usable sample, unknown split) raised as RunError."""
    require_split(dataset, split)
    try:
        return build_split(dataset, split, featurizer, positives, labeler_positives, phrases, categories,
                           held_out)
    except ValueError as exc:
        raise RunError(str(exc)) from None


@dataclass
class RunConfig:
    """Everything a `fetchcarry train relaxformer` run depends on (stored in its config.json)."""

    streams: tuple[str, ...] = DEFAULT_STREAMS
    clip_weights: str | None = None
    unlabeled: str = "labeler"
    labeler_verifier: str = "score"
    segmenter: str = "oracle-masks"
    captioner: dict[str, Any] = field(default_factory=lambda: {"name": "vlm-captions", "config": {}})
    hold_out_categories: tuple[str, ...] = ()  # target categories never trained on (open-vocabulary split)
    effnet_size: int = 256
    model: dict[str, Any] = field(default_factory=dict)  # RelaXFormerConfig overrides (d_model, layers...)
    train: TrainConfig = field(default_factory=TrainConfig)


def check_run(run: RunConfig) -> None:
    """The run's own mistakes (unlabeled mode, streams, clip weights), before anything costly starts."""
    if run.unlabeled not in UNLABELED:
        raise RunError(f"--unlabeled must be one of {', '.join(UNLABELED)}, got {run.unlabeled!r}")
    check_streams(run.streams, resolve_clip_weights(run.clip_weights))
    from plugins import Registry

    known = Registry().names("segmenter")
    if run.segmenter not in known:
        raise RunError(f"unknown segmenter {run.segmenter!r}; known: {', '.join(known)}")
    if "captions" in run.streams:
        captioners = Registry().names("captioner")
        if run.captioner.get("name") not in captioners:
            raise RunError(f"unknown captioner {run.captioner.get('name')!r}; known: {', '.join(captioners)}")
        if "api_key" in (run.captioner.get("config") or {}):
            raise RunError("the captioner's config is saved with the checkpoint: give the API key in the "
                           "environment (FETCHCARRY_VLM_API_KEY, or name a variable with api_key_env)")


def prepare(dataset: Dataset, run: RunConfig, cache: Path | str | None, threads: int | None = None,
            labeler_positives: dict | None = None) -> tuple[Featurizer, SplitData, SplitData | None, float]:
    """(featurizer, train split, val split or None, feature seconds) of a run."""
    check_run(run)
    require_split(dataset, "train")
    weights = resolve_clip_weights(run.clip_weights)
    spec = feature_spec(run.streams, weights, run.effnet_size, threads,
                        segmenter={"name": run.segmenter, "config": {}}, captioner=run.captioner)
    t0 = time.perf_counter()
    from plugins import PluginError

    try:
        fz = Featurizer(spec, cache=cache)
    except PluginError as exc:  # a plugin's config mistake (e.g. a captioner with no endpoint)
        raise RunError(f"features: {exc}") from None
    held = tuple(run.hold_out_categories)
    tr = load_split(dataset, "train", fz, run.unlabeled, labeler_positives, categories=held)
    va = load_split(dataset, "val", fz, "none", categories=held) if dataset.splits.get("val") else None
    return fz, tr, va, time.perf_counter() - t0


def _busy(out: Path) -> bool:
    return out.exists() and (not out.is_dir() or any(out.iterdir()))


def train_run(dataset_dir: Path | str, out: Path | str, run: RunConfig, seeds: Sequence[int] = (46,),
              cache: Path | str | None = None, force: bool = False,
              log: Callable[[int, dict[str, Any]], None] | None = None,
              prepared: tuple | None = None, command: Sequence[str] | None = None) -> dict[int, TrainResult]:
    """Train one model per seed and write the checkpoint directory `out` atomically (one seed: `out` is the
    checkpoint; several: `out/seed-<n>/`). `log(seed, epoch_row)` sees every epoch."""
    out = Path(out)
    if _busy(out) and not force:
        raise RunError(f"--out {out} exists and is not empty (use --force to replace it)")
    if not seeds:
        raise RunError("no seed to train")
    dataset = Dataset(dataset_dir)
    fz, tr, va, t_feat = prepared or prepare(dataset, run, cache, run.train.threads)
    model_cfg = fz.model_config(**{**stream_overrides(run.streams), **run.model})
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{out.name}-", dir=out.parent))
    os.chmod(tmp, 0o777 & ~current_umask())  # mkdtemp's 0700 would make the checkpoint private to its writer
    results: dict[int, TrainResult] = {}
    try:
        for seed in seeds:
            target = tmp if len(seeds) == 1 else tmp / f"seed-{seed}"
            target.mkdir(parents=True, exist_ok=True)
            tc = dataclasses.replace(run.train, seed=seed)
            extra = {"features": fz.spec.to_dict(), "dataset": str(Path(dataset_dir).resolve()),
                     "run": {**dataclasses.asdict(run), "train": dataclasses.asdict(tc)}}
            t0 = time.perf_counter()
            _, result = train(model_cfg, tr, va, tc, out_dir=target, extra=extra,
                              log=(lambda row, s=seed: log(s, row)) if log else None)
            results[seed] = result
            timings = {"features_seconds": round(t_feat, 3), "train_seconds": round(time.perf_counter() - t0, 3),
                       "train_samples": len(tr), "train_images": len(tr.image_ids),
                       "val_samples": len(va) if va is not None else 0, "best_epoch": result.best_epoch,
                       "best_val_R@10": result.best_metric}
            (target / "run.json").write_text(json.dumps(timings, indent=2))
            (target / "provenance.json").write_text(json.dumps(provenance(target, dataset, command), indent=2))
        replace_dir(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return results


def provenance(checkpoint: Path, dataset: Dataset, command: Sequence[str] | None) -> dict[str, Any]:
    """Where a checkpoint came from; `config_sha256` hashes its config.json (model, features, training)."""
    import hashlib
    import subprocess

    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent, text=True,
                                capture_output=True, timeout=10).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        commit = None
    manifest = dataset.manifest
    return {"command": list(command) if command else None, "dataset": str(dataset.root),
            "dataset_seed": manifest.get("seed"), "dataset_config": manifest.get("config"),
            "dataset_splits": {k: len(v) for k, v in dataset.splits.items()},
            "config_sha256": hashlib.sha256((checkpoint / "config.json").read_bytes()).hexdigest(),
            "commit": commit}


def replace_dir(tmp: Path, out: Path) -> None:
    """Move a finished temp dir into place, replacing what `out` held (the caller checked it may)."""
    if out.exists():
        shutil.rmtree(out) if out.is_dir() else out.unlink()
    os.replace(tmp, out)


def checkpoints(directory: Path | str) -> list[Path]:
    """The checkpoint itself, or its `seed-<n>/` checkpoints in seed order; CheckpointError if neither."""
    directory = Path(directory)
    if not directory.is_dir():
        raise CheckpointError(f"{directory}: checkpoint directory missing")
    if (directory / "config.json").exists():
        return [directory]
    subs = [p for p in directory.glob("seed-*") if p.is_dir() and p.name[5:].isdigit()]
    if not subs:
        raise CheckpointError(f"{directory}: no checkpoint (config.json) and no seed-<n>/ checkpoints")
    return sorted(subs, key=lambda p: int(p.name[5:]))


def load_checkpoint(directory: Path | str) -> tuple[RelaXFormer, FeatureSpec]:
    """(model, the FeatureSpec it was trained on)."""
    read_checkpoint_config(directory)
    model, extra = RelaXFormer.load(directory)
    if "features" not in extra:
        raise CheckpointError(f"{directory}/config.json: no feature spec")
    return model, FeatureSpec.from_dict(extra["features"])
