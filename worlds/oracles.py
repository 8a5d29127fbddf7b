"""Two oracles that ignore part of the referring expression.

Why: the benchmark must be hard enough that recall means something. If an oracle that ignores the object
(target mode: it ranks images only by whether they show the receptacle the target stands on) or one that
ignores colour, material and relations (receptacle mode: it ranks only by whether they show any receptacle
of the same kind) reaches a high R@10, then R@10 is nearly free. `dataset build` reports both on the test
split; the generator and explorer defaults are tuned so both stay <= 0.5.

Recall@K is `retrieval.metrics.recall_at_k` (the project's one): per instruction, the share of its
ground-truth images (the full visible set) ranked within the top K of its world's gallery. Instructions
without ground-truth images are left out (that function raises on them); the rest are averaged over a world,
then over worlds (macro; worlds with no such instruction are left out). Oracle scores are 0/1, so ties are
broken by a fixed random order: a permutation of the gallery drawn from
`numpy.random.default_rng(tie_seed(seed, instruction_id))`.
"""

from __future__ import annotations

import hashlib

import numpy as np

from plugins.types import Exploration
from retrieval.metrics import recall_at_k
from worlds.instructions import RECEPTACLE_MIN_PIXELS
from worlds.spec import WorldSpec


def tie_seed(seed: int, instruction_id: str) -> int:
    return int(hashlib.sha256(f"{seed}:{instruction_id}".encode()).hexdigest()[:12], 16)


def rank_by_score(image_ids: list[str], scores: list[float], seed: int, instruction_id: str) -> list[str]:
    """Best first; equal scores in a fixed random order."""
    rng = np.random.default_rng(tie_seed(seed, instruction_id))
    tiebreak = rng.permutation(len(image_ids))
    order = sorted(range(len(image_ids)), key=lambda i: (-scores[i], tiebreak[i]))
    return [image_ids[i] for i in order]


def receptacle_of_target_oracle(spec: WorldSpec, exploration: Exploration, instruction: dict) -> list[float]:
    """Target mode, ignoring the object: 1 for images showing the receptacle the target stands on."""
    on = spec.object(instruction["target_id"]).on
    return [float(im.visible.get(on, 0) >= RECEPTACLE_MIN_PIXELS) for im in exploration.images]


def same_kind_oracle(spec: WorldSpec, exploration: Exploration, instruction: dict) -> list[float]:
    """Receptacle mode, ignoring colour, material and relations: 1 for images showing any receptacle of the
    destination's kind."""
    kind = spec.receptacle(instruction["receptacle_id"]).kind
    same = [r.id for r in spec.receptacles if r.kind == kind]
    return [float(any(im.visible.get(r, 0) >= RECEPTACLE_MIN_PIXELS for r in same))
            for im in exploration.images]


# oracle name -> (mode, scorer); the report lists them all, no branching on names.
ORACLES = {
    "target_mode_receptacle_only": ("target", receptacle_of_target_oracle),
    "receptacle_mode_kind_only": ("receptacle", same_kind_oracle),
}


def world_oracle_recalls(spec: WorldSpec, exploration: Exploration, instructions: list[dict], seed: int,
                         k: int = 10) -> dict[str, float]:
    """Mean R@k of each oracle over one world's instructions that have ground-truth images in its mode (NaN
    when there are none)."""
    ids = [im.image_id for im in exploration.images]
    out = {}
    for name, (mode, scorer) in ORACLES.items():
        values = []
        for ins in instructions:
            truth = set(ins[f"{mode}_images"])
            if not truth:
                continue  # recall is undefined without ground truth (retrieval.metrics.recall_at_k)
            ranked = rank_by_score(ids, scorer(spec, exploration, ins), seed, f"{name}:{ins['id']}")
            values.append(recall_at_k(ranked, truth, k))
        out[name] = float(np.mean(values)) if values else float("nan")
    return out


def macro(per_world: list[dict[str, float]]) -> dict[str, float]:
    """Average each oracle's per-world recall over worlds that had instructions."""
    names = {n for d in per_world for n in d}
    out = {}
    for n in sorted(names):
        vals = [d[n] for d in per_world if n in d and not np.isnan(d[n])]
        out[n] = float(np.mean(vals)) if vals else float("nan")
    return out
