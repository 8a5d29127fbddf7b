"""Skills benchmark: wall time of one episode's skills and grasp/place success with ground-truth targets.

Each episode loads a world fresh (not timed), picks a target object and a different receptacle with a
seeded generator (the oracle selector's answer: ground truth), and runs navigate -> grasp -> navigate ->
place (skills/episode.py). Two pipelines:
- `planar + mplib + surface` (the defaults: driven base, planned arm, friction grasp);
- `teleport + kinematic-attach + surface` (fast evaluation).
Timings are per episode, the four skill calls only, on one core (torch/OpenMP threads = 1; run under
`taskset -c 0` for a single core). Targets are objects the gripper can span (narrowest width <= its
opening), as `fetchcarry run --dataset` picks them. Grasp success is over all attempts; place success is
over the episodes whose grasp succeeded, the drive to the receptacle included (as the report counts it).

    PYTHONPATH=. python -m bench.skills [--quick] [--worlds M] [--episodes N]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

from bench.figures import Figure

BENCH = "skills"


def _episodes(world_ids: list[str], per_world: int, loader):
    import numpy as np

    from skills.gripper import MAX_OPENING

    for wid in world_ids:
        spec = loader.spec(wid)
        rng = np.random.default_rng(spec.seed)
        carryable = [o for o in spec.objects if o.grip_width <= MAX_OPENING]  # the episode source's rule
        for _ in range(per_world):
            obj = carryable[int(rng.integers(len(carryable)))]
            others = [r for r in spec.receptacles if r.id != obj.on]
            rec = others[int(rng.integers(len(others)))]
            yield wid, obj.id, rec.id


def measure(pipeline: str, world_ids: list[str], per_world: int, loader, log=None) -> dict:
    from plugins import Registry
    from skills.episode import run_episode

    names = {"mplib": ("planar", "mplib", "surface"), "fast": ("teleport", "kinematic-attach", "surface")}[pipeline]
    reg = Registry(extra_modules=("skills.plugin",), entry_points=False)
    nav, grasper, placer = (reg.create(role, name) for role, name in zip(("navigator", "grasper", "placer"), names,
                                                                          strict=True))
    rows = []
    for wid, target, rec in _episodes(world_ids, per_world, loader):
        world = loader.load(wid)
        ep = run_episode(world, nav, grasper, placer, target, rec)
        rows.append({"world": wid, "target": target, "receptacle": rec, "skill_s": ep.skill_s,
                     "grasp_tried": "grasp" in ep.results, "grasped": ep.grasped,
                     "place_tried": ep.grasped, "reached_place": "place" in ep.results, "placed": ep.placed,
                     "reasons": {k: v.reason for k, v in ep.results.items() if not v.success}})
        if log:
            log(f"{pipeline} {wid} {target}->{rec} {ep.skill_s:.2f}s grasp={ep.grasped} place={ep.placed} "
                f"{rows[-1]['reasons']}")
    return summarise(rows)


def summarise(rows: list[dict]) -> dict:
    def rate(num, den):
        return (sum(num) / len(den)) if den else float("nan")

    tried = [r for r in rows if r["grasp_tried"]]
    placed_tried = [r for r in rows if r["place_tried"]]
    full = [r["skill_s"] for r in rows if r["reached_place"]]
    return {"episodes": len(rows), "worlds": len({r["world"] for r in rows}),
            "grasp_rate": rate([r["grasped"] for r in tried], tried), "grasp_attempts": len(tried),
            "place_rate": rate([r["placed"] for r in placed_tried], placed_tried),
            "place_attempts": len(placed_tried),
            "episode_s_median": statistics.median(full) if full else float("nan"),
            "episode_s_max": max(full) if full else float("nan"),
            "rows": rows}


def figures(pipeline: str, s: dict) -> list[Figure]:
    label = {"mplib": "planar+mplib+surface", "fast": "teleport+kinematic-attach+surface"}[pipeline]
    where = f"{s['episodes']} episodes in {s['worlds']} worlds, oracle target/receptacle, 1 thread"
    return [
        Figure(BENCH, f"{pipeline} episode skills wall (median)", s["episode_s_median"], "s",
               f"{label}: navigate+grasp+navigate+place, episodes that reached place; {where}"),
        Figure(BENCH, f"{pipeline} episode skills wall (max)", s["episode_s_max"], "s", f"{label}; {where}"),
        Figure(BENCH, f"{pipeline} grasp success", s["grasp_rate"], "ratio",
               f"{label}: over {s['grasp_attempts']} grasp attempts (targets the gripper can span); {where}"),
        Figure(BENCH, f"{pipeline} place success", s["place_rate"], "ratio",
               f"{label}: over {s['place_attempts']} episodes with a successful grasp (carry included); {where}"),
    ]


def run(quick: bool, worlds: int | None = None, episodes: int | None = None, log=None) -> list[Figure]:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)
    from worlds.env import WorldLoader

    m = worlds or (2 if quick else 10)
    n = episodes or (2 if quick else 5)
    world_ids = [f"w{100 + k}" for k in range(m)]
    loader = WorldLoader({})
    out = []
    try:
        for pipeline in ("fast", "mplib"):
            t0 = time.perf_counter()
            s = measure(pipeline, world_ids, n, loader, log)
            if log:
                log(f"{pipeline}: {time.perf_counter() - t0:.0f} s in all")
            out += figures(pipeline, s)
    finally:
        loader.close()
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--worlds", type=int)
    parser.add_argument("--episodes", type=int)
    args = parser.parse_args()
    from bench.figures import markdown

    figs = run(args.quick, args.worlds, args.episodes, log=lambda s: print(s, file=sys.stderr, flush=True))
    print(markdown(figs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
