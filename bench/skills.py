"""Skills benchmark: grasp and place success of the perception skills and of the oracle ones, side by side on
the same worlds, targets and selected images; and the wall time of one episode's skills.

Each world is explored once (worlds/explore.py, default close views; cached), then episodes pick a target
object and a different receptacle with a seeded generator. The selected images are what an oracle user
would pick and point at (skills/episode.py `sighting_of`: the image showing the entity with the most
pixels, the pixel nearest its mask's centre). Every pipeline runs the very same episodes, each on a freshly
loaded world, navigate -> grasp -> navigate -> place (skills/episode.py), scored from ground truth after
each skill (worlds/scoring.py: the target taken off its surface; the target resting on the receptacle).
Pipelines:
- `perception`: planar + perception + perception (the defaults: what the robot sees);
- `oracle`: planar + oracle-mplib + oracle-surface (simulator ground truth);
- `fast`: teleport + kinematic-attach + oracle-surface (fast evaluation).
Every pipeline plans on the same robot map of each world (`--mapper`, default `rgbd`: built from the
exploration's RGB-D images, orchestrator/maps.py; `oracle-spec`: the simulator's blueprint).
Timings are per episode, the four skill calls and their scoring, on one core (torch/OpenMP threads = 1).
Targets are objects some grasp of the gripper holds (`WorldObject.fits`: across them, their top part, a
vessel's wall, a flat object's edge), as `fetchcarry run --dataset` picks them. Grasp success is over all
attempts; place success is over the episodes whose grasp succeeded, the drive to the receptacle included (as
the report counts it); it is also given over the episodes whose receptacle has room for the target (ground
truth: a top already full is the task's fault, and the placer should then say "no free spot", which is counted).

    PYTHONPATH=. python -m bench.skills [--quick] [--worlds M] [--episodes N] [--pipelines perception,oracle]
        [--categories plate,bowl] [--first-world SEED] [--all-targets] [--mapper rgbd|oracle-spec]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

from bench.figures import Figure

BENCH = "skills"


PIPELINES = {"perception": ("planar", "perception", "perception"),
             "oracle": ("planar", "oracle-mplib", "oracle-surface"),
             "fast": ("teleport", "kinematic-attach", "oracle-surface")}


def _episodes(world_ids: list[str], per_world: int, loader, explore_dir: Path, log=None,
              categories: frozenset[str] | None = None, all_targets: bool = False, mapper: str = "rgbd"):
    """(world id, target id, receptacle id, target sighting, receptacle sighting) for every pipeline alike,
    and each world's robot map by world id."""
    import numpy as np

    from orchestrator.maps import load_or_build
    from plugins import Registry
    from skills.episode import sighting_of
    from worlds.explore import WaypointExplorer
    from worlds.fetch import MAX_OPENING

    make_map = Registry(extra_modules=("skills.plugin",), entry_points=False).create("mapper", mapper)
    out, maps = [], {}
    for wid in world_ids:
        spec = loader.spec(wid)
        carryable = [o for o in spec.objects if (all_targets or o.fits(MAX_OPENING))  # the episode source's rule
                     and (categories is None or o.category in categories)]
        if not carryable:  # not explored: a world without the asked categories costs nothing
            continue
        world = loader.load(wid)
        exploration = WaypointExplorer({}).explore(world, str(explore_dir / wid))
        t0 = time.perf_counter()
        maps[wid] = load_or_build(make_map, mapper, {}, exploration, world, explore_dir / wid / "maps")
        if log:
            log(f"{wid}: {mapper} map in {time.perf_counter() - t0:.1f} s")
        rng = np.random.default_rng(spec.seed)
        picked = 0
        for _ in range(per_world * 4):
            if picked == per_world or not carryable:
                break
            obj = carryable[int(rng.integers(len(carryable)))]
            others = [r for r in spec.receptacles if r.id != obj.on]
            rec = others[int(rng.integers(len(others)))]
            st, sr = sighting_of(exploration, world, obj.id), sighting_of(exploration, world, rec.id)
            if st is None or sr is None:  # no image shows it well enough to be selected
                if log:
                    log(f"skip {wid} {obj.id}->{rec.id}: no image shows {'it' if st is None else rec.id}")
                continue
            out.append((wid, obj.id, rec.id, st, sr, obj.category))
            picked += 1
    return out, maps


