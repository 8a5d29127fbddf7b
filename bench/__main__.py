"""`make bench`: run every benchmark module under bench/, print one markdown table, write a JSON.

A module takes part by defining `run(quick: bool) -> list[Figure]`. `--quick` gives smaller runs;
`--only NAME` runs one module. The JSON goes to artifacts/bench.json (or --out).
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
import traceback
from pathlib import Path

import bench
from bench.figures import markdown, save

SKIP = {"figures", "__main__"}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--only", action="append")
    parser.add_argument("--out", type=Path, default=Path("artifacts/bench.json"))
    args = parser.parse_args()
    names = [m.name for m in pkgutil.iter_modules(bench.__path__) if m.name not in SKIP]
    figures, failed = [], []
    for name in sorted(names):
        if args.only and name not in args.only:
            continue
        module = importlib.import_module(f"bench.{name}")
        if not hasattr(module, "run"):
            continue
        print(f"running bench.{name} ...", file=sys.stderr, flush=True)
        try:
            figures += module.run(quick=args.quick)
        except Exception:  # one broken benchmark must not hide the others' figures
            traceback.print_exc()
            failed.append(name)
    print(markdown(figures))
    save(figures, args.out)
    print(f"\nfigures saved to {args.out}", file=sys.stderr)
    if failed:
        print(f"benchmarks that failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
