"""Ranking metrics: Recall@K and MRR, macro-averaged over environments.

Protocol (RelaX-Former's): for one instruction, Recall@K is the share of its ground-truth images that
appear within the first K of its ranking; these are averaged over the instructions of an environment, and
the environment means are averaged (macro), so a large environment does not dominate. MRR uses the rank of
the best-ranked ground-truth image (0 when none is ranked at all), averaged the same way.

Unlike the seed code, an environment without any scorable sample (no instruction, or only instructions
without ground-truth images) is skipped instead of entering the mean as 0; it is listed in `skipped`.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Collection, Iterable, Sequence
from dataclasses import dataclass, field


def recall_at_k(ranked: Sequence[str], relevant: Collection[str], k: int) -> float:
    """Share of `relevant` found in `ranked[:k]`; a relevant image missing from `ranked` counts as not found.

    The project's one Recall@K (worlds.oracles scores its oracles with it too). An instruction without any
    ground-truth image has no recall: this raises ValueError rather than return 0 (which would pull a mean
    down) or NaN (which would poison it silently). Aggregators leave such instructions out before calling:
    `evaluate` drops them and lists an environment left with none in `Report.skipped`;
    `worlds.oracles.world_oracle_recalls` drops them from its per-world mean."""
    if k < 1:
        raise ValueError(f"k must be ≥ 1, got {k}")
    relevant = set(relevant)
    if not relevant:
        raise ValueError("recall is undefined without ground-truth images")
    return len(relevant.intersection(ranked[:k])) / len(relevant)


def reciprocal_rank(ranked: Sequence[str], relevant: Collection[str]) -> float:
    """1 / (1-based rank of the best-ranked relevant image); 0.0 when none is ranked."""
    relevant = set(relevant)
    for rank, image_id in enumerate(ranked, start=1):
        if image_id in relevant:
            return 1.0 / rank
    return 0.0


@dataclass(frozen=True)
class Sample:
    """One instruction (in one mode) in one environment: its ranking and its ground-truth images."""

    environment: str
    ranked: Sequence[str]
    relevant: Collection[str]


@dataclass
class Report:
    """Macro-averaged figures plus the per-environment ones they came from."""

    recall: dict[int, float]
    mrr: float
    per_environment: dict[str, dict[str, float]] = field(default_factory=dict)
    n_samples: int = 0
    skipped: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        out = {f"R@{k}": v for k, v in self.recall.items()}
        out.update(MRR=self.mrr, n_samples=self.n_samples, n_environments=len(self.per_environment),
                   skipped=list(self.skipped))
        return out


def evaluate(samples: Iterable[Sample], ks: Sequence[int] = (1, 5, 10, 20),
             environments: Iterable[str] = ()) -> Report:
    """Macro Recall@K for each K in `ks`, and macro MRR.

    `environments` may name environments expected to appear; those (and any seen only with samples
    lacking ground truth) are reported in `skipped` when they contribute nothing. Raises ValueError when
    no environment has a scorable sample.
    """
    per_env: dict[str, list[Sample]] = defaultdict(list)
    seen = dict.fromkeys(environments)
    for s in samples:
        seen.setdefault(s.environment)
        if set(s.relevant):
            per_env[s.environment].append(s)
    skipped = [env for env in seen if env not in per_env]
    if not per_env:
        raise ValueError("no environment has a sample with ground-truth images")
    table: dict[str, dict[str, float]] = {}
    for env, group in per_env.items():
        row = {f"R@{k}": sum(recall_at_k(s.ranked, s.relevant, k) for s in group) / len(group) for k in ks}
        row["MRR"] = sum(reciprocal_rank(s.ranked, s.relevant) for s in group) / len(group)
        row["n"] = len(group)
        table[env] = row
    n_env = len(table)
    return Report(
        recall={k: sum(r[f"R@{k}"] for r in table.values()) / n_env for k in ks},
        mrr=sum(r["MRR"] for r in table.values()) / n_env,
        per_environment=table,
        n_samples=sum(len(g) for g in per_env.values()),
        skipped=skipped,
    )
