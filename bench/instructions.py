"""Text statistics of generated instructions over many worlds, specs only (no rendering), and the phrase
extractor's accuracy on them.

    PYTHONPATH=. .venv/bin/python -m bench.instructions [--envs 600] [--seed 0]

Every entity counts as visible (a rendered dataset drops the ones no image truly shows)."""

from __future__ import annotations

import argparse
import json

from plugins.types import Exploration, ImageRecord, Pose2D
from retrieval.text import score
from worlds.dataset import world_seed
from worlds.generator import generate
from worlds.instructions import make_instructions, text_stats


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, default=600)
    ap.add_argument("--seed", type=int, default=0, help="dataset seed (world seeds as worlds/dataset.py)")
    args = ap.parse_args()
    docs = []
    for i in range(args.envs):
        s = world_seed(args.seed, i)
        spec = generate(s, f"w{s:06d}")
        ex = Exploration(spec.world_id, (ImageRecord("im0", "images/im0.png", Pose2D(0, 0, 0),
                                                     visible={e: 500 for e in spec.entity_ids()}),))
        docs.append(make_instructions(spec, ex, s))
    cases = [{"instruction": i["instruction"], "target": i["target_phrase"], "receptacle": i["receptacle_phrase"]}
             for d in docs for i in d["instructions"]]
    print(json.dumps({"text_stats": text_stats(docs), "extractor": score(cases)}, indent=1))


if __name__ == "__main__":
    main()
