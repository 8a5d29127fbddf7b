"""`make bench`: run every benchmark module under bench/, print one markdown table (each figure beside its
goal, and whether it is met), write a JSON.

A module takes part by defining `run(quick: bool = False, smoke: bool = False) -> list[Figure]`. `--quick`
gives smaller runs, `--smoke` the tiniest (it proves each benchmark runs; its figures mean little);
`--only NAME` runs one module (repeatable). The JSON goes to artifacts/bench.json (or --out).

A module that fails to import or raises becomes one "(benchmark failed)" row with the error, the others'
figures are kept, the table and the JSON still come out, and the exit status is 1. A figure a module could
not measure is printed as missing with its reason (exit status unchanged).
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
import time
import traceback
from pathlib import Path

import bench
from bench.figures import Figure, markdown, save, summary

NOT_BENCHMARKS = {"__main__", "figures", "goals"}


def modules() -> list[str]:
    """Names of the modules under bench/ that may hold a benchmark (those without `run` are tools)."""
    return sorted(m.name for m in pkgutil.iter_modules(bench.__path__) if m.name not in NOT_BENCHMARKS)


def run_module(name: str, quick: bool, smoke: bool) -> tuple[list[Figure], bool] | None:
    """(figures, failed) of benchmark `name`; None where the module has no `run` (a tool, not a benchmark)."""
    try:
        module = importlib.import_module(f"bench.{name}")
    except Exception as exc:  # noqa: BLE001 - a module that does not import is a failed benchmark
        traceback.print_exc()
        return [Figure.failed(name, exc)], True
    if not hasattr(module, "run"):
        return None
    print(f"running bench.{name} ...", file=sys.stderr, flush=True)
    try:
        figures = module.run(quick=quick, smoke=smoke)
        bad = [f for f in figures if not isinstance(f, Figure)]
        if bad:
            raise TypeError(f"run() returned {len(bad)} non-Figure item(s), e.g. {bad[0]!r:.80}")
    except Exception as exc:  # noqa: BLE001 - one broken benchmark must not hide the others' figures
        traceback.print_exc()
        return [Figure.failed(name, exc)], True
    return list(figures), False


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    size = parser.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="smaller runs")
    size.add_argument("--smoke", action="store_true", help="the tiniest inputs: proves each benchmark runs")
    parser.add_argument("--only", action="append", metavar="NAME", help="run only this module (repeatable)")
    parser.add_argument("--out", type=Path, default=Path("artifacts/bench.json"))
    args = parser.parse_args(argv)
    names = modules()
    unknown = sorted(set(args.only or ()) - set(names))
    if unknown:
        parser.error(f"no benchmark module {', '.join(unknown)} (modules: {', '.join(names)})")
    figures: list[Figure] = []
    failed, seconds = [], {}
    for name in names:
        if args.only and name not in args.only:
            continue
        t0 = time.perf_counter()
        result = run_module(name, args.quick, args.smoke)
        if result is None:
            continue
        seconds[name] = round(time.perf_counter() - t0, 1)
        figures += result[0]
        if result[1]:
            failed.append(name)
    size_name = "smoke" if args.smoke else "quick" if args.quick else "full"
    print(markdown(figures))
    save(figures, args.out, {"size": size_name, "module_seconds": seconds, "failed": failed})
    print(f"\n{summary(figures)}; figures saved to {args.out}", file=sys.stderr)
    print("seconds per module: " + ", ".join(f"{k} {v:g}" for k, v in seconds.items()), file=sys.stderr)
    if failed:
        print(f"benchmarks that failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
