"""Mapping benchmark: the `rgbd` map of each world (plugins/roles/mapping.py, skills/mapping_rgbd.py) against
the world's spec, and what it costs.

Worlds of a seed the mapper was not tuned on (default: generator seeds from 9000) are explored with the
default explorer (worlds/explore.py, cached), and each map is built on one core from the exploration alone.
Then, from the spec (ground truth, after the fact):
- surface height error: per receptacle, the map surface over its footprint's middle nearest in height;
  |error| in metres, median and 90th percentile over every receptacle matched (within 5 cm);
- surfaces found: receptacles matched / receptacles;
- footprint IoU of each matched surface's footprint with the receptacle's (median);
- surfaces matching no receptacle, per world (a sofa's back, a large object's top);
- occupancy agreement: of the floor cells the map calls free for the base (0.3 m radius), the share the
  spec's floor plan also calls free; and of the spec's free cells, the share the map calls free;
- build time per world (CPU seconds of the one thread, mean and max; and the wall clock) and map size on
  disk (JSON, mean).

    PYTHONPATH=. python -m bench.mapping [--quick] [--worlds N] [--first-world SEED]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.figures import Figure

BENCH = "mapping"
MATCH = 0.05  # metres: a surface this near a receptacle's top height, over its middle, is that receptacle's
RADIUS = 0.3  # the base's radius for the occupancy comparison (worlds/floorplan.py BASE_RADIUS)


def box_iou(a, b) -> float:
    """Intersection over union of two floor rectangles (x0, y0, x1, y1)."""
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def matching_surface(robot_map, rec, tol: float):
    """The map's surface that stands for the spec's receptacle `rec`: over its footprint's middle, nearest in
    height, within `tol` metres of its top; None when there is none."""
    x0, y0, x1, y1 = rec.footprint
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    over = [s for s in robot_map.surfaces
            if s.footprint[0] <= cx <= s.footprint[2] and s.footprint[1] <= cy <= s.footprint[3]]
    best = min(over, key=lambda s: abs(s.top_height - rec.top_height), default=None)
    return best if best is not None and abs(best.top_height - rec.top_height) <= tol else None


def compare(robot_map, spec) -> dict:
    """The map against the spec: per receptacle height error and IoU, and the occupancy agreement."""
    from worlds.floorplan import FloorPlan

    errors, ious, used = [], [], set()
    for rec in spec.receptacles:
        best = matching_surface(robot_map, rec, MATCH)
        if best is not None:
            errors.append(abs(best.top_height - rec.top_height))
            ious.append(box_iou(best.footprint, rec.footprint))
            used.add(best.id)
    ours, truth = robot_map.floor_plan(RADIUS), FloorPlan(spec, radius=RADIUS)
    mine = [(float(ours.cx[j]), float(ours.cy[i])) for i, j in np.argwhere(ours.free)]
    theirs = [(float(truth.cx[j]), float(truth.cy[i])) for i, j in np.argwhere(truth.free)]
    return {"receptacles": len(spec.receptacles), "errors": errors, "ious": ious,
            "extra": len(robot_map.surfaces) - len(used),
            "free_agrees": sum(truth.is_free(x, y) for x, y in mine) / max(len(mine), 1),
            "free_found": sum(ours.is_free(x, y) for x, y in theirs) / max(len(theirs), 1)}


def measure(world_ids: list[str], cache: Path, log=None) -> dict:
    from skills.mapping_rgbd import RgbdMapper
    from worlds.env import WorldLoader
    from worlds.explore import WaypointExplorer

    loader = WorldLoader({})
    rows = []
    try:
        for wid in world_ids:
            world = loader.load(wid)
            exploration = WaypointExplorer({}).explore(world, str(cache / wid))
            t0 = time.process_time()  # one core: the map build is single-threaded numpy
            wall0 = time.perf_counter()
            robot_map = RgbdMapper().build(exploration)
            build_cpu, build_wall = time.process_time() - t0, time.perf_counter() - wall0
            size = len(json.dumps(robot_map.to_dict()).encode())
            row = {"world": wid, "images": len(exploration.images), "build_s": build_wall, "build_cpu_s": build_cpu,
                   "bytes": size, **compare(robot_map, world.spec)}
            rows.append(row)
            if log:
                log(f"{wid}: {row['images']} images, {build_wall:.2f} s ({build_cpu:.2f} s CPU), "
                    f"{size / 1e3:.0f} kB, {len(row['errors'])}/{row['receptacles']} surfaces (+{row['extra']}), "
                    f"free agrees {row['free_agrees']:.3f}")
    finally:
        loader.close()
    return summarise(rows)


def summarise(rows: list[dict]) -> dict:
    errors = [e for r in rows for e in r["errors"]]
    ious = [v for r in rows for v in r["ious"]]
    builds = [r["build_cpu_s"] for r in rows]  # CPU time of the one thread: one core's cost, load or not
    walls = [r["build_s"] for r in rows]
    return {"worlds": len(rows), "images": sum(r["images"] for r in rows),
            "height_err_median": statistics.median(errors) if errors else None,
            "height_err_p90": float(np.percentile(errors, 90)) if errors else None,
            "found": len(errors) / max(sum(r["receptacles"] for r in rows), 1) if rows else None,
            "iou_median": statistics.median(ious) if ious else None,
            "extra_per_world": statistics.mean(r["extra"] for r in rows) if rows else None,
            "free_agrees": statistics.mean(r["free_agrees"] for r in rows) if rows else None,
            "free_found": statistics.mean(r["free_found"] for r in rows) if rows else None,
            "build_mean": statistics.mean(builds) if builds else None, "build_max": max(builds, default=None),
            "build_wall_mean": statistics.mean(walls) if walls else None,
            "bytes_mean": statistics.mean(r["bytes"] for r in rows) if rows else None, "rows": rows}


def figures(s: dict) -> list[Figure]:
    where = f"{s['worlds']} worlds ({s['images']} images), default exploration, rgbd map vs the spec"
    return [
        Figure(BENCH, "surface height error (median)", s["height_err_median"], "m", where),
        Figure(BENCH, "surface height error (p90)", s["height_err_p90"], "m", where),
        Figure(BENCH, "surfaces found", s["found"], "ratio", f"receptacles with a map surface over their middle "
               f"within {MATCH * 100:.0f} cm of their top; {where}"),
        Figure(BENCH, "footprint IoU (median)", s["iou_median"], "ratio", f"matched surfaces; {where}"),
        Figure(BENCH, "surfaces matching no receptacle (per world)", s["extra_per_world"], "surfaces",
               f"a sofa's back, an object's top, a plateau that is none; mean; {where}"),
        Figure(BENCH, "occupancy: map-free cells free in the spec", s["free_agrees"], "ratio",
               f"base radius {RADIUS} m, mean over worlds; {where}"),
        Figure(BENCH, "occupancy: spec-free cells free in the map", s["free_found"], "ratio",
               f"base radius {RADIUS} m, mean over worlds (unknown floor counts blocked); {where}"),
        Figure(BENCH, "map build per world (mean)", s["build_mean"], "s",
               f"CPU seconds of the one thread (one core's cost); {where}"),
        Figure(BENCH, "map build per world (max)", s["build_max"], "s", f"CPU seconds; {where}"),
        Figure(BENCH, "map build per world, wall (mean)", s["build_wall_mean"], "s",
               f"wall clock, as loaded as the machine was; {where}"),
        Figure(BENCH, "map size on disk (mean)", None if s["bytes_mean"] is None else s["bytes_mean"] / 1e3, "kB",
               f"JSON; {where}"),
    ]


def run(quick: bool = False, smoke: bool = False, worlds: int | None = None, first_world: int = 9000,
        log=None) -> list[Figure]:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    m = worlds or (1 if smoke else 3 if quick else 10)
    cache = Path(os.environ.get("FETCHCARRY_CACHE", Path(tempfile.gettempdir()) / "fetchcarry-bench"))
    return figures(measure([f"w{first_world + k}" for k in range(m)], cache / "bench-mapping-explore", log))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--worlds", type=int)
    parser.add_argument("--first-world", type=int, default=9000, help="generator seed of the first world")
    args = parser.parse_args()
    if args.worlds is not None and args.worlds < 1:
        parser.error("--worlds must be >= 1")
    from bench.figures import markdown

    print(markdown(run(args.quick, worlds=args.worlds, first_world=args.first_world,
                       log=lambda s: print(s, file=sys.stderr, flush=True))))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
