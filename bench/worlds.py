"""Worlds benchmark: world build and switch, exploration frames per second, dataset build (1 and 2 workers).

    python bench/worlds.py            # quick: 4 environments per dataset build
    python bench/worlds.py --full     # the issue's figure: 20 environments with 1 and 2 workers
    python bench/worlds.py --envs 8 --skip-dataset [--camera-size 384]

Frames per second are for RGB + depth + segmentation from Fetch's head camera (default worlds.env.CAMERA_SIZE
square, --camera-size to compare), in one process:
"render" counts pose change + render + reading the three textures; "explore" is the whole explorer
(plus PNG encoding, visibility and bounding boxes, JSON). Dataset builds use Ray workers
(orchestrator/dataset_build.py) into fresh temp dirs; each worker creates its own simulator, which is
part of the time. On a shared machine, figures vary with the load of other processes.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

# Run as a script from any directory: the project root goes on sys.path and this folder comes off it, since
# `bench/worlds.py` would otherwise shadow the `worlds` package here and in Ray workers (Ray hands the
# driver's sys.path to its workers).
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path.insert(0, str(_HERE.parent))


def frames_per_second(world, n: int = 120) -> float:
    """Head-camera captures per second (render + RGB + position/segmentation readback) over `n` poses."""
    from plugins.types import Pose2D

    cam = world.head_camera().camera._render_cameras[0]
    scene = world.base.scene
    x, y, _ = world.spec.robot_start
    t = time.perf_counter()
    for i in range(n):
        world.set_base_pose(Pose2D(x, y, i * 0.37))
        world.set_joints({"head_tilt_joint": (0.0, 0.3, 0.6)[i % 3]})
        scene.update_render(update_sensors=True, update_human_render_cameras=False)
        cam.take_picture()
        cam.get_picture("Color")
        cam.get_picture("PositionSegmentation")
    return n / (time.perf_counter() - t)


def bench_sim(switches: int = 5, camera_size: int | None = None) -> dict:
    t = time.perf_counter()
    from worlds.env import CAMERA_SIZE, WorldLoader  # imports sapien and mani_skill, sets VK_ICD_FILENAMES

    t_import = time.perf_counter() - t
    camera_size = camera_size or CAMERA_SIZE
    from worlds.explore import WaypointExplorer
    from worlds.generator import generate

    loader = WorldLoader({"camera_size": camera_size})
    t = time.perf_counter()
    world = loader.load_spec(generate(0))
    t_first = time.perf_counter() - t
    specs = [generate(s) for s in range(1, switches + 1)]
    times = []
    for spec in specs:
        t = time.perf_counter()
        world = loader.load_spec(spec)
        times.append(time.perf_counter() - t)

    render_fps = frames_per_second(world)

    with tempfile.TemporaryDirectory(prefix="fc-bench-") as tmp:
        t = time.perf_counter()
        ex = WaypointExplorer({}).explore(world, tmp)
        explore_s = time.perf_counter() - t
        t = time.perf_counter()
        WaypointExplorer({}).explore(world, tmp)
        cached_s = time.perf_counter() - t
    loader.close()
    close = sum(im.meta.get("view") == "close" for im in ex.images)
    return {"camera_size": camera_size, "explore_close": close, "import_s": t_import,
            "first_world_s": t_first, "switch_mean_s": statistics.mean(times),
            "switch_max_s": max(times), "render_fps": render_fps, "explore_images": len(ex.images),
            "explore_fps": len(ex.images) / explore_s, "explore_cached_s": cached_s}


def bench_dataset(envs: int, workers: int) -> dict:
    from orchestrator.dataset_build import build
    from worlds.dataset import BuildConfig

    with tempfile.TemporaryDirectory(prefix="fc-bench-ds-") as tmp:
        t = time.perf_counter()
        manifest = build(envs, tmp, BuildConfig(seed=0), workers)
        elapsed = time.perf_counter() - t
        t = time.perf_counter()
        build(envs, tmp, BuildConfig(seed=0), 0)  # resume: everything is complete
        resume = time.perf_counter() - t
    return {"envs": envs, "workers": workers, "seconds": elapsed, "resume_s": resume,
            "images": manifest["stats"]["images"], "instructions": manifest["stats"]["instructions"],
            "oracles": manifest["oracles"]["recall"]}


def oracle_trial(envs: int, seed: int, explore: dict) -> dict:
    """Build `envs` worlds in this process, all with the views `explore` (train worlds too: no lighter train
    exploration here), and return both oracles' macro R@10 over all of them (steadier than the test split
    alone) and over the test split, and the label-pixel statistics."""
    from worlds.dataset import BuildConfig, build_dataset
    from worlds.oracles import macro

    summaries: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="fc-bench-trial-") as tmp:
        config = BuildConfig(seed=seed, explore=explore, train_explore={})
        manifest = build_dataset(envs, tmp, config, progress=summaries.append)
    return {"all": macro([s["oracles"] for s in summaries]), "test": manifest["oracles"]["recall"],
            "images": manifest["stats"]["images"], "label_pixels": manifest["stats"]["label_pixels"]}


def run(quick: bool = False, smoke: bool = False) -> list:
    """`make bench` entry (bench/__main__.py): the same measurements as figures; quick = 2 envs, smoke = 1
    env and one dataset build (1 worker), else 20."""
    from bench.figures import Figure

    sim = bench_sim()
    size = sim["camera_size"]
    what = f"one process, {size}x{size} RGB+depth+seg, Fetch head camera, lavapipe"
    figures = [Figure("worlds", "world build (first)", sim["first_world_s"], "s", "env + renderer + shaders"),
               Figure("worlds", "world switch (mean)", sim["switch_mean_s"], "s", "reconfigure: new spec"),
               Figure("worlds", "render fps", sim["render_fps"], "frames/s", what),
               Figure("worlds", "explore fps", sim["explore_fps"], "frames/s", what + " + PNG + visibility")]
    envs = 1 if smoke else 2 if quick else 20
    for workers in (1,) if smoke else (1, 2):
        d = bench_dataset(envs, workers)
        name = f"dataset build {envs} envs, {workers} worker(s)"
        figures.append(Figure("worlds", name, d["seconds"], "s",
                              f"{d['images']} images, {d['instructions']} instructions, Ray"))
        for name, value in d["oracles"].items():
            figures.append(Figure("worlds", f"oracle R@10 {name} ({envs} envs)", value, "", "test split"))
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="dataset build with 20 environments")
    parser.add_argument("--envs", type=int, default=None, help="environments per dataset build")
    parser.add_argument("--skip-dataset", action="store_true")
    parser.add_argument("--camera-size", type=int, default=None, help="simulator part only (default: "
                        "worlds.env.CAMERA_SIZE)")
    parser.add_argument("--oracle-trial", action="store_true",
                        help="only build --envs worlds (default 8, dataset seed 1) in this process and "
                             "print the oracles R@10 over them; --waypoints, --headings, --tilts: views")
    parser.add_argument("--waypoints", type=int, default=3)
    parser.add_argument("--headings", type=int, default=10)
    parser.add_argument("--tilts", type=str, default="0.0,0.3,0.6")
    parser.add_argument("--close-views", type=int, default=3, help="per receptacle (0: room sweeps only)")
    args = parser.parse_args()
    if args.oracle_trial:
        explore = {"waypoints_per_room": args.waypoints, "headings": args.headings,
                   "tilts": [float(t) for t in args.tilts.split(",")], "close_views": args.close_views}
        r = oracle_trial(args.envs or 8, 1, explore)
        print(f"views {explore}: {r['images']} images")
        print("oracle R@10, all worlds: " + ", ".join(f"{k} {v:.3f}" for k, v in r["all"].items()))
        print("oracle R@10, test split: " + ", ".join(f"{k} {v:.3f}" for k, v in r["test"].items()))
        print("label-image pixels: " + ", ".join(f"{k} median {v['median']:.0f} p10 {v['p10']:.0f}"
                                                 for k, v in r["label_pixels"].items()))
        return
    envs = args.envs or (20 if args.full else 4)
    sim = bench_sim(camera_size=args.camera_size)
    load = os.getloadavg()[0]
    print(f"machine: {os.cpu_count()} CPUs, load average {load:.1f} at start of the dataset part; "
          f"VK_ICD_FILENAMES={os.environ.get('VK_ICD_FILENAMES', '(unset)')}")
    print(f"import sapien+mani_skill: {sim['import_s']:.2f} s")
    print(f"world build (first, incl. renderer start and shader warm-up): {sim['first_world_s']:.2f} s")
    print(f"world switch: mean {sim['switch_mean_s']:.2f} s, max {sim['switch_max_s']:.2f} s (goal <= 2 s)")
    size = sim["camera_size"]
    print(f"render {size}x{size} rgb+depth+seg: {sim['render_fps']:.1f} frames/s (one process)")
    print(f"explore (render + PNG + visibility): {sim['explore_fps']:.1f} frames/s over "
          f"{sim['explore_images']} images ({sim['explore_close']} close views); cached rerun "
          f"{sim['explore_cached_s'] * 1000:.0f} ms")
    if args.skip_dataset:
        return
    for workers in (1, 2):
        d = bench_dataset(envs, workers)
        per = d["seconds"] / envs
        print(f"dataset build {envs} envs, {workers} worker(s): {d['seconds']:.1f} s ({per:.2f} s/env, "
              f"{d['images']} images, {d['images'] / d['seconds']:.1f} images/s, {d['instructions']} "
              f"instructions); resume {d['resume_s']:.2f} s")
        print("  oracle R@10 (test split): " + ", ".join(f"{k} {v:.3f}" for k, v in d["oracles"].items()))


if __name__ == "__main__":
    main()
