"""Dense Labeler: find unlabeled positives for training.

A dataset labels one image per (instruction, mode), but usually several images show the same entity.
The Dense Labeler ranks each world's gallery with a pretrained retriever, keeps the top `top_k` (20 by
default) and asks a verifier (a human, a VLM, a detector, a simulated annotator) about each candidate;
accepted images become that query's unlabeled positives
(`retrieval.train.build_split(..., positives="labeler", labeler_positives=result.accepted)`).

Verifiers are plugins of the `verifier` role (`plugins/roles/verification.py`, chosen by name; built-ins in
`retrieval.plugin`). A verifier gets all candidates of a world in one `verify` call, so one that asks a
remote model can keep several requests in flight; a candidate it cannot judge is not accepted and its
reason is kept in `LabelerResult.errors`. A plain `verifier(instruction, mode, image, score) -> bool`
callable still works (tests, notebooks).
- `score` (default): reads no ground truth. It accepts a candidate whose retriever score reaches the
  `quantile` (default 0.5) of the scores the same retriever gives the split's *labelled* images in that
  mode — the dataset's one annotation per query calibrates how sure "shows it" looks, the role the
  paper's MLLM check plays.
- `vlm`: asks a vision-language model behind an OpenAI-compatible endpoint (`retrieval/vlm.py`).
- `oracle-visibility`: a simulated annotator reading the simulator's visibility; an upper bound
  (retrieval/oracle_visibility.py).

`LabelerResult` stores `top_k` with its candidates and is saved / loaded as one JSON file, so the step that
reads the candidates can never read another cut than the one written (the seed pipeline wrote top-20 and
read top-40). `quality` measures the accepted sets against true visibility.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from plugins.files import atomic_write_json
from plugins.roles.retrieval import Retriever
from plugins.roles.verification import Candidate, Verdict
from plugins.types import MODES, ImageRecord, Mode, Query
from retrieval.data import Dataset, Instruction
from retrieval.text import parse

Verifier = Callable[[Instruction, Mode, ImageRecord, float], bool]
Key = tuple[str, str]  # (instruction id, mode)
SCHEMA = 1
KIND = "fetchcarry-dense-labels"


@dataclass
class LabelerResult:
    top_k: int
    candidates: dict[Key, list[str]] = field(default_factory=dict)
    accepted: dict[Key, list[str]] = field(default_factory=dict)
    errors: dict[Key, dict[str, str]] = field(default_factory=dict)  # image id -> why it was not judged

    def quality(self, truth: Mapping[Key, Iterable[str]]) -> dict[str, float]:
        """Micro precision / recall of the accepted images against `truth` (images truly showing the
        entity), and the recall of the candidate cut itself (the ceiling the verifier can reach)."""
        tp = n_acc = n_true = cand_hit = 0
        for key, true_ids in truth.items():
            true_ids = set(true_ids)
            acc = set(self.accepted.get(key, ()))
            tp += len(acc & true_ids)
            n_acc += len(acc)
            n_true += len(true_ids)
            cand_hit += len(set(self.candidates.get(key, ())) & true_ids)
        return {"precision": tp / n_acc if n_acc else 0.0, "recall": tp / n_true if n_true else 0.0,
                "candidate_recall": cand_hit / n_true if n_true else 0.0, "accepted": n_acc, "true": n_true,
                "unjudged": sum(len(v) for v in self.errors.values())}

    def save(self, path: Path | str) -> None:
        path = Path(path)
        data = {"schema": SCHEMA, "kind": KIND, "top_k": self.top_k,
                "entries": [{"instruction": i, "mode": m, "candidates": self.candidates[(i, m)],
                             "accepted": self.accepted.get((i, m), []), "errors": self.errors.get((i, m), {})}
                            for i, m in self.candidates]}
        atomic_write_json(path, data)

    @classmethod
    def load(cls, path: Path | str, top_k: int | None = None) -> LabelerResult:
        """Read a result; with `top_k`, insist that it is the cut that was written."""
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"{path}: unreadable dense labels ({exc})") from None
        if not (isinstance(data, dict) and data.get("kind") == KIND and data.get("schema") == SCHEMA):
            raise ValueError(f"{path}: not a schema-{SCHEMA} dense-label file")
        if top_k is not None and data["top_k"] != top_k:
            raise ValueError(f"{path}: written with top_k={data['top_k']}, asked for top_k={top_k}")
        res = cls(int(data["top_k"]))
        for e in data["entries"]:
            res.candidates[(e["instruction"], e["mode"])] = list(e["candidates"])
            res.accepted[(e["instruction"], e["mode"])] = list(e["accepted"])
            if e.get("errors"):
                res.errors[(e["instruction"], e["mode"])] = dict(e["errors"])
        return res


def dense_label(retriever: Retriever, images: Sequence[ImageRecord], instructions: Sequence[Instruction],
                verifier, top_k: int = 20, result: LabelerResult | None = None) -> LabelerResult:
    """Label one world (its gallery `images` and `instructions`); pass `result` to accumulate worlds.
    `verifier`: a `verifier`-role object (has `verify`) or a plain `(instruction, mode, image, score)` callable."""
    result = result or LabelerResult(top_k)
    if result.top_k != top_k:
        raise ValueError(f"accumulating top_k={top_k} into a result of top_k={result.top_k}")
    by_id = {im.image_id: im for im in images}
    queries = [Query(ins.instruction, mode, ins.phrase(mode)) for ins in instructions for mode in MODES]
    if not queries:
        return result
    rankings = retriever.rank(queries, [im.without_ground_truth() for im in images], top_k)
    keys = [(ins, mode) for ins in instructions for mode in MODES]
    candidates: list[Candidate] = []
    for (ins, mode), ranking in zip(keys, rankings, strict=True):
        result.candidates[(ins.id, mode)] = ranking.image_ids()
        result.accepted[(ins.id, mode)] = []
        result.errors.pop((ins.id, mode), None)
        phrase = ins.phrase(mode) or parse(ins.instruction).phrase(mode)
        candidates += [Candidate(ins, mode, phrase, by_id[r.image_id], r.score) for r in ranking.items]
    for c, verdict in zip(candidates, _verdicts(verifier, candidates), strict=True):
        key = (c.instruction.id, c.mode)
        if verdict.accepted:
            result.accepted[key].append(c.image.image_id)
        elif verdict.error:
            result.errors.setdefault(key, {})[c.image.image_id] = verdict.error
    return result


def _verdicts(verifier, candidates: list[Candidate]) -> list[Verdict]:
    if not hasattr(verifier, "verify"):
        return [Verdict(bool(verifier(c.instruction, c.mode, c.image, c.score))) for c in candidates]
    verdicts = list(verifier.verify(candidates)) if candidates else []
    if len(verdicts) != len(candidates) or not all(isinstance(v, Verdict) for v in verdicts):
        raise TypeError(f"verifier {getattr(verifier, 'version', verifier)!r} broke its contract: "
                        f"{len(verdicts)} verdicts for {len(candidates)} candidates")
    return verdicts


@dataclass(frozen=True)
class ScoreVerifier:
    """Accepts a candidate whose score reaches its mode's threshold (see the module docstring)."""

    thresholds: dict[str, float]

    def __call__(self, instruction: Instruction, mode: Mode, image: ImageRecord, score: float) -> bool:
        return score >= self.thresholds[mode]


