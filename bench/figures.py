"""A measured figure and how benchmark results are printed (markdown) and saved (JSON).

A figure that could not be measured has `value` None and says why in `missing`; NaN, infinities and
non-numbers are turned into that too, so printing and saving never fail on a value. Each figure's goal
and which way is better come from `bench/goals.py`.
"""

from __future__ import annotations

import math
import numbers
import os
import platform
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from bench.goals import Goal, goal_for
from plugins.files import atomic_write_json

FAILED = "(benchmark failed)"  # the name of the row standing for a benchmark module that raised


@dataclass(frozen=True)
class Figure:
    bench: str
    name: str
    value: float | None
    unit: str
    what: str  # what was measured, on what
    missing: str = ""  # why there is no value (value None)

    def __post_init__(self) -> None:
        value, why = self.value, self.missing
        if isinstance(value, bool) or not isinstance(value, numbers.Real | type(None)):
            value, why = None, why or f"not a number: {value!r:.60}"
        elif value is not None:
            value = float(value)
            if not math.isfinite(value):
                value, why = None, why or f"{value} (nothing to measure it on)"
        if value is None and not why:
            why = "no value (the benchmark gave no reason)"
        object.__setattr__(self, "value", value)
        object.__setattr__(self, "missing", why if value is None else "")

    @classmethod
    def failed(cls, bench: str, error: BaseException) -> Figure:
        """The row of a benchmark module whose run raised: its figures are missing, the others are not."""
        return cls(bench, FAILED, None, "", "the module raised; its traceback went to stderr",
                   missing=f"{type(error).__name__}: {error}".strip()[:300])

    @property
    def goal(self) -> Goal | None:
        return None if self.name == FAILED else goal_for(self.bench, self.name)

    def met(self) -> bool | None:
        goal = self.goal
        return goal.met(self.value) if goal is not None else None

    def row(self) -> str:
        goal = self.goal
        if self.value is None:
            value, verdict = "missing", "missing"
        else:
            value = f"{self.value:.4g} {self.unit}".rstrip()
            verdict = {True: "met", False: "**not met**", None: "—"}[self.met()]
        wanted = goal.describe(self.unit) if goal is not None else ("—" if self.name == FAILED else "no goal rule")
        what = f"{self.what}; missing: {self.missing}" if self.missing else self.what
        return " | ".join(["", self.bench, self.name, value, wanted, verdict, _cell(what), ""]).strip()

    def to_dict(self) -> dict:
        goal = self.goal
        return {**asdict(self), "goal": goal.target if goal else None, "better": goal.better if goal else None,
                "goal_source": goal.source if goal else "", "met": self.met()}


def _cell(text: str) -> str:
    return " ".join(text.replace("|", "\\|").split())


def markdown(figures: list[Figure]) -> str:
    lines = ["| bench | figure | value | goal | met | what was measured |", "|---|---|---|---|---|---|"]
    return "\n".join(lines + [f.row() for f in figures])


def summary(figures: list[Figure]) -> str:
    """One line: how many figures met their goals, missed them, have none, or are missing."""
    verdicts = [("missing" if f.value is None else {True: "met", False: "not met", None: "no goal"}[f.met()])
                for f in figures]
    counts = {k: verdicts.count(k) for k in ("met", "not met", "no goal", "missing")}
    return f"{len(figures)} figures: " + ", ".join(f"{n} {k}" for k, n in counts.items())


def save(figures: list[Figure], path: Path, extra: dict | None = None) -> None:
    """The figures as JSON at `path`, written atomically (a temporary file, then renamed)."""
    payload = {"schema": 2, "when": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "machine": platform.node(),
               "cpus": os.cpu_count(), **(extra or {}), "figures": [f.to_dict() for f in figures]}
    atomic_write_json(path, payload, indent=2, allow_nan=False)


def main_for(run, doc: str) -> None:
    """The command line of a benchmark module: `python -m bench.NAME [--quick | --smoke]` prints its table."""
    import argparse

    parser = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    size = parser.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="smaller runs")
    size.add_argument("--smoke", action="store_true", help="the tiniest inputs: proves it runs, measures little")
    args = parser.parse_args()
    print(markdown(run(quick=args.quick, smoke=args.smoke)))
