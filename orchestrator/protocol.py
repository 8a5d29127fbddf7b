"""The paper's episode protocol (`fetchcarry eval episodes --protocol paper`): setups × repeated episodes.

RelaX-Former's physical evaluation runs 20 setups (environment, target, receptacle) five times each, top-K
10, and counts each phase only where it was attempted: a grasp only after a selected target image that
truly shows the target, a placement only after a held grasp and a found receptacle (`orchestrator.report`
computes the rates that way). A wrong selection does not stop an episode (the robot grasps what the chosen
image shows and the world scores it, as "wrong object" where it took another object), but such a grasp or
placement is no attempt of these columns: the episode counts in overall SR only (as a failure unless the
world scores the task done), and in the report's `grasps_after_wrong_target` /
`places_after_wrong_receptacle`. The protocol's episodes all have ids.

Here the five episodes of a setup are the dataset's instruction and four rewordings of it
(`worlds.instructions.rephrase`: same referring expressions, other sentence shapes and synonyms), as five
people would ask for the same task; the simulator itself is deterministic, so repeating the same sentence
would repeat the same episode.

Setups are drawn from the split's instructions round-robin over its worlds (seeded), so 20 setups come
from as many homes as the split has, up to 20.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from orchestrator.batch import SPEC_SCHEMA, read_dataset_episodes
from orchestrator.episode import SpecError

PROTOCOLS = ("paper",)
PAPER_SETUPS = 20
PAPER_REPEATS = 5
PAPER_K = 10
# The paper's columns: share of episodes (or of attempts) in which each phase succeeded; the attempts are
# conditional on a right selection (see the module docstring for a wrong one).
COLUMNS = (("target retrieval (top-K)", "target_in_topk"), ("receptacle retrieval (top-K)", "receptacle_in_topk"),
           ("grasp", "grasp_success"), ("place", "place_success"), ("overall SR", "success_rate"))


def choose_setups(episodes: list[dict[str, Any]], setups: int, seed: int) -> list[dict[str, Any]]:
    """`setups` episodes of distinct (world, target, receptacle), spread round-robin over the worlds."""
    rng = np.random.default_rng(seed)
    by_world: dict[str, list[dict[str, Any]]] = {}
    for ep in episodes:
        by_world.setdefault(ep["world_id"], []).append(ep)
    worlds = sorted(by_world)
    rng.shuffle(worlds)
    queues = {w: [by_world[w][i] for i in rng.permutation(len(by_world[w]))] for w in worlds}
    chosen, seen = [], set()
    while len(chosen) < setups and any(queues.values()):
        for w in worlds:
            while queues[w] and len(chosen) < setups:
                ep = queues[w].pop(0)
                key = (w, ep["target"], ep["receptacle"])
                if key not in seen:
                    seen.add(key)
                    chosen.append(ep)
                    break
    return chosen


def paper_batch(dataset: Path, split: str, setups: int = PAPER_SETUPS, repeats: int = PAPER_REPEATS,
                seed: int = 0, max_target_width: float | None = None) -> dict[str, Any]:
    """A batch spec: `setups` setups of `split`, each as `repeats` episodes (the instruction, then
    `repeats - 1` rewordings). "skipped" counts instructions left out for the gripper (see
    `read_dataset_episodes`)."""
    from worlds.instructions import rephrase
    from worlds.spec import WorldSpec

    if setups < 1 or repeats < 1:
        raise SpecError("--setups and --repeats must be >= 1")
    pool = read_dataset_episodes(dataset, split, None, max_target_width)
    if not pool["episodes"]:
        raise SpecError(f"dataset {dataset} split {split!r} has no instruction to run")
    chosen = choose_setups(pool["episodes"], setups, seed)
    specs: dict[str, WorldSpec] = {}
    items: dict[str, dict[str, dict[str, Any]]] = {}
    episodes = []
    for n, ep in enumerate(chosen):
        world = ep["world_id"]
        if world not in specs:
            root = Path(dataset) / "worlds" / world
            specs[world] = WorldSpec.from_json((root / "world.json").read_text())
            items[world] = {f"{world}-{i['id']}": i for i in json.loads((root / "instructions.json").read_text())
                            ["instructions"]}
        item = items[world][ep["id"]]
        for r in range(repeats):
            try:
                text = ep["instruction"] if r == 0 else rephrase(specs[world], item, seed * 1_000_003 + n * 101 + r)
            except ValueError as exc:  # instructions.json edited or from another world
                raise SpecError(f"dataset {dataset}: {exc}") from None
            episodes.append({**ep, "id": f"{ep['id']}-r{r}", "instruction": text, "setup": n})
    return {"schema": SPEC_SCHEMA, "episodes": episodes, "skipped": pool["skipped"], "k": PAPER_K,
            "setups": len(chosen), "repeats": repeats}


def paper_rows(summary: dict[str, Any]) -> list[tuple[str, float | None, str]]:
    """(column, rate, what it is counted over) in the paper's order, from `report.summarize`: grasp attempts
    follow a selected image that shows the target, place attempts a held grasp and a selected image that
    shows the receptacle; overall SR is over the scored episodes (all of a protocol batch)."""
    episodes = summary.get("scored_episodes", summary["episodes"])
    over = {"target_in_topk": "episodes", "receptacle_in_topk": "episodes",
            "grasp_success": f"{summary['grasp_attempts']} attempts",
            "place_success": f"{summary['place_attempts']} attempts", "success_rate": f"{episodes} episodes"}
    return [(name, summary.get(key), over[key]) for name, key in COLUMNS]
