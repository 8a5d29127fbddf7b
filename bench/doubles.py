"""Benchmarks that measure orchestration use the test-double plugins of tests/doubles.py; this puts them on
every process's plugin path (Ray workers inherit the environment), the way the test suite does."""

from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def use_test_doubles() -> None:
    os.environ["FETCHCARRY_PLUGINS"] = "tests.doubles"
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
