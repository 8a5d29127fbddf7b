"""What the Dense Labeler's precision and recall would be with a verifier of a given accuracy.

Run:  PYTHONPATH=. python -m bench.labeler_accuracy [--quick] [--seeds 3]

Why: a VLM verifier (`vlm`) is only worth its requests if it is accurate enough; this says how accurate.
Pure computation on synthetic galleries, through the project's own `dense_label` and
`LabelerResult.quality`: per world, `IMAGES` images and `INSTRUCTIONS` instructions, each mode's entity truly
visible in 2–8 random images; a ranker double scores a true image N(d, 1) and any other N(0, 1) (d = 0.5: a
weak ranker, d = 2: a strong one), the labeler keeps its top 20; a simulated verifier gives the right answer
with probability `accuracy` on every candidate, independently (symmetric errors). Printed per ranker: the
share of true images among the candidates (= the precision of accepting all of them), the candidate recall
(the ceiling), and per accuracy the measured precision / recall (mean ± std over seeds) next to the closed
form: precision = a·t / (a·t + (1 − a)(1 − t)), recall = a · candidate recall (t = true share).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from bench.figures import Figure
from plugins.roles.verification import Verdict
from plugins.types import ImageRecord, Pose2D, Ranked, Ranking
from retrieval.data import Instruction
from retrieval.labeler import LabelerResult, dense_label

IMAGES, INSTRUCTIONS, TOP_K = 60, 10, 20
ACCURACIES = (0.6, 0.7, 0.8, 0.9, 0.95, 0.99, 1.0)
FIGURE_ACCURACIES = (0.7, 0.9, 0.99)  # the rows `make bench` reports
RANKERS = {"weak ranker (d=0.5)": 0.5, "strong ranker (d=2)": 2.0}


class GaussianRanker:
    """Test double: a true image scores N(d, 1), any other N(0, 1) (fixed per world by the seed)."""

    def __init__(self, truth: dict[tuple[str, str], set[str]], d: float, rng: np.random.Generator):
        self.truth, self.d, self.rng = truth, d, rng

    def rank(self, queries, images, k):
        out = []
        for q in queries:
            shows = self.truth[(q.instruction, q.mode)]
            scores = self.rng.normal(size=len(images)) + self.d * np.array([im.image_id in shows for im in images])
            best = np.argsort(-scores)[:k]
            out.append(Ranking(q.mode, tuple(Ranked(images[i].image_id, float(scores[i])) for i in best)))
        return out


class NoisyOracle:
    """A verifier right with probability `accuracy` on each candidate (reads the truth, then errs)."""

    version = "noisy-oracle"

    def __init__(self, accuracy: float, rng: np.random.Generator):
        self.accuracy, self.rng = accuracy, rng

    def verify(self, candidates):
        right = self.rng.random(len(candidates)) < self.accuracy
        return [Verdict(bool((c.image.image_id in c.instruction.images(c.mode)) == r))
                for c, r in zip(candidates, right, strict=True)]


def world(w: int, rng: np.random.Generator):
    images = [ImageRecord(f"w{w}-i{i}", f"w{w}/{i}.png", Pose2D(0, 0, 0)) for i in range(IMAGES)]
    instructions = []
    for n in range(INSTRUCTIONS):
        sets = [tuple(f"w{w}-i{i}" for i in rng.choice(IMAGES, rng.integers(2, 9), replace=False))
                for _ in range(2)]
        instructions.append(Instruction(f"w{w}-q{n}", f"bring the mug {w} {n} to the table {w} {n}", f"o{n}", f"r{n}",
                                        target_phrase=f"mug {n}", receptacle_phrase=f"table {n}",
                                        target_images=sets[0], receptacle_images=sets[1]))
    return images, instructions


def measure(d: float, accuracy: float, worlds: int, seed: int) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    result, truth = LabelerResult(TOP_K), {}
    for w in range(worlds):
        images, instructions = world(w, rng)
        shows = {(i.instruction, m): set(i.images(m)) for i in instructions for m in ("target", "receptacle")}
        dense_label(GaussianRanker(shows, d, rng), images, instructions, NoisyOracle(accuracy, rng), TOP_K, result)
        truth.update({(i.id, m): i.images(m) for i in instructions for m in ("target", "receptacle")})
    q = result.quality(truth)
    n_cand = sum(len(c) for c in result.candidates.values())
    q["true_share"] = q["candidate_recall"] * q["true"] / n_cand
    q["accepted_per_query"] = q["accepted"] / len(result.candidates)
    return q


def table(worlds: int, seeds: int) -> tuple[list[str], list[Figure]]:
    lines, figures = [], []
    for ranker, d in RANKERS.items():
        rows = {a: [measure(d, a, worlds, s) for s in range(seeds)] for a in ACCURACIES}
        t = float(np.mean([r["true_share"] for r in rows[1.0]]))
        cr = float(np.mean([r["candidate_recall"] for r in rows[1.0]]))
        lines += [f"{ranker}: top {TOP_K} of {IMAGES} images, {worlds * INSTRUCTIONS * 2} queries × {seeds} seeds; "
                  f"true share of candidates t = {t:.3f} (precision of accepting all), candidate recall {cr:.3f}",
                  "", "| verifier accuracy | precision | recall | closed-form precision / recall "
                  "| accepted per query |", "|---|---|---|---|---|"]
        for a, rs in rows.items():
            p, r = np.array([x["precision"] for x in rs]), np.array([x["recall"] for x in rs])
            cp = a * t / (a * t + (1 - a) * (1 - t))
            acc = np.mean([x["accepted_per_query"] for x in rs])
            lines.append(f"| {a:.2f} | {p.mean():.3f} ± {p.std():.3f} | {r.mean():.3f} ± {r.std():.3f} | "
                         f"{cp:.3f} / {a * cr:.3f} | {acc:.1f} |")
            if a not in FIGURE_ACCURACIES:
                continue
            figures += [Figure("labeler_accuracy", f"{ranker} precision @ verifier accuracy {a:g}", float(p.mean()),
                               "", "Dense Labeler precision vs true visibility, synthetic galleries"),
                        Figure("labeler_accuracy", f"{ranker} recall @ verifier accuracy {a:g}", float(r.mean()),
                               "", "Dense Labeler recall vs true visibility, synthetic galleries")]
        lines.append("")
    return lines, figures


def run(quick: bool = False, smoke: bool = False) -> list[Figure]:
    if smoke:
        return table(1, 1)[1]
    return table(10 if quick else 50, 2 if quick else 3)[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--worlds", type=int, default=50)
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()
    t0 = time.perf_counter()
    lines, _ = table(10 if args.quick else args.worlds, 2 if args.quick else args.seeds)
    print("\n".join(lines))
    print(f"({time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
