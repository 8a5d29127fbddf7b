"""A measured figure and how benchmark results are printed (markdown) and saved (JSON)."""

from __future__ import annotations

import json
import platform
import time
from dataclasses import asdict, dataclass
from pathlib import Path


@dataclass(frozen=True)
class Figure:
    bench: str
    name: str
    value: float
    unit: str
    what: str  # what was measured, on what

    def row(self) -> str:
        return f"| {self.bench} | {self.name} | {self.value:.4g} {self.unit} | {self.what} |"


def markdown(figures: list[Figure]) -> str:
    lines = ["| bench | figure | value | what was measured |", "|---|---|---|---|"]
    return "\n".join(lines + [f.row() for f in figures])


def save(figures: list[Figure], path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"when": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "machine": platform.node(),
               "cpus": __import__("os").cpu_count(), "figures": [asdict(f) for f in figures]}
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(payload, indent=2))
    tmp.replace(path)


def main_for(run, doc: str) -> None:
    """The command line of a benchmark module: `python -m bench.NAME [--quick]` prints its table."""
    import argparse

    parser = argparse.ArgumentParser(description=doc)
    parser.add_argument("--quick", action="store_true")
    print(markdown(run(parser.parse_args().quick)))