def measure(pipeline: str, episodes, maps: dict, loader, log=None) -> dict:
    from plugins import Registry
    from skills.episode import run_episode
    from worlds.scoring import has_room

    reg = Registry(extra_modules=("skills.plugin",), entry_points=False)
    nav, grasper, placer = (reg.create(role, name) for role, name in zip(("navigator", "grasper", "placer"),
                                                                          PIPELINES[pipeline], strict=True))
    rows = []
    for wid, target, rec, st, sr, category in episodes:
        world = loader.load(wid)
        world.robot_map = maps[wid]
        room = has_room(world, target, rec)  # before anything moves
        ep = run_episode(world, nav, grasper, placer, st, sr, target, rec)
        rows.append({"world": wid, "target": target, "category": category, "receptacle": rec, "skill_s": ep.skill_s,
                     "room": room,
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
    roomy = [r for r in placed_tried if r["room"]]
    full_tops = [r for r in placed_tried if not r["room"]]
    full = [r["skill_s"] for r in rows if r["reached_place"]]
    return {"episodes": len(rows), "worlds": len({r["world"] for r in rows}),
            "grasp_rate": rate([r["grasped"] for r in tried], tried), "grasp_attempts": len(tried),
            "place_rate": rate([r["placed"] for r in placed_tried], placed_tried),
            "place_attempts": len(placed_tried),
            "place_rate_room": rate([r["placed"] for r in roomy], roomy), "place_attempts_room": len(roomy),
            "no_room": len(full_tops),
            "no_room_refused": sum(1 for r in full_tops if r["reasons"].get("place", "").startswith("no free spot")),
            "episode_s_median": statistics.median(full) if full else float("nan"),
            "episode_s_max": max(full) if full else float("nan"),
            "rows": rows}


def figures(pipeline: str, s: dict) -> list[Figure]:
    label = "+".join(PIPELINES[pipeline])
    where = (f"{s['episodes']} episodes in {s['worlds']} worlds, {s.get('mapper', 'rgbd')} map, oracle-selected "
             "images, 1 thread")
    wrong = sum(1 for r in s["rows"] for why in r["reasons"].values() if why == "wrong object")
    return [
        Figure(BENCH, f"{pipeline} grasp success", s["grasp_rate"], "ratio",
               f"{label}: over {s['grasp_attempts']} grasp attempts (targets the gripper can span), scored from "
               f"ground truth; {wrong} wrong object(s); {where}"),
        Figure(BENCH, f"{pipeline} place success", s["place_rate"], "ratio",
               f"{label}: over {s['place_attempts']} episodes with a successful grasp (carry included); {where}"),
        Figure(BENCH, f"{pipeline} place success (room on the top)", s["place_rate_room"], "ratio",
               f"{label}: over the {s['place_attempts_room']} of them whose receptacle has room for the target "
               f"(ground truth, worlds/scoring.py has_room); of the {s['no_room']} without, the placer said "
               f"'no free spot' {s['no_room_refused']}; {where}"),
        Figure(BENCH, f"{pipeline} episode skills wall (median)", s["episode_s_median"], "s",
               f"{label}: navigate+grasp+navigate+place, episodes that reached place; {where}"),
        Figure(BENCH, f"{pipeline} episode skills wall (max)", s["episode_s_max"], "s", f"{label}; {where}"),
    ]


def per_category(rows: list[dict]) -> dict[str, dict]:
    """Grasps held / tried and placements / tried, per target category."""
    out: dict[str, dict] = {}
    for r in rows:
        c = out.setdefault(r["category"], {"grasped": 0, "grasp_tried": 0, "placed": 0, "place_tried": 0})
        for k in c:
            c[k] += int(bool(r[k]))
    return dict(sorted(out.items()))


def run(quick: bool = False, worlds: int | None = None, episodes: int | None = None, log=None,
        pipelines: tuple[str, ...] = ("perception", "oracle"), categories: frozenset[str] | None = None,
        first_world: int = 100, all_targets: bool = False, mapper: str = "rgbd",
        smoke: bool = False) -> list[Figure]:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import tempfile

    import torch

    torch.set_num_threads(1)
    if smoke:  # the tiniest: one world, one episode, the oracle skills only
        pipelines = ("oracle",)
    from worlds.env import WorldLoader

    m = worlds or (1 if smoke else 2 if quick else 10)
    n = episodes or (1 if quick or smoke else 2)
    world_ids = [f"w{first_world + k}" for k in range(m)]
    loader = WorldLoader({})
    cache = Path(os.environ.get("FETCHCARRY_CACHE", Path(tempfile.gettempdir()) / "fetchcarry-bench"))
    out = []
    try:
        t0 = time.perf_counter()
        chosen, maps = _episodes(world_ids, n, loader, cache / "bench-skills-explore", log, categories,
                                 all_targets, mapper)
        if log:
            log(f"{len(chosen)} episodes chosen, worlds explored in {time.perf_counter() - t0:.0f} s")
        for pipeline in pipelines:
            t0 = time.perf_counter()
            s = {**measure(pipeline, chosen, maps, loader, log), "mapper": mapper}
            if log:
                log(f"{pipeline}: {time.perf_counter() - t0:.0f} s in all")
                for cat, c in per_category(s["rows"]).items():
                    log(f"  {cat:15s} grasp {c['grasped']}/{c['grasp_tried']}  place {c['placed']}/{c['place_tried']}")
            out += figures(pipeline, s)
    finally:
        loader.close()
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--worlds", type=int)
    parser.add_argument("--episodes", type=int, help="per world")
    parser.add_argument("--pipelines", default="perception,oracle", help=f"of {', '.join(PIPELINES)}")
    parser.add_argument("--categories", help="comma-separated target categories (default: any carryable)")
    parser.add_argument("--first-world", type=int, default=100, help="generator seed of the first world")
    parser.add_argument("--all-targets", action="store_true",
                        help="also targets no grasp of the gripper fits by the catalog's geometry (WorldObject.fits)")
    parser.add_argument("--mapper", default="rgbd", help="the robot map every pipeline plans on (rgbd, oracle-spec)")
    args = parser.parse_args()
    from bench.figures import markdown
    from worlds.catalog import OBJECT_CATEGORIES

    unknown = sorted({c.strip() for c in (args.categories or "").split(",") if c.strip()} - set(OBJECT_CATEGORIES))
    if unknown:
        parser.error(f"unknown categories: {', '.join(unknown)} (known: {', '.join(sorted(OBJECT_CATEGORIES))})")

    figs = run(args.quick, args.worlds, args.episodes, log=lambda s: print(s, file=sys.stderr, flush=True),
               pipelines=tuple(p for p in args.pipelines.split(",") if p),
               categories=frozenset(c.strip() for c in args.categories.split(",")) if args.categories else None,
               first_world=args.first_world, all_targets=args.all_targets, mapper=args.mapper)
    print(markdown(figs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
