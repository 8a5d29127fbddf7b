"""Per-batch figures from stored results: what succeeded per phase, how long phases took, why episodes failed.

Rates follow the paper's protocol: grasp success is counted over grasp attempts (the target image was
selected correctly), place success over place attempts (grasp succeeded and the receptacle was found),
overall success over all episodes. Episodes are also counted by the Ray node their world host ran on
(the attempt that finished them).
"""

from __future__ import annotations

from collections import Counter
from statistics import mean
from typing import Any

from orchestrator.episode import WORK_PHASES


def _rate(hits: int, total: int) -> float | None:
    return hits / total if total else None


def _mean(values: list[float]) -> float | None:
    return mean(values) if values else None


def summarize(results: list[dict[str, Any]], episodes: int) -> dict[str, Any]:
    def phase(r: dict[str, Any], name: str) -> dict[str, Any]:
        return r["phases"].get(name) or {}

    selected = [phase(r, "selecting").get("output") or {} for r in results if phase(r, "selecting")]
    grasp_attempts = [r for r in results if phase(r, "grasping")]
    grasp_ok = [r for r in grasp_attempts if phase(r, "grasping").get("outcome") == "ok"]
    place_attempts = [r for r in results if phase(r, "placing") and phase(r, "placing").get("output")]
    place_ok = [r for r in place_attempts if phase(r, "placing").get("outcome") == "ok"]
    done = sum(1 for r in results if r["outcome"] == "done")
    right = [r for r in results if (phase(r, "selecting").get("output") or {}).get("target_ok")
             and (phase(r, "selecting").get("output") or {}).get("receptacle_ok")]
    infos = [(s.get("selection") or {}).get("info") or {} for s in selected]
    wall = {p: [phase(r, p)["wall_s"] for r in results if "wall_s" in phase(r, p)] for p in WORK_PHASES}
    reasons = Counter(f"{r['failure']['phase']}: {r['failure']['reason']}" for r in results
                      if r["outcome"] == "failed" and r.get("failure"))
    nodes: dict[str, dict[str, Any]] = {}
    for r in results:
        node = r.get("node") or {}
        entry = nodes.setdefault(node.get("id", ""), {"ip": node.get("ip", ""), "name": node.get("name", ""),
                                                      "episodes": 0, "done": 0})
        entry["episodes"] += 1
        entry["done"] += r["outcome"] == "done"
    return {
        "episodes": episodes,
        "finished": len(results),
        "done": done,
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
        "success_rate": _rate(done, episodes),
        # the skills alone: overall success where the user's selections were both right
        "right_selections": len(right),
        "success_given_selection": _rate(sum(r["outcome"] == "done" for r in right), len(right)),
        "mean_wall_s": {p: (mean(v) if v else None) for p, v in wall.items()},
        "failures": dict(reasons.most_common(10)),
        # where episodes ran: per node (id "" for results written before nodes were recorded), and per episode
        "nodes": nodes,
        "episode_nodes": {r["episode_id"]: (r.get("node") or {}).get("id", "") for r in results},
    }
