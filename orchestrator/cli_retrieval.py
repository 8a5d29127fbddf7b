"""CLI faces of retrieval/: `train relaxformer`, `train clip`, `eval retrieval`, `eval ablation` (mounted by
orchestrator/cli.py with add_typer).

Thin: parse options, call the library (`retrieval.runs`, `retrieval.evaluation`, `retrieval.ablation`,
`retrieval.figures`), print. torch and the encoders load inside the commands, so other `fetchcarry`
commands stay fast. Mistakes a user can make (missing or corrupt dataset or checkpoint, unknown loss or
stream, bad numbers, an empty split, a busy --out) end in one `error: ...` line and exit code 2.

Features of each image are cached on disk (keyed by image content and encoder version) in `--cache`,
by default `<dataset>/.features-cache`, so a second run over the same dataset skips the encoders.
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated

import typer

train_app = typer.Typer(help="Train retrieval models (RelaX-Former-like, tiny CLIP).", no_args_is_help=True)
eval_app = typer.Typer(help="Evaluate retrieval models on a dataset split.", no_args_is_help=True)

DatasetOpt = Annotated[Path, typer.Option("--dataset", help="dataset folder (from `fetchcarry dataset build`)")]
CacheOpt = Annotated[Path | None, typer.Option("--cache", help="feature cache folder "
                                               "(default <dataset>/.features-cache)")]
ThreadsOpt = Annotated[int, typer.Option("--threads", help="torch threads (1 is fastest on a busy 2-core box)")]
UnlabeledOpt = Annotated[str, typer.Option("--unlabeled", help="unlabeled positives: labeler (Dense Labeler), "
                                           "none, or oracle-truth (simulator visibility: an upper bound)")]
LabelerOpt = Annotated[str | None, typer.Option("--labeler", help="with --unlabeled labeler: the Dense Labeler's "
                                                "ranker, a checkpoint folder or a retriever name (default: the "
                                                "relaxformer retriever's shipped checkpoint)")]
LabelerConfigOpt = Annotated[str | None, typer.Option("--labeler-config", help="JSON config of that retriever")]
LabelerVerifierOpt = Annotated[str, typer.Option("--labeler-verifier", help="a verifier plugin: score (calibrated "
                                                 "retriever score, no ground truth), vlm (a vision-language model "
                                                 "at FETCHCARRY_VLM_BASE_URL) or oracle-visibility")]
VerifierConfigOpt = Annotated[str | None, typer.Option("--labeler-verifier-config", help="JSON config of that "
                                                       "verifier (e.g. {\"base_url\": ..., \"model\": ..., "
                                                       "\"concurrency\": 4}; keys: retrieval/README.md)")]
ClipWeightsOpt = Annotated[Path | None, typer.Option("--clip-weights", help="output of `fetchcarry train clip` "
                                                     "(its folder or .safetensors file)")]


def _fail(message: str) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(2)


@contextlib.contextmanager
def _user_errors() -> Iterator[None]:
    """The library's user-caused errors as one line, exit 2."""
    from retrieval.data import DatasetError
    from retrieval.model import CheckpointError
    from retrieval.runs import RunError

    try:
        yield
    except (DatasetError, CheckpointError, RunError) as exc:
        _fail(str(exc))


def _positive(**values: float) -> None:
    for name, value in values.items():
        if value is not None and value <= 0:
            _fail(f"--{name.replace('_', '-')} must be > 0, got {value}")


def _check_out(out: Path, force: bool) -> None:
    if out.exists() and (not out.is_dir() or any(out.iterdir())) and not force:
        _fail(f"--out {out} exists and is not empty (use --force to replace it)")


def _streams(text: str | None, clip_weights: Path | None) -> tuple[str, ...]:
    from retrieval.runs import DEFAULT_STREAMS

    if text is None:
        return (*DEFAULT_STREAMS, "clip") if clip_weights else DEFAULT_STREAMS
    return tuple(s.strip() for s in text.split(",") if s.strip())


def _categories(text: str | None) -> tuple[str, ...]:
    """Object category names from a comma list, each checked against the worlds' catalog."""
    from worlds.catalog import OBJECT_CATEGORIES

    names = tuple(c.strip() for c in text.split(",") if c.strip()) if text else ()
    unknown = [c for c in names if c not in OBJECT_CATEGORIES]
    if unknown:
        _fail(f"unknown object categor{'y' if len(unknown) == 1 else 'ies'} {', '.join(unknown)}; known: "
              f"{', '.join(sorted(OBJECT_CATEGORIES))}")
    return names