def label_scores(retriever: Retriever, dataset: Dataset, split: str) -> dict[str, list[float]]:
    """Per mode, the retriever's score of each query's labelled image over its own world's gallery."""
    out: dict[str, list[float]] = {m: [] for m in MODES}
    for world in dataset.worlds(split):
        images = _gallery(world)
        queries = [(ins, m) for ins in world.instructions for m in MODES if ins.label_image(m)]
        if not queries:
            continue
        rankings = retriever.rank([Query(ins.instruction, m, ins.phrase(m)) for ins, m in queries], images,
                                  len(images))
        for (ins, m), ranking in zip(queries, rankings, strict=True):
            scores = {r.image_id: r.score for r in ranking.items}
            if ins.label_image(m) in scores:
                out[m].append(scores[ins.label_image(m)])
    return out


def score_verifier(retriever: Retriever, dataset: Dataset, split: str, quantile: float = 0.5) -> ScoreVerifier:
    scores = label_scores(retriever, dataset, split)
    if not all(scores.values()):
        raise ValueError(f"split {split!r}: no labelled image to calibrate the score verifier on")
    return ScoreVerifier({m: float(np.quantile(v, quantile)) for m, v in scores.items()})


class ScoreThresholdVerifier:
    """The `score` verifier plugin: `ScoreVerifier` calibrated on the split it labels."""

    version = "score-1"

    def __init__(self, quantile: float = 0.5):
        if not 0.0 <= quantile <= 1.0:
            raise ValueError(f"verifier score: quantile must be in [0, 1], got {quantile}")
        self.quantile = quantile
        self.check: ScoreVerifier | None = None

    def calibrate(self, retriever: Retriever, dataset: Dataset, split: str) -> None:
        self.check = score_verifier(retriever, dataset, split, self.quantile)

    def verify(self, candidates: Sequence[Candidate]) -> list[Verdict]:
        if self.check is None:
            raise RuntimeError("verifier score: calibrate() first")
        return [Verdict(self.check(c.instruction, c.mode, c.image, c.score)) for c in candidates]


def make_verifier(name: str, config: dict | None = None):
    """The `verifier` plugin `name` from the registry (PluginError, a ValueError, for an unknown name)."""
    from plugins import Registry

    return Registry().create("verifier", name, config or {})


def _gallery(world) -> list[ImageRecord]:
    return [dataclasses.replace(r, path=str(world.image_path(r)), visible={}, bbox={}) for r in world.images]


def label_split(dataset: Dataset, split: str, retriever: Retriever, top_k: int = 20,
                verifier="score", verifier_config: dict | None = None) -> tuple[LabelerResult, dict[str, float]]:
    """Dense-label every world of a dataset split with `verifier` (a `verifier` plugin name, or an object
    of that role); (result, its `quality` against true visibility — scoring only, after the fact)."""
    check = make_verifier(verifier, verifier_config) if isinstance(verifier, str) else verifier
    if hasattr(check, "calibrate"):
        check.calibrate(retriever, dataset, split)
    result = LabelerResult(top_k)
    truth: dict[Key, list[str]] = {}
    for world in dataset.worlds(split):
        dense_label(retriever, _gallery(world), world.instructions, check, top_k, result)
        for ins in world.instructions:
            for mode in MODES:
                truth[(ins.id, mode)] = list(ins.images(mode))
    return result, result.quality(truth)
