"""Mapping benchmark: the `rgbd` map of each world (plugins/roles/mapping.py, skills/mapping_rgbd.py) against
the world's spec, and what it costs.

Worlds of a seed the mapper was not tuned on (default: generator seeds from 9000) are explored with the
default explorer (worlds/explore.py, cached), and each map is built on one core from the exploration alone.
Then, from the spec (ground truth, after the fact):
- surface height error: per receptacle, the map surface over its footprint's middle nearest in height;
  |error| in metres, median and 90th percentile over every receptacle matched (within 5 cm);
- surfaces found: receptacles matched / receptacles;
- footprint IoU of each matched surface's footprint with the receptacle's (median), and the share of
  footprints reaching more than `OVERSHOOT` past the receptacle's on a side;
- surfaces matching no receptacle, per world (a sofa's back, a large object's top);
- occupancy agreement: of the floor cells the map calls free for the base (0.3 m radius), the share the
  spec's floor plan also calls free; and of the spec's free cells, the share the map calls free;
- arm obstacles (the boxes the arm planner gets) against the spec's exact furniture and wall boxes, in
  2.5 cm voxels around each receptacle (its footprint grown by `WORK_AROUND`, floor to `WORK_ABOVE` over its
  top: where the arm works), with a voxel of tolerance either way: the share of the spec's free voxels the
  map blocks (false obstacles, which fail plans an exact map allows) and the share of the spec's solid
  voxels on a free one's side (a face, not a wall's inside) the map leaves free (missed: what the arm may
  hit); and how many boxes a map has (each costs the planner a check per step);
- build time per world (CPU seconds of the one thread, mean and max; and the wall clock) and map size on
  disk (JSON, mean);
- a home's first touch: what the first episode in a home pays before the robot moves, the shipped
  retriever ranking one instruction's two modes over every image of the home with a cold feature cache
  (the image features, the `rgbd` segmenter's regions, the text) plus the map build, on one thread; the
  model itself is loaded once per host beforehand, as a world host's retriever is.

    PYTHONPATH=. python -m bench.mapping [--quick] [--worlds N] [--first-world SEED]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy import ndimage

from bench.figures import Figure

BENCH = "mapping"
MATCH = 0.05  # metres: a surface this near a receptacle's top height, over its middle, is that receptacle's
OVERSHOOT = 0.1  # metres past the true footprint on a side: a stand-off that far off is out of reach
VOXEL = 0.025  # metres: the arm obstacles' comparison grid
WORK_AROUND = 0.3  # metres around a receptacle's footprint the arm works in
WORK_ABOVE = 0.5  # metres over its top
RADIUS = 0.3  # the base's radius for the occupancy comparison (worlds/floorplan.py BASE_RADIUS)
SMOKE_TOUCH_IMAGES = 12  # a smoke run ranks this many of its home's images: the code runs, the figure means little
FIRST_TOUCH_INSTRUCTION = "take the red mug on the wooden table and put it on the white cabinet by the window"


def box_iou(a, b) -> float:
    """Intersection over union of two floor rectangles (x0, y0, x1, y1)."""
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def footprint_overshoot(ours, theirs) -> float:
    """How far (metres) the map's footprint reaches past the true one on its worst side: a stand-off is
    planned that much farther from the top than it should be."""
    return max(theirs[0] - ours[0], theirs[1] - ours[1], ours[2] - theirs[2], ours[3] - theirs[3], 0.0)


def matching_surface(robot_map, rec, tol: float):
    """The map's surface that stands for the spec's receptacle `rec`: over its footprint's middle, nearest in
    height, within `tol` metres of its top; None when there is none."""
    x0, y0, x1, y1 = rec.footprint
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    over = [s for s in robot_map.surfaces
            if s.footprint[0] <= cx <= s.footprint[2] and s.footprint[1] <= cy <= s.footprint[3]]
    best = min(over, key=lambda s: abs(s.top_height - rec.top_height), default=None)
    return best if best is not None and abs(best.top_height - rec.top_height) <= tol else None


def solid(boxes, centres: np.ndarray) -> np.ndarray:
    """Which of the points `centres` (n, 3) lie inside any of the (possibly turned) `boxes`."""
    from plugins.rotations import quat_to_matrix

    inside = np.zeros(len(centres), bool)
    for b in boxes:
        half = np.asarray(b.size) / 2
        rot = quat_to_matrix(b.quat)
        reach = float(np.linalg.norm(half))
        near = np.all(np.abs(centres - np.asarray(b.centre)) <= reach, axis=1) & ~inside
        if near.any():
            local = (centres[near] - np.asarray(b.centre)) @ rot
            inside[np.flatnonzero(near)[np.all(np.abs(local) <= half, axis=1)]] = True
    return inside


def beside_free(solid3: np.ndarray) -> np.ndarray:
    """Voxels with a free one of their six neighbours inside the grid: the faces of what is solid (a wall's
    or a cabinet's inside is nothing an arm reaches, and a map that sees only faces need not fill it)."""
    padded = np.pad(solid3, 1, mode="edge")
    out = np.zeros(solid3.shape, bool)
    for axis in range(3):
        for step in (0, 2):
            sl = [slice(1, -1)] * 3
            sl[axis] = slice(step, step + solid3.shape[axis])
            out |= ~padded[tuple(sl)]
    return out


def arm_agreement(robot_map, spec) -> tuple[int, int, int, int]:
    """(spec-free voxels, of them blocked by the map, spec-solid voxels, of them free in the map) around
    every receptacle (module docstring)."""
    from skills.mapping_oracle import spec_boxes

    truth = spec_boxes(spec)
    free = blocked = full = missed = 0
    for rec in spec.receptacles:
        x0, y0, x1, y1 = rec.footprint
        axes = [np.arange(lo - WORK_AROUND, hi + WORK_AROUND, VOXEL) + VOXEL / 2
                for lo, hi in ((x0, x1), (y0, y1))]
        axes.append(np.arange(0.0, rec.top_height + WORK_ABOVE, VOXEL) + VOXEL / 2)
        centres = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        shape = [len(a) for a in axes]
        truth_solid, m = solid(truth, centres), solid(robot_map.boxes, centres)
        face = truth_solid & beside_free(truth_solid.reshape(shape)).reshape(-1)
        # a voxel of tolerance either way: a face seen a centimetre off is no error an arm notices
        near_truth = ndimage.binary_dilation(truth_solid.reshape(shape)).reshape(-1)
        near_map = ndimage.binary_dilation(m.reshape(shape)).reshape(-1)
        free, blocked = free + int((~near_truth).sum()), blocked + int((~near_truth & m).sum())
        full, missed = full + int(face.sum()), missed + int((face & ~near_map).sum())
    return free, blocked, full, missed


def compare(robot_map, spec) -> dict:
    """The map against the spec: per receptacle height error and IoU, and the occupancy agreement."""
    from worlds.floorplan import FloorPlan

    errors, ious, overshoot, used = [], [], [], set()
    for rec in spec.receptacles:
        best = matching_surface(robot_map, rec, MATCH)
        if best is not None:
            errors.append(abs(best.top_height - rec.top_height))
            ious.append(box_iou(best.footprint, rec.footprint))
            overshoot.append(footprint_overshoot(best.footprint, rec.footprint))
            used.add(best.id)
    ours, truth = robot_map.floor_plan(RADIUS), FloorPlan(spec, radius=RADIUS)
    mine = [(float(ours.cx[j]), float(ours.cy[i])) for i, j in np.argwhere(ours.free)]
    theirs = [(float(truth.cx[j]), float(truth.cy[i])) for i, j in np.argwhere(truth.free)]
    free, blocked, full, missed = arm_agreement(robot_map, spec)
    return {"receptacles": len(spec.receptacles), "errors": errors, "ious": ious, "overshoot": overshoot,
            "boxes": len(robot_map.boxes),
            "arm_free": free, "arm_blocked": blocked, "arm_solid": full, "arm_missed": missed,
            "extra": len(robot_map.surfaces) - len(used),
            "free_agrees": sum(truth.is_free(x, y) for x, y in mine) / max(len(mine), 1),
            "free_found": sum(ours.is_free(x, y) for x, y in theirs) / max(len(theirs), 1)}


def cpu_seconds(fn, *args):
    """`fn(*args)`, its CPU seconds (every thread of this process: one core's cost, however loaded the
    machine is) and its wall seconds."""
    t0, wall0 = time.process_time(), time.perf_counter()
    value = fn(*args)
    return value, time.process_time() - t0, time.perf_counter() - wall0


def first_touch_ranker(feature_cache: Path, images: int | None = None):
    """A function that ranks one instruction's two modes over an exploration's images with the shipped
    retriever at one thread, its features cached under `feature_cache` (empty: every home is cold); only the
    first `images` of each (the smoke size), when given.
    The retriever is warmed up first on a few images of its own: a host's one-time start (the runtime's
    sessions, the text model's first pass) is not a home's cost."""
    from plugins import Registry
    from plugins.types import Query

    retriever = Registry().create("retriever", "relaxformer", {"cache_dir": str(feature_cache), "threads": 1})
    queries = [Query(FIRST_TOUCH_INSTRUCTION, mode) for mode in ("target", "receptacle")]
    warm = []

    def rank(exploration) -> None:
        retriever.rank(queries, exploration.without_ground_truth().images[:images], 10)

    def warm_up(exploration) -> None:
        if not warm:
            warm.append(retriever.rank(queries, exploration.without_ground_truth().images[:2], 2))

    return warm_up, rank


def measure(world_ids: list[str], cache: Path, log=None, touch_images: int | None = None) -> dict:
    from skills.mapping_rgbd import RgbdMapper
    from worlds.env import WorldLoader
    from worlds.explore import WaypointExplorer

    loader = WorldLoader({})
    rows = []
    features = Path(tempfile.mkdtemp(prefix="fcbench-touch-", dir="/tmp"))
    warm_up, rank = first_touch_ranker(features, touch_images)
    try:
        for wid in world_ids:
            world = loader.load(wid)
            exploration = WaypointExplorer({}).explore(world, str(cache / wid))
            # one core: the map build is single-threaded numpy
            robot_map, build_cpu, build_wall = cpu_seconds(RgbdMapper().build, exploration)
            warm_up(exploration)
            rank_cpu = cpu_seconds(rank, exploration)[1]
            size = len(json.dumps(robot_map.to_dict()).encode())
            row = {"world": wid, "images": len(exploration.images), "build_s": build_wall, "build_cpu_s": build_cpu,
                   "rank_cpu_s": rank_cpu, "bytes": size, **compare(robot_map, world.spec)}
            rows.append(row)
            if log:
                log(f"{wid}: {row['images']} images, {build_wall:.2f} s ({build_cpu:.2f} s CPU), "
                    f"{size / 1e3:.0f} kB, {len(row['errors'])}/{row['receptacles']} surfaces (+{row['extra']}), "
                    f"free agrees {row['free_agrees']:.3f}, {row['boxes']} boxes, arm false obstacles "
                    f"{row['arm_blocked'] / max(row['arm_free'], 1):.3f}, "
                    f"missed {row['arm_missed'] / max(row['arm_solid'], 1):.3f}"
                    f", first ranking {rank_cpu:.1f} s CPU")
    finally:
        loader.close()
        shutil.rmtree(features, ignore_errors=True)
    return summarise(rows)


def summarise(rows: list[dict]) -> dict:
    errors = [e for r in rows for e in r["errors"]]
    ious = [v for r in rows for v in r["ious"]]
    builds = [r["build_cpu_s"] for r in rows]  # CPU time of the one thread: one core's cost, load or not
    walls = [r["build_s"] for r in rows]
    touches = [r["build_cpu_s"] + r["rank_cpu_s"] for r in rows if r.get("rank_cpu_s") is not None]
    return {"worlds": len(rows), "images": sum(r["images"] for r in rows),
            "height_err_median": statistics.median(errors) if errors else None,
            "height_err_p90": float(np.percentile(errors, 90)) if errors else None,
            "found": len(errors) / max(sum(r["receptacles"] for r in rows), 1) if rows else None,
            "iou_median": statistics.median(ious) if ious else None,
            "overshoot": (sum(o > OVERSHOOT for r in rows for o in r["overshoot"]) / len(ious)) if ious else None,
            "extra_per_world": statistics.mean(r["extra"] for r in rows) if rows else None,
            "free_agrees": statistics.mean(r["free_agrees"] for r in rows) if rows else None,
            "free_found": statistics.mean(r["free_found"] for r in rows) if rows else None,
            "arm_false": sum(r["arm_blocked"] for r in rows) / max(sum(r["arm_free"] for r in rows), 1)
            if rows else None,
            "arm_missed": sum(r["arm_missed"] for r in rows) / max(sum(r["arm_solid"] for r in rows), 1)
            if rows else None,
            "boxes_mean": statistics.mean(r["boxes"] for r in rows) if rows else None,
            "build_mean": statistics.mean(builds) if builds else None, "build_max": max(builds, default=None),
            "build_wall_mean": statistics.mean(walls) if walls else None,
            "bytes_mean": statistics.mean(r["bytes"] for r in rows) if rows else None,
            "first_touch_mean": statistics.mean(touches) if touches else None,
            "first_touch_max": max(touches, default=None), "rows": rows}


def figures(s: dict) -> list[Figure]:
    where = f"{s['worlds']} worlds ({s['images']} images), default exploration, rgbd map vs the spec"
    return [
        Figure(BENCH, "surface height error (median)", s["height_err_median"], "m", where),
        Figure(BENCH, "surface height error (p90)", s["height_err_p90"], "m", where),
        Figure(BENCH, "surfaces found", s["found"], "ratio", f"receptacles with a map surface over their middle "
               f"within {MATCH * 100:.0f} cm of their top; {where}"),
        Figure(BENCH, "footprint IoU (median)", s["iou_median"], "ratio", f"matched surfaces; {where}"),
        Figure(BENCH, "footprints reaching too far", s["overshoot"], "ratio",
               f"matched surfaces whose footprint reaches over {OVERSHOOT * 100:.0f} cm past the receptacle's on a "
               f"side (stand-offs planned that much too far); {where}"),
        Figure(BENCH, "surfaces matching no receptacle (per world)", s["extra_per_world"], "surfaces",
               f"a sofa's back, an object's top, a plateau that is none; mean; {where}"),
        Figure(BENCH, "occupancy: map-free cells free in the spec", s["free_agrees"], "ratio",
               f"base radius {RADIUS} m, mean over worlds; {where}"),
        Figure(BENCH, "occupancy: spec-free cells free in the map", s["free_found"], "ratio",
               f"base radius {RADIUS} m, mean over worlds (unknown floor counts blocked); {where}"),
        Figure(BENCH, "arm obstacles: spec-free space the map blocks", s["arm_false"], "ratio",
               f"{VOXEL * 100:.1f} cm voxels within {WORK_AROUND} m of each receptacle, up to {WORK_ABOVE} m over "
               f"its top; {where}"),
        Figure(BENCH, "arm obstacles: spec-solid space the map leaves free", s["arm_missed"], "ratio",
               f"same voxels; {where}"),
        Figure(BENCH, "arm obstacle boxes per world (mean)", s["boxes_mean"], "boxes", where),
        Figure(BENCH, "map build per world (mean)", s["build_mean"], "s",
               f"CPU seconds of the one thread (one core's cost); {where}"),
        Figure(BENCH, "map build per world (max)", s["build_max"], "s", f"CPU seconds; {where}"),
        Figure(BENCH, "map build per world, wall (mean)", s["build_wall_mean"], "s",
               f"wall clock, as loaded as the machine was; {where}"),
        Figure(BENCH, "map size on disk (mean)", None if s["bytes_mean"] is None else s["bytes_mean"] / 1e3, "kB",
               f"JSON; {where}"),
        Figure(BENCH, "first touch: features + map per home (mean)", s["first_touch_mean"], "s",
               f"CPU seconds at one thread: the shipped retriever's first ranking of a home (cold feature cache, "
               f"model loaded) plus its map build; {where}"),
        Figure(BENCH, "first touch: features + map per home (max)", s["first_touch_max"], "s",
               f"CPU seconds; {where}"),
    ]


def run(quick: bool = False, smoke: bool = False, worlds: int | None = None, first_world: int = 9000,
        log=None) -> list[Figure]:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    m = worlds or (1 if smoke else 3 if quick else 10)
    cache = Path(os.environ.get("FETCHCARRY_CACHE", Path(tempfile.gettempdir()) / "fetchcarry-bench"))
    return figures(measure([f"w{first_world + k}" for k in range(m)], cache / "bench-mapping-explore", log,
                           touch_images=SMOKE_TOUCH_IMAGES if smoke else None))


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