def _open_dataset(path: Path):
    from retrieval.data import Dataset

    return Dataset(path)


def _cache(dataset: Path, cache: Path | None) -> Path:
    return cache if cache is not None else dataset / ".features-cache"


def _progress():
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(TextColumn("[bold]{task.fields[what]}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), TextColumn("{task.description}"), transient=False)


def _seed_list(seed: int, seeds: int) -> list[int]:
    return [seed + i for i in range(seeds)]


# -- train ------------------------------------------------------------------------------------------------
@train_app.command("relaxformer")
def train_relaxformer(
        dataset: DatasetOpt,
        out: Annotated[Path, typer.Option("--out", help="checkpoint folder (written atomically)")],
        loss: Annotated[str, typer.Option("--loss", help="a loss of retrieval.losses.LOSSES")] = "drc",
        seed: Annotated[int, typer.Option("--seed", help="training seed (the paper's: 46)")] = 46,
        seeds: Annotated[int, typer.Option("--seeds", help="train seeds seed..seed+N-1 into seed-<n>/")] = 1,
        epochs: Annotated[int, typer.Option("--epochs")] = 20,
        batch_size: Annotated[int, typer.Option("--batch-size")] = 128,
        lr: Annotated[float, typer.Option("--lr")] = 1e-4,
        unlabeled: UnlabeledOpt = "labeler",
        labeler: LabelerOpt = None,
        labeler_config: LabelerConfigOpt = None,
        labeler_verifier: LabelerVerifierOpt = "score",
        labeler_verifier_config: VerifierConfigOpt = None,
        clip_weights: ClipWeightsOpt = None,
        streams: Annotated[str | None, typer.Option("--streams", help="image streams, comma-separated, of "
                                                    "clip, effnet, effnet_tokens, sog, regions, captions "
                                                    "(default: effnet,effnet_tokens,regions, plus clip with "
                                                    "--clip-weights)")] = None,
        captioner: Annotated[str, typer.Option("--captioner", help="with stream captions: the captioner plugin "
                                               "(vlm-captions: a vision-language model at "
                                               "FETCHCARRY_VLM_BASE_URL)")] = "vlm-captions",
        captioner_config: Annotated[str | None, typer.Option("--captioner-config", help="JSON config of the "
                                                             "captioner (saved in the checkpoint: no API key; "
                                                             "keys: retrieval/README.md)")] = None,
        effnet_size: Annotated[int, typer.Option("--effnet-size", help="EfficientNet input side")] = 256,
        segmenter: Annotated[str, typer.Option("--segmenter", help="segmenter plugin whose masks the region "
                                               "and overlay streams use (oracle-masks: simulator masks; "
                                               "rgbd: RGB-D only)")] = "oracle-masks",
        hold_out: Annotated[str | None, typer.Option("--hold-out-categories", help="object categories, comma-"
                                                     "separated, never trained on as targets (open-vocabulary "
                                                     "split; test with eval retrieval --held-out-categories)")] = None,
        d_model: Annotated[int, typer.Option("--d-model", help="transformer width")] = 256,
        layers: Annotated[int, typer.Option("--layers", help="transformer layers per side")] = 2,
        cache: CacheOpt = None,
        threads: ThreadsOpt = 1,
        force: Annotated[bool, typer.Option("--force", help="replace a non-empty --out")] = False,
) -> None:
    """Train the RelaX-Former-like model; keep the epoch with the best validation R@10."""
    from retrieval.losses import LOSSES

    if loss not in LOSSES:
        _fail(f"unknown loss {loss!r}; known: {', '.join(sorted(LOSSES))}")
    _positive(epochs=epochs, batch_size=batch_size, lr=lr, seeds=seeds, effnet_size=effnet_size,
              d_model=d_model, layers=layers, threads=threads)
    if batch_size < 2:
        _fail("--batch-size must be >= 2 (a contrastive batch needs a negative)")
    _check_out(out, force)
    import torch

    from retrieval.runs import RunConfig, check_run, prepare, require_split, train_run
    from retrieval.train import TrainConfig

    torch.set_num_threads(threads)
    tc = TrainConfig(loss=loss, epochs=epochs, batch_size=batch_size, lr=lr, seed=seed, threads=threads)
    model = {"d_model": d_model, "image_layers": layers, "text_layers": layers, "embed_dim": d_model}
    run = RunConfig(streams=_streams(streams, clip_weights), unlabeled=unlabeled, effnet_size=effnet_size,
                    labeler_verifier=labeler_verifier, segmenter=segmenter,
                    captioner={"name": captioner, "config": _json_option("--captioner-config", captioner_config)},
                    hold_out_categories=_categories(hold_out),
                    clip_weights=str(clip_weights) if clip_weights else None, model=model, train=tc)
    with _user_errors():
        ds = _open_dataset(dataset)
        check_run(run)
        require_split(ds, "train")
        labels = (_dense_labels(ds, labeler, labeler_config, labeler_verifier, _cache(dataset, cache), threads,
                                labeler_verifier_config) if unlabeled == "labeler" else None)
        typer.echo(f"features: {', '.join(run.streams)} (cache {_cache(dataset, cache)})")
        prepared = prepare(ds, run, _cache(dataset, cache), threads, labeler_positives=labels)
        _, tr, va, t_feat = prepared
        typer.echo(f"features: {len(tr.image_ids)} train images, {len(tr)} train / {len(va) if va else 0} "
                   f"val samples, {t_feat:.1f} s")
        seed_list = _seed_list(seed, seeds)
        with _progress() as bar:
            task = bar.add_task("", total=epochs * len(seed_list), what="train")

            def log(s: int, row: dict) -> None:
                val = row.get("val_R@10")
                bar.update(task, advance=1, description=f"seed {s} epoch {row['epoch']}: loss {row['loss']:.4f}"
                           + (f", val R@10 {val:.3f}" if val is not None else "") + f" ({row['seconds']:.1f} s)")

            # The command line as typed (None when called in-process, e.g. by the demo or a test).
            command = ["fetchcarry", *sys.argv[1:]] if Path(sys.argv[0]).name in ("fetchcarry", "cli.py") else None
            results = train_run(dataset, out, run, seed_list, _cache(dataset, cache), force, log, prepared,
                                command=command)
    for s, r in results.items():
        per_epoch = sum(h["seconds"] for h in r.history) / max(len(r.history), 1)
        typer.echo(f"seed {s}: best epoch {r.best_epoch}, val R@10 {r.best_metric:.3f}, "
                   f"{per_epoch:.1f} s/epoch (incl. validation)")
    typer.echo(f"wrote {out}")


def _json_option(flag: str, text: str | None) -> dict:
    if not text:
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        _fail(f"{flag} is not JSON ({exc})")
    if not isinstance(value, dict):
        _fail(f"{flag} must be a JSON object")
    return value


def _dense_labels(ds, labeler: str | None, labeler_config: str | None, verifier: str, cache: Path,
                  threads: int, verifier_config: str | None = None) -> dict:
    """The Dense Labeler's accepted images of the train split: ranked by `labeler` (default: the
    relaxformer retriever's shipped default checkpoint) and checked by the `verifier` plugin `verifier`
    (`score` reads no ground truth, nor does `vlm`; `oracle-visibility` does)."""
    from plugins import PluginError, Registry
    from plugins.roles.retrieval import RetrievalError
    from retrieval.labeler import label_split
    from retrieval.runs import RunError

    registry = Registry()
    known = registry.names("verifier")
    if verifier not in known:
        raise RunError(f"unknown --labeler-verifier {verifier!r}; known: {', '.join(known)}")
    vconfig = _json_option("--labeler-verifier-config", verifier_config)
    try:
        config = json.loads(labeler_config) if labeler_config else {}
    except json.JSONDecodeError as exc:
        raise RunError(f"--labeler-config is not JSON ({exc})") from None
    name = labeler or "relaxformer"
    if labeler and Path(labeler).is_dir():
        name, config = "relaxformer", {"checkpoint": labeler, **config}
    try:
        check = registry.create("verifier", verifier, vconfig)
        retriever = registry.create("retriever", name, {"cache_dir": str(cache), "threads": threads, **config})
        result, quality = label_split(ds, "train", retriever, verifier=check)
    except (PluginError, RetrievalError, ValueError) as exc:
        raise RunError(f"dense labeler: {exc}") from None
    unjudged = (f"; {quality['unjudged']} candidates unjudged (verifier errors; not accepted, rerun to retry)"
                if quality["unjudged"] else "")
    typer.echo(f"dense labeler (top {result.top_k}, {labeler or 'default checkpoint'}, verifier {verifier}): "
               f"precision {quality['precision']:.3f}, recall {quality['recall']:.3f} vs visibility (candidate "
               f"recall {quality['candidate_recall']:.3f}; {quality['accepted']} accepted of {quality['true']} "
               f"true){unjudged}")
    return result.accepted


@train_app.command("clip")
def train_clip_cmd(
        dataset: DatasetOpt,
        out: Annotated[Path, typer.Option("--out", help="folder for clip.safetensors + clip.json")],
        epochs: Annotated[int, typer.Option("--epochs")] = 10,
        batch_size: Annotated[int, typer.Option("--batch-size")] = 128,
        lr: Annotated[float, typer.Option("--lr")] = 1e-3,
        image_size: Annotated[int, typer.Option("--image-size", help="image side the model sees")] = 128,
        seed: Annotated[int, typer.Option("--seed")] = 0,
        threads: ThreadsOpt = 1,
        force: Annotated[bool, typer.Option("--force", help="replace a non-empty --out")] = False,
) -> None:
    """Pretrain a tiny open_clip on the train split's images and ground-truth phrases.

    The offline stand-in for pretrained CLIP (none ships offline): use the result as
    `--clip-weights OUT` (a CLIP stream of `train relaxformer`, or `eval retrieval --model clip`) or as the
    `clip` retriever's config {"arch": null, "model_cfg": <OUT/clip.json model_cfg>, "pretrained":
    "OUT/clip.safetensors"}."""
    _positive(epochs=epochs, batch_size=batch_size, lr=lr, image_size=image_size, threads=threads)
    _check_out(out, force)
    import os
    import shutil
    import tempfile

    import torch

    from retrieval.clip_train import ClipTrainConfig, clip_pairs, save_clip, tiny_clip_config, train_clip
    from retrieval.encoders import OpenCLIP
    from retrieval.runs import replace_dir

    torch.set_num_threads(threads)
    with _user_errors():
        ds = _open_dataset(dataset)
        try:
            images, pairs = clip_pairs(ds, "train")
        except ValueError as exc:
            _fail(str(exc))
    typer.echo(f"{len(images)} train images, {len(pairs)} (image, phrase) pairs")
    cfg = tiny_clip_config(image_size)
    enc = OpenCLIP(arch=None, model_cfg=cfg, seed=seed, threads=threads)
    tc = ClipTrainConfig(epochs=epochs, batch_size=batch_size, lr=lr, seed=seed, threads=threads)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{out.name}-", dir=out.parent))
    os.chmod(tmp, 0o755)
    try:
        with _progress() as bar:
            task = bar.add_task("", total=epochs, what="train clip")
            history = train_clip(enc, images, pairs, tc, log=lambda r: bar.update(
                task, advance=1, description=f"epoch {r['epoch']}: loss {r['loss']:.4f} ({r['seconds']:.0f} s)"))
        save_clip(enc, tmp / "clip", cfg)
        (tmp / "history.json").write_text(json.dumps(history, indent=2))
        replace_dir(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    typer.echo(f"loss {history[0]['loss']:.4f} -> {history[-1]['loss']:.4f}; wrote {out / 'clip.safetensors'}")


# -- eval -------------------------------------------------------------------------------------------------
@eval_app.command("retrieval")
def eval_retrieval(
        dataset: DatasetOpt,
        model: Annotated[str, typer.Option("--model", help="checkpoint folder (one checkpoint, or seed-<n>/ "
                                           "checkpoints), or a baseline: clip, random")],
        split: Annotated[str, typer.Option("--split")] = "test",
        seeds: Annotated[int, typer.Option("--seeds", help="seeds to average: the first N seed-<n>/ "
                                           "checkpoints; random-init seeds of clip; random orders")] = 5,
        as_json: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
        out: Annotated[Path | None, typer.Option("--out", help="folder for results.json, recall_at_k.png, "
                                                 "top5.png")] = None,
        clip_weights: ClipWeightsOpt = None,
        clip_arch: Annotated[str, typer.Option("--clip-arch", help="open_clip arch of a random-init "
                                               "clip")] = "ViT-B-32",
        examples: Annotated[int, typer.Option("--examples", help="instructions in top5.png")] = 4,
        phrases: Annotated[str, typer.Option("--phrases", help="extracted (the project's extractor, as "
                                             "`fetchcarry run`) or dataset (the generator's phrases)")] = "extracted",
        segmenter: Annotated[str | None, typer.Option("--segmenter", help="a segmenter plugin to use instead "
                                                      "of the checkpoint's (e.g. rgbd)")] = None,
        held_out: Annotated[str | None, typer.Option("--held-out-categories", help="score only target-mode "
                                                     "samples whose target is of these categories")] = None,
        cache: CacheOpt = None,
        threads: ThreadsOpt = 1,
) -> None:
    """Recall@5/10/20 and MRR per mode, macro over environments, against the labelled image (paper
    protocol) and the true visible set; mean ± std over seeds."""
    _positive(seeds=seeds, threads=threads)
    if examples < 0:
        _fail("--examples must be >= 0")
    from retrieval.train import PHRASES

    if phrases not in PHRASES:
        _fail(f"--phrases must be one of {', '.join(PHRASES)}, got {phrases!r}")
    import torch

    from retrieval import evaluation as ev

    torch.set_num_threads(threads)
    with _user_errors():
        from retrieval.runs import require_split

        ds = _open_dataset(dataset)
        require_split(ds, split)
        if segmenter is not None:
            from plugins import Registry

            if segmenter not in Registry().names("segmenter"):
                _fail(f"unknown --segmenter {segmenter!r}; known: {', '.join(Registry().names('segmenter'))}")
        runs, first = _evaluate(ds, model, split, seeds, clip_weights, clip_arch, _cache(dataset, cache),
                                threads, phrases, segmenter, _categories(held_out))
    agg = ev.aggregate([ev.summary(r) for r in runs])
    result = {"model": model, "dataset": str(dataset), "split": split, "seeds": len(runs), "phrases": phrases,
              "segmenter": segmenter or "checkpoint's", "held_out_categories": list(_categories(held_out)),
              "metrics": agg,
              "n_samples": len(first.ranked), "environments": len(first.data.world_images)}
    if out is not None:
        result["figures"] = _figures(ds, split, model, first, runs, out, examples)
        (out / "results.json").write_text(json.dumps(result, indent=2))
    if as_json:
        typer.echo(json.dumps(result, indent=2))
        return
    typer.echo(f"{model} on {split} ({phrases} phrases): {result['environments']} environments, "
               f"{result['n_samples']} samples, "
               f"{len(runs)} seed(s)")
    typer.echo(ev.markdown_table(agg))
    for path in result.get("figures", {}).values():
        typer.echo(f"wrote {path}")


def _evaluate(ds, model: str, split: str, seeds: int, clip_weights, clip_arch: str, cache: Path,
              threads: int, phrases: str = "extracted", segmenter: str | None = None,
              held_out: tuple[str, ...] = ()):
    """Rankings of `split` per seed (one entry per evaluated model / seed) and the first of them."""
    from retrieval import evaluation as ev
    from retrieval.features import Featurizer
    from retrieval.runs import checkpoints, load_checkpoint, load_split, resolve_clip_weights

    runs = []
    if model in ev.BASELINES:
        baseline = ev.BASELINES[model]
        weights = resolve_clip_weights(clip_weights) if baseline.uses_clip_weights else None
        for s in range(1 if weights is not None else seeds):
            data = load_split(ds, split, Featurizer(baseline.spec(weights, clip_arch, s, threads), cache=cache),
                              "none", phrases=phrases, categories=held_out, held_out="only")
            runs.append(ev.rank_split(baseline.scorer(s), data))
        return runs, runs[0]
    split_by_spec: dict[str, object] = {}  # checkpoints of one run share their features
    for directory in checkpoints(Path(model))[:seeds]:
        net, spec = load_checkpoint(directory)
        spec.threads = threads
        if segmenter is not None:
            spec.segmenter = {"name": segmenter, "config": {}}
        key = json.dumps(spec.to_dict(), sort_keys=True)
        if key not in split_by_spec:
            split_by_spec[key] = load_split(ds, split, Featurizer(spec, cache=cache), "none", phrases=phrases,
                                            categories=held_out, held_out="only")
        runs.append(ev.rank_split(ev.EmbeddingScorer(net), split_by_spec[key]))
    return runs, runs[0]


def _figures(ds, split: str, model: str, first, runs, out: Path, examples: int) -> dict[str, str]:
    from retrieval import evaluation as ev
    from retrieval.figures import recall_curves_png, topk_grid_png

    out.mkdir(parents=True, exist_ok=True)
    curves = {}
    for mode in first.modes():
        for protocol in ev.PROTOCOLS:
            per_seed = [ev.curve(r, mode, protocol) for r in runs]
            curves[f"{mode} / {protocol}"] = [sum(v) / len(v) for v in zip(*per_seed, strict=True)]
    name = Path(model).name or model
    figs = {"recall_at_k": str(recall_curves_png(curves, out / "recall_at_k.png",
                                                 f"{name} on {split} ({len(runs)} seed(s))"))}
    if examples:
        rows = ev.example_rows(ds, split, first, examples)
        figs["top5"] = str(topk_grid_png(rows, out / "top5.png"))
    return figs


@eval_app.command("ablation")
def eval_ablation(
        dataset: DatasetOpt,
        epochs: Annotated[int, typer.Option("--epochs")] = 20,
        seeds: Annotated[int, typer.Option("--seeds", help="training seeds per variant")] = 1,
        seed: Annotated[int, typer.Option("--seed", help="first seed")] = 46,
        batch_size: Annotated[int, typer.Option("--batch-size")] = 128,
        lr: Annotated[float, typer.Option("--lr")] = 1e-4,
        clip_weights: ClipWeightsOpt = None,
        streams: Annotated[str | None, typer.Option("--streams", help="image streams of the full model "
                                                    "(as in train relaxformer)")] = None,
        effnet_size: Annotated[int, typer.Option("--effnet-size")] = 256,
        d_model: Annotated[int, typer.Option("--d-model")] = 256,
        layers: Annotated[int, typer.Option("--layers")] = 2,
        out: Annotated[Path | None, typer.Option("--out", help="also write the markdown here")] = None,
        unlabeled: UnlabeledOpt = "labeler",
        labeler: LabelerOpt = None,
        labeler_config: LabelerConfigOpt = None,
        labeler_verifier: LabelerVerifierOpt = "score",
        labeler_verifier_config: VerifierConfigOpt = None,
        cache: CacheOpt = None,
        threads: ThreadsOpt = 1,
) -> None:
    """The paper's ablation table on this dataset (test split): loss variants and each visual stream
    removed, with a random ranking and the dataset's two part-blind oracles as reference rows."""
    _positive(epochs=epochs, seeds=seeds, batch_size=batch_size, lr=lr, effnet_size=effnet_size,
              d_model=d_model, layers=layers, threads=threads)
    import torch

    from retrieval import ablation as ab
    from retrieval import evaluation as ev
    from retrieval.runs import RunConfig, check_run, load_split, prepare, require_split
    from retrieval.train import TrainConfig

    torch.set_num_threads(threads)
    tc = TrainConfig(epochs=epochs, batch_size=batch_size, lr=lr, threads=threads)
    run = RunConfig(streams=_streams(streams, clip_weights), effnet_size=effnet_size, train=tc,
                    clip_weights=str(clip_weights) if clip_weights else None, unlabeled=unlabeled,
                    labeler_verifier=labeler_verifier)
    model = {"d_model": d_model, "image_layers": layers, "text_layers": layers, "embed_dim": d_model}
    t0 = time.perf_counter()
    with _user_errors():
        ds = _open_dataset(dataset)
        require_split(ds, "test")
        check_run(run)
        require_split(ds, "train")
        labels = (_dense_labels(ds, labeler, labeler_config, labeler_verifier, _cache(dataset, cache), threads,
                                labeler_verifier_config) if unlabeled == "labeler" else None)
        fz, tr, va, _ = prepare(ds, run, _cache(dataset, cache), threads, labeler_positives=labels)
        te = load_split(ds, "test", fz, "none")
        variants = ab.applicable(ab.VARIANTS, run.streams)
        with _progress() as bar:
            task = bar.add_task("", total=len(variants) * seeds * epochs, what="ablation")

            def log(v, s, row):
                bar.update(task, advance=1, description=f"{v.name} seed {s} epoch {row['epoch']}")

            table = ab.run_ablation(fz, tr, va, te, run.streams, tc, _seed_list(seed, seeds), variants,
                                    model, log)
    seed_list = list(range(max(seeds, 5)))
    table["random ranking"] = ev.aggregate([ev.summary(ev.rank_split(ev.RandomScorer(s), te)) for s in seed_list])
    text = ab.markdown(table, ds.manifest.get("oracles"))
    header = (f"Ablation on {dataset} (test split: {len(te.world_images)} environments, {len(te)} samples); "
              f"{epochs} epochs, {seeds} seed(s) from {seed}, streams {','.join(run.streams)}; "
              f"{time.perf_counter() - t0:.0f} s")
    typer.echo(header)
    typer.echo(text)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(header + "\n\n" + text + "\n")
