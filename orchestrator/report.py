"""Per-batch figures from stored results: what succeeded per phase, how long phases took, why episodes failed.

Rates follow the paper's protocol, over the scored episodes (those with target and receptacle ids):
- target / receptacle in the top-K: over the episodes that reached selection;
- grasp success over grasp attempts: episodes whose selected target image truly shows the target and
  that reached the grasp; a grasp succeeded when the world found the target lifted (a grasp the grasper
  believed done but the world judged "wrong object" goes on to the placement, its verdict kept, and is
  no grasp success);
- place success over place attempts: the grasp succeeded (by ground truth) and the selected receptacle
  image truly shows the receptacle;
- overall success over all scored episodes.
A wrong selection does not stop an episode: the robot grasps what the chosen image shows and carries it on,
and the world scores it ("wrong object": the grasp's verdict, and the placement's failure at the end; a
placement on the wrong receptacle fails as "wrong receptacle"). Such an episode is no attempt of the paper's
grasp or place column (those are conditional on a right selection, as in the paper); it counts in overall
success (a failure unless the world scores the task done) and in `grasps_after_wrong_target` /
`places_after_wrong_receptacle`. An image not chosen at all ("none of these") ends the episode before the
grasp (target) or the placement (receptacle).
Unscored episodes (an instruction only) count in no rate: `unscored` counts them, `outcomes` says per
episode what the world says happened (`world_outcome` of its result). Episodes are also counted by the Ray
node their world host ran on (the attempt that finished them).
"""

from __future__ import annotations

from collections import Counter
from statistics import mean
from typing import Any

from orchestrator.episode import SIM_PHASES, WORK_PHASES


def _rate(hits: int, total: int) -> float | None:
    return hits / total if total else None


def _mean(values: list[float]) -> float | None:
    return mean(values) if values else None


def _account(result: dict[str, Any]) -> str:
    """One line on what happened in an episode: the world's summary (`world_outcome`), and where it failed."""
    said = (result.get("world_outcome") or {}).get("summary") or (
        "no account from the world" if set(result["phases"]) & set(SIM_PHASES) else "no skill ran")
    failure = result.get("failure")
    return f"{said} (failed at {failure['phase']}: {failure['reason']})" if failure else said


def summarize(results: list[dict[str, Any]], episodes: int) -> dict[str, Any]:
    """The batch's figures (see the module docstring); `episodes`: how many the batch has, finished or not
    (the unfinished count as scored)."""
    def phase(r: dict[str, Any], name: str) -> dict[str, Any]:
        return r["phases"].get(name) or {}

    def chosen(r: dict[str, Any]) -> dict[str, Any]:
        return phase(r, "selecting").get("output") or {}

    def grasped(r: dict[str, Any]) -> bool:
        """The grasp succeeded by ground truth: the phase went on and the world gave no verdict against it."""
        g = phase(r, "grasping")
        return g.get("outcome") == "ok" and not ((g.get("output") or {}).get("detail") or {}).get("verdict")

    every = results
    unscored = [r for r in every if r.get("scored") is False]  # results before the field were all scored
    results = [r for r in every if r.get("scored") is not False]
    scored_episodes = episodes - len(unscored)
    selected = [chosen(r) for r in results if phase(r, "selecting")]
    grasp_attempts = [r for r in results if phase(r, "grasping") and chosen(r).get("target_ok")]
    grasp_ok = [r for r in grasp_attempts if grasped(r)]
    place_attempts = [r for r in results if phase(r, "placing") and phase(r, "placing").get("output")
                      and chosen(r).get("receptacle_ok") and grasped(r)]
    place_ok = [r for r in place_attempts if phase(r, "placing").get("outcome") == "ok"]
    done = sum(1 for r in results if r["outcome"] == "done")
    right = [r for r in results if chosen(r).get("target_ok") and chosen(r).get("receptacle_ok")]
    infos = [(s.get("selection") or {}).get("info") or {} for s in selected]
    wall = {p: [phase(r, p)["wall_s"] for r in every if "wall_s" in phase(r, p)] for p in WORK_PHASES}
    reasons = Counter(f"{r['failure']['phase']}: {r['failure']['reason']}" for r in every
                      if r["outcome"] == "failed" and r.get("failure"))
    nodes: dict[str, dict[str, Any]] = {}
    for r in every:
        node = r.get("node") or {}
        entry = nodes.setdefault(node.get("id", ""), {"ip": node.get("ip", ""), "name": node.get("name", ""),
                                                      "episodes": 0, "done": 0})
        entry["episodes"] += 1
        entry["done"] += r["outcome"] == "done"
    return {
        "episodes": episodes,
        "finished": len(every),
        "done": sum(1 for r in every if r["outcome"] == "done"),
        "scored_episodes": scored_episodes,
        "unscored": len(unscored),
        # what the world says happened in each unscored episode (the object held or carried, onto what)
        "outcomes": {r["episode_id"]: _account(r) for r in unscored},
        "target_in_topk": _rate(sum(bool(s.get("target_in_topk")) for s in selected), len(selected)),
        "receptacle_in_topk": _rate(sum(bool(s.get("receptacle_in_topk")) for s in selected), len(selected)),
        "target_selected_ok": _rate(sum(bool(s.get("target_ok")) for s in selected), len(selected)),
        "mean_target_rank_chosen": _mean([s["target_rank"] for s in selected if s.get("target_rank")]),
        "mean_receptacle_rank_chosen": _mean([s["receptacle_rank"] for s in selected if s.get("receptacle_rank")]),
        "mean_person_s": _mean([i["person_s"] for i in infos if "person_s" in i]),
        "grasp_success": _rate(len(grasp_ok), len(grasp_attempts)),
        "grasp_attempts": len(grasp_attempts),
        "place_success": _rate(len(place_ok), len(place_attempts)),
        "place_attempts": len(place_attempts),
        "success_rate": _rate(done, scored_episodes),
        # the robot went on after a wrong selection: scored by the world, no attempt of the columns above
        "grasps_after_wrong_target": sum(1 for r in results if phase(r, "grasping")
                                         and chosen(r).get("target_ok") is False),
        "places_after_wrong_receptacle": sum(1 for r in results if phase(r, "placing").get("output")
                                             and chosen(r).get("receptacle_ok") is False),
        # the skills alone: overall success where the user's selections were both right
        "right_selections": len(right),
        "success_given_selection": _rate(sum(r["outcome"] == "done" for r in right), len(right)),
        "mean_wall_s": {p: (mean(v) if v else None) for p, v in wall.items()},
        "failures": dict(reasons.most_common(10)),
        # where episodes ran: per node (id "" for results written before nodes were recorded), and per episode
        "nodes": nodes,
        "episode_nodes": {r["episode_id"]: (r.get("node") or {}).get("id", "") for r in every},
    }
