"""The paper's ablation on our data: loss variants and each visual stream removed, as a table of variants.

Why a table of data: the CLI runs `VARIANTS` in order with one shared featurizer (features computed once)
and one training config; adding a variant is adding a row, not a branch. A variant names a loss from
`retrieval.losses.LOSSES` with its arguments and the image streams it removes; stream variants whose
stream the run does not have (e.g. `clip` without clip weights) are left out by `applicable`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from retrieval.evaluation import PROTOCOLS, EmbeddingScorer, aggregate, fmt, rank_split, summary
from retrieval.features import Featurizer
from retrieval.runs import stream_overrides
from retrieval.train import SplitData, TrainConfig, train


@dataclass(frozen=True)
class Variant:
    name: str
    loss: str = "drc"
    loss_args: dict[str, Any] = field(default_factory=dict)
    drop: tuple[str, ...] = ()  # image streams removed


VARIANTS: tuple[Variant, ...] = (
    Variant("drc (α=γ=λ=0.7)"),
    Variant("infonce", loss="infonce"),
    Variant("reco (margin 0.2)", loss="reco"),
    Variant("up-as-positive", loss="up-as-positive"),
    Variant("drc α=0.999999 (soft targets)", loss_args={"alpha": 0.999999}),
    Variant("drc − clip stream", drop=("clip",)),
    Variant("drc − effnet map", drop=("effnet_tokens",)),
    Variant("drc − effnet (global + map)", drop=("effnet", "effnet_tokens")),
    Variant("drc − sog", drop=("sog",)),
    Variant("drc − regions", drop=("regions",)),
    Variant("drc − whole-image streams (regions only)", drop=("effnet", "effnet_tokens", "sog", "clip")),
)


def applicable(variants: Sequence[Variant], streams: Sequence[str]) -> list[Variant]:
    """Variants that make sense for a run with `streams`: each dropped stream present, one stream left."""
    out = []
    for v in variants:
        left = [s for s in streams if s not in v.drop]
        drops = not v.drop or any(s in streams for s in v.drop)
        if drops and left and not ("effnet_tokens" in left and "effnet" not in left):
            out.append(v)
    return out


def run_ablation(featurizer: Featurizer, train_data: SplitData, val_data: SplitData | None,
                 test_data: SplitData, streams: Sequence[str], config: TrainConfig, seeds: Sequence[int],
                 variants: Sequence[Variant] = VARIANTS, model: dict[str, Any] | None = None,
                 log: Callable[[Variant, int, dict], None] | None = None) -> dict[str, dict[str, Any]]:
    """{variant name: `evaluation.aggregate` over seeds of its test figures}."""
    table: dict[str, dict[str, Any]] = {}
    for v in applicable(variants, streams):
        kept = [s for s in streams if s not in v.drop]
        cfg = featurizer.model_config(**{**stream_overrides(kept), **(model or {})})
        runs = []
        for seed in seeds:
            tc = dataclasses.replace(config, loss=v.loss, loss_args=dict(v.loss_args), seed=seed)
            trained, _ = train(cfg, train_data, val_data, tc,
                               log=(lambda row, v=v, s=seed: log(v, s, row)) if log else None)
            runs.append(summary(rank_split(EmbeddingScorer(trained), test_data)))
        table[v.name] = aggregate(runs)
    return table


ORACLE_ROWS = {"target_mode_receptacle_only": ("oracle: receptacle only (ignores the object)", "target"),
               "receptacle_mode_kind_only": ("oracle: receptacle kind only (ignores colour, relations)",
                                             "receptacle")}


def markdown(table: dict[str, dict[str, Any]], oracles: dict[str, Any] | None = None,
             metrics: Sequence[str] = ("R@5", "R@10", "R@20", "MRR")) -> str:
    """One markdown table per protocol; rows = variants (+ reference rows), columns = mode × metric. The
    manifest's oracles (R@10 against the visible set only) fill their mode's R@10 cell."""
    modes = ("target", "receptacle")
    out = []
    for protocol in PROTOCOLS:
        title = "labelled image (paper protocol)" if protocol == "label" else "true visible set"
        out.append(f"**Ground truth: {title}**\n")
        cols = [f"{m[:4]}. {k}" for m in modes for k in metrics]
        out.append("| variant | " + " | ".join(cols) + " |")
        out.append("|" + " --- |" * (len(cols) + 1))
        for name, agg in table.items():
            cells = [fmt(agg[m][protocol][k]) if m in agg else "–" for m in modes for k in metrics]
            out.append(f"| {name} | " + " | ".join(cells) + " |")
        if protocol == "visible" and oracles and oracles.get("recall"):
            for key, value in oracles["recall"].items():
                label, mode = ORACLE_ROWS.get(key, (f"oracle: {key}", ""))
                cells = [f"{value:.3f}" if (m == mode and k == f"R@{oracles.get('k', 10)}") else ""
                         for m in modes for k in metrics]
                out.append(f"| {label} | " + " | ".join(cells) + " |")
        out.append("")
    if not (oracles and oracles.get("recall")):
        out.append("(the dataset manifest has no oracles)")
    return "\n".join(out).rstrip() + "\n"
