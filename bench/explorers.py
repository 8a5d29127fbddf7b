"""Explorers benchmark: the spec-free `frontier` explorer (skills/frontier.py) beside the spec-planned
`waypoints` one (worlds/explore.py) on the same generated homes.

For each world of a seed neither was tuned on (default: generator seeds from 9000), both explore it with their
default config into fresh folders (one process, one simulator, in turn), and the `rgbd` map is built from
each exploration alone. Then, from the spec (after the fact, bench/mapping.py `compare`):
- images and close views per world, and the explorer's build time per world (rendering, PNGs, and for
  `frontier` its own mapping as it goes);
- surfaces found: receptacles with an rgbd-map surface over their middle within 5 cm of their top;
- free floor found: of the spec's floor where a 0.3 m base fits, the share the rgbd map calls free.

    PYTHONPATH=. python -m bench.explorers [--worlds N] [--first-world SEED]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from bench.figures import Figure

BENCH = "explorers"
EXPLORERS = ("waypoints", "frontier")


def _explorer(name: str):
    from skills.frontier import FrontierExplorer
    from worlds.explore import WaypointExplorer

    return {"waypoints": WaypointExplorer, "frontier": FrontierExplorer}[name]({})


def measure(world_ids: list[str], log=None) -> list[dict]:
    from bench.mapping import compare
    from skills.mapping_rgbd import RgbdMapper
    from worlds.dataset import process_loader

    loader = process_loader()
    rows = []
    with tempfile.TemporaryDirectory(prefix="fc-bench-explorers-") as tmp:
        for wid in world_ids:
            world = loader.load(wid)
            for name in EXPLORERS:
                t0 = time.perf_counter()
                ex = _explorer(name).explore(world, str(Path(tmp) / name / wid))
                seconds = time.perf_counter() - t0
                r = compare(RgbdMapper().build(ex), world.spec)
                row = {"world": wid, "rooms": len(world.spec.rooms), "explorer": name, "images": len(ex.images),
                       "close": sum(im.meta.get("view") == "close" for im in ex.images), "seconds": seconds,
                       "found": len(r["errors"]) / max(r["receptacles"], 1), "receptacles": r["receptacles"],
                       "surfaces": len(r["errors"]), "free_found": r["free_found"], "free_agrees": r["free_agrees"]}
                rows.append(row)
                if log:
                    log(f"{wid} ({row['rooms']} rooms) {name:9s}: {row['images']} images ({row['close']} close) "
                        f"in {seconds:.1f} s; surfaces {row['surfaces']}/{row['receptacles']}, free floor found "
                        f"{row['free_found']:.3f}")
    return rows


def figures(rows: list[dict]) -> list[Figure]:
    out = []
    worlds = len({r["world"] for r in rows})
    for name in EXPLORERS:
        mine = [r for r in rows if r["explorer"] == name]
        where = f"{worlds} worlds, default config, one process, lavapipe; rgbd map of the exploration vs the spec"
        if not mine:
            continue
        out += [
            Figure(BENCH, f"{name}: images per world (mean)", statistics.mean(r["images"] for r in mine), "images",
                   f"close views {statistics.mean(r['close'] for r in mine):.1f} of them; {where}"),
            Figure(BENCH, f"{name}: build time per world (mean)", statistics.mean(r["seconds"] for r in mine), "s",
                   where),
            Figure(BENCH, f"{name}: surfaces found", sum(r["surfaces"] for r in mine)
                   / max(sum(r["receptacles"] for r in mine), 1), "ratio",
                   f"receptacles with a map surface within 5 cm of their top; {where}"),
            Figure(BENCH, f"{name}: free floor found", statistics.mean(r["free_found"] for r in mine), "ratio",
                   f"spec floor where a 0.3 m base fits that the map calls free, mean over worlds; {where}"),
        ]
    return out


def run(quick: bool = False, smoke: bool = False, worlds: int | None = None, first_world: int = 9000,
        log=None) -> list[Figure]:
    m = worlds or (1 if smoke else 3 if quick else 8)
    return figures(measure([f"w{first_world + k}" for k in range(m)], log))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--worlds", type=int, default=8)
    parser.add_argument("--first-world", type=int, default=9000, help="generator seed of the first world")
    args = parser.parse_args()
    if args.worlds < 1:
        parser.error("--worlds must be >= 1")
    from bench.figures import markdown

    print(markdown(run(worlds=args.worlds, first_world=args.first_world,
                       log=lambda s: print(s, file=sys.stderr, flush=True))))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
