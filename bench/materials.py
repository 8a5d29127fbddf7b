"""Materials benchmark: texture cache cost, world build and switch, head-camera frames per second, and the
swatch sheet (every material in each of its colours) for a person to look at.

    python bench/materials.py [--size 320] [--switches 5] [--sheet /tmp/materials.png]

Frames per second count pose change + render + reading Color and PositionSegmentation from Fetch's head
camera at --size pixels, as bench/worlds.py does. Figures vary with the load of other processes.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
sys.path.insert(0, str(_HERE.parent))


def texture_cost() -> dict:
    """Seconds to generate every (material, colour) texture the catalog allows, cold, then cached."""
    from worlds import catalog, textures

    pairs = [(m, c) for m, spec in catalog.MATERIALS.items() for c in spec.colours]
    pairs += [(m, c) for m, c in catalog.FLOOR_FINISHES] + [(textures.WALL_FINISH, c) for c in catalog.WALL_COLOURS]
    pairs = sorted(set(pairs))
    t = time.perf_counter()
    for m, c in pairs:
        textures.albedo(m, c)
    cold = time.perf_counter() - t
    t = time.perf_counter()
    for m, c in pairs:
        textures.albedo(m, c)
    warm = time.perf_counter() - t
    return {"pairs": len(pairs), "cold_s": cold, "per_pair_ms": 1000 * cold / len(pairs), "cached_s": warm}


def bench_sim(size: int, switches: int) -> dict:
    from worlds.env import WorldLoader
    from worlds.generator import generate

    loader = WorldLoader({"camera_size": size})
    t = time.perf_counter()
    world = loader.load_spec(generate(0))
    first = time.perf_counter() - t
    times = []
    for s in range(1, switches + 1):
        spec = generate(s)
        t = time.perf_counter()
        world = loader.load_spec(spec)
        times.append(time.perf_counter() - t)
    from bench.worlds import frames_per_second

    fps = frames_per_second(world)
    return {"size": size, "first_world_s": first, "switch_mean_s": statistics.mean(times),
            "switch_max_s": max(times), "render_fps": fps, "loader": loader, "world": world}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=320)
    parser.add_argument("--switches", type=int, default=5)
    parser.add_argument("--sheet", type=Path, default=None, help="write the swatch sheet PNG here")
    args = parser.parse_args()
    tex = texture_cost()
    print(f"textures: {tex['pairs']} (material, colour) pairs generated in {tex['cold_s']:.2f} s "
          f"({tex['per_pair_ms']:.1f} ms each), cached lookups {tex['cached_s'] * 1000:.2f} ms")
    sim = bench_sim(args.size, args.switches)
    print(f"first world {sim['first_world_s']:.2f} s; world switch mean {sim['switch_mean_s']:.2f} s, "
          f"max {sim['switch_max_s']:.2f} s ({args.switches} switches); "
          f"render {sim['size']}x{sim['size']} RGB+seg {sim['render_fps']:.1f} frames/s")
    if args.sheet:
        import cv2

        from worlds import catalog
        from worlds.swatches import sheet

        pairs = [(m, c) for m, spec in catalog.MATERIALS.items() for c in spec.colours[:3]]
        img = sheet(sim["world"], pairs, 160)
        cv2.imwrite(str(args.sheet), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        print(f"wrote {args.sheet}")
    sim["loader"].close()


if __name__ == "__main__":
    main()
