"""Test-split evaluation of any ranker, under two ground-truth protocols, aggregated over seeds.

Why two protocols: the dataset labels one image per (instruction, mode) — the view where the entity is
most visible — as the paper's annotators did; but several views usually show it. `label` scores against the
single labelled image (the paper's protocol, comparable to its tables); `visible` against every image that
truly shows the entity (the simulator's visibility, the set a robot would be happy with). A ranker that puts
another true view first is punished by `label` and not by `visible`.

A ranker is a `Scorer`: given a split's tensors, the samples of one world and that world's images, it
returns a score matrix. `EmbeddingScorer` wraps anything with `embed_images` / `embed_queries` (the
RelaXFormer model, `ZeroShotClip`); `RandomScorer` is the chance reference. Names of the baselines a CLI
may offer next to checkpoint directories are looked up in `BASELINES`.

Metrics are `retrieval.metrics` (macro over environments, empty environments skipped).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import torch
import torch.nn.functional as F

from plugins.types import MODES
from retrieval.clip_train import clip_spec
from retrieval.data import Dataset
from retrieval.features import FeatureSpec, take
from retrieval.metrics import Report, Sample, evaluate
from retrieval.model import Gallery
from retrieval.train import SplitData

PROTOCOLS = ("label", "visible")
KS = (5, 10, 20)


class Scorer(Protocol):
    def scores(self, data: SplitData, samples: list[int], images: list[int]) -> torch.Tensor:
        """[len(samples), len(images)] scores, higher = better."""


class EmbeddingScorer:
    """Scores as cosines of `embedder.embed_queries` and `embedder.embed_images` (computed once per split,
    in chunks)."""

    def __init__(self, embedder: Any, chunk: int = 512):
        self.embedder, self.chunk = embedder, chunk
        self._memo: tuple[int, torch.Tensor, torch.Tensor] | None = None

    @torch.no_grad()
    def _embed(self, data: SplitData) -> tuple[torch.Tensor, torch.Tensor]:
        if self._memo is None or self._memo[0] != id(data):
            if hasattr(self.embedder, "eval"):
                self.embedder.eval()
            c = self.chunk
            if hasattr(self.embedder, "embed_split"):
                img = self.embedder.embed_split(data.image_feats, len(data.image_ids), c)
            else:
                img = Gallery.cat([Gallery(self.embedder.embed_images(take(data.image_feats, slice(s, s + c))))
                                   for s in range(0, len(data.image_ids), c)])
            txt = torch.cat([self.embedder.embed_queries(take(data.text_feats, slice(s, s + c)))
                             for s in range(0, len(data), c)])
            self._memo = (id(data), img, txt)
        return self._memo[1], self._memo[2]

    def scores(self, data, samples, images):
        img, txt = self._embed(data)
        mix = self.embedder.mix() if hasattr(self.embedder, "mix") else None
        return img.take(images).scores(txt[samples], data.text_feats["mode"][samples], mix)


class ZeroShotClip:
    """open_clip zero-shot: cosine of the mode phrase's text embedding and the image embedding — what the
    `clip` retriever computes, read from a split built with `FeatureSpec(clip=..., clip_text=True)`."""

    def eval(self) -> ZeroShotClip:
        return self

    def embed_images(self, feats: dict[str, torch.Tensor]) -> torch.Tensor:
        return F.normalize(feats["clip"].float(), dim=-1)

    def embed_queries(self, feats: dict[str, torch.Tensor]) -> torch.Tensor:
        return F.normalize(feats["clip/phrase"].float(), dim=-1)


class RandomScorer:
    """Uniform random rankings (chance), reproducible from `seed`."""

    def __init__(self, seed: int = 0):
        self.gen = torch.Generator().manual_seed(seed)

    def scores(self, data, samples, images):
        return torch.rand(len(samples), len(images), generator=self.gen)


@dataclass
class Rankings:
    """Per sample of a split: its ranked gallery (image indices into `data.image_ids`), best first."""

    data: SplitData
    ranked: dict[int, list[int]] = field(default_factory=dict)

    def report(self, mode: str, protocol: str, ks: Sequence[int] = KS) -> Report:
        """Macro Recall@K / MRR over the samples of `mode` against `protocol`'s ground truth."""
        if protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {PROTOCOLS}, got {protocol!r}")
        d = self.data
        samples = []
        for i, order in self.ranked.items():
            if d.keys[i][1] != mode:
                continue
            truth = {int(d.label[i])} if protocol == "label" else set(d.relevant[i])
            samples.append(Sample(d.world[i], [d.image_ids[j] for j in order], {d.image_ids[j] for j in truth}))
        return evaluate(samples, ks=ks, environments=d.world_images)

    def modes(self) -> list[str]:
        present = {self.data.keys[i][1] for i in self.ranked}
        return [m for m in MODES if m in present]


def rank_split(scorer: Scorer, data: SplitData) -> Rankings:
    """Rank every sample over its own world's gallery."""
    out = Rankings(data)
    by_world: dict[str, list[int]] = {}
    for i, w in enumerate(data.world):
        by_world.setdefault(w, []).append(i)
    for world, members in by_world.items():
        images = data.world_images[world]
        order = scorer.scores(data, members, images).argsort(dim=1, descending=True)
        for row, i in enumerate(members):
            out.ranked[i] = [images[j] for j in order[row].tolist()]
    return out


def summary(rankings: Rankings, ks: Sequence[int] = KS) -> dict[str, dict[str, dict[str, float]]]:
    """{mode: {protocol: {"R@5": .., "R@10": .., "R@20": .., "MRR": ..}}} of one run."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for mode in rankings.modes():
        out[mode] = {}
        for protocol in PROTOCOLS:
            rep = rankings.report(mode, protocol, ks)
            out[mode][protocol] = {**{f"R@{k}": rep.recall[k] for k in ks}, "MRR": rep.mrr}
    return out


def curve(rankings: Rankings, mode: str, protocol: str, k_max: int = 40) -> list[float]:
    """Macro Recall@K for K = 1..k_max."""
    rep = rankings.report(mode, protocol, ks=range(1, k_max + 1))
    return [rep.recall[k] for k in range(1, k_max + 1)]


def aggregate(runs: Sequence[dict[str, dict[str, dict[str, float]]]]) -> dict[str, Any]:
    """Mean and (population) std over runs of `summary` dicts: {mode: {protocol: {metric: {mean, std, n}}}}."""
    if not runs:
        raise ValueError("nothing to aggregate")
    out: dict[str, Any] = {}
    for mode, protocols in runs[0].items():
        out[mode] = {}
        for protocol, metrics in protocols.items():
            out[mode][protocol] = {}
            for metric in metrics:
                vals = [r[mode][protocol][metric] for r in runs]
                mean = sum(vals) / len(vals)
                std = math.sqrt(sum((v - mean) ** 2 for v in vals) / len(vals))
                out[mode][protocol][metric] = {"mean": mean, "std": std, "n": len(vals)}
    return out


def fmt(cell: dict[str, float]) -> str:
    """'0.812 ± 0.013' (just the mean for one run)."""
    return f"{cell['mean']:.3f}" if cell["n"] == 1 else f"{cell['mean']:.3f} ± {cell['std']:.3f}"


def markdown_table(agg: dict[str, Any], metrics: Sequence[str] = ("R@5", "R@10", "R@20", "MRR")) -> str:
    """One row per (mode, protocol) of an `aggregate` result."""
    lines = ["| mode | protocol | " + " | ".join(metrics) + " |", "|" + " --- |" * (len(metrics) + 2)]
    for mode, protocols in agg.items():
        for protocol, cells in protocols.items():
            lines.append(f"| {mode} | {protocol} | " + " | ".join(fmt(cells[m]) for m in metrics) + " |")
    return "\n".join(lines)


def clip_baseline_spec(clip_weights: Path | None, clip_arch: str, seed: int, threads: int | None) -> FeatureSpec:
    """Only the open_clip towers: trained weights from `fetchcarry train clip`, else `clip_arch` randomly
    initialised from `seed`."""
    clip = clip_spec(clip_weights) if clip_weights else {"arch": clip_arch, "seed": seed}
    return FeatureSpec(clip=clip, clip_text=True, effnet=None, sog=False, minilm=False, threads=threads)


def text_only_spec(clip_weights: Path | None, clip_arch: str, seed: int, threads: int | None) -> FeatureSpec:
    """No image encoder at all (MiniLM only: a split still needs its query rows)."""
    return FeatureSpec(clip=None, effnet=None, sog=False, minilm=True, threads=threads)


def example_rows(dataset: Dataset, split: str, rankings: Rankings, n: int, k: int = 5,
                 ) -> list[tuple[str, list[tuple[Path, str]]]]:
    """Rows for `figures.topk_grid_png`: the first `n` instructions of the split (spread over its worlds),
    each mode's top-k marked positive (the labelled image) / unlabeled (another true view) / negative."""
    d = rankings.data
    paths: dict[str, Path] = {}
    for world in dataset.worlds(split):
        for rec in world.images:
            paths[rec.image_id] = world.image_path(rec)
    by_world: dict[str, list[int]] = {}
    for i in sorted(rankings.ranked):
        by_world.setdefault(d.world[i], []).append(i)
    chosen: list[int] = []
    queues = [list(v) for v in by_world.values()]
    while len({d.keys[i][0] for i in chosen}) < n and any(queues):
        for q in queues:
            if q and len({d.keys[i][0] for i in chosen}) < n:
                ins = d.keys[q[0]][0]
                chosen += [i for i in q if d.keys[i][0] == ins]
                q[:] = [i for i in q if d.keys[i][0] != ins]
    texts = {ins.id: ins.instruction for w in dataset.worlds(split) for ins in w.instructions}
    rows = []
    for i in chosen:
        ins_id, mode = d.keys[i]
        items = []
        for j in rankings.ranked[i][:k]:
            status = "positive" if j == int(d.label[i]) else "unlabeled" if j in d.relevant[i] else "negative"
            items.append((paths[d.image_ids[j]], status))
        rows.append((f"[{mode}] {texts.get(ins_id, ins_id)}", items))
    return rows


@dataclass(frozen=True)
class Baseline:
    """A ranker offered by name next to checkpoint directories: the features its split needs
    (`spec(clip_weights, clip_arch, seed, threads)`), its scorer per seed, and whether it reads clip
    weights (then one run: trained weights leave nothing random to average)."""

    spec: Callable[[Path | None, str, int, int | None], FeatureSpec]
    scorer: Callable[[int], Scorer]
    uses_clip_weights: bool = False


BASELINES: dict[str, Baseline] = {
    "clip": Baseline(clip_baseline_spec, lambda seed: EmbeddingScorer(ZeroShotClip()), uses_clip_weights=True),
    "random": Baseline(text_only_spec, RandomScorer),
}
