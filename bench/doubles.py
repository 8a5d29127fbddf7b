"""The benchmarks' plugin path and their one plugin double.

`use_test_doubles()` adds the fake plugins of orchestrator/fakes.py and this module's own to every
process's plugin path (Ray workers inherit the environment), the way the test suite does, and this checkout
first on every process's import path (so a Ray worker imports the code being measured).

This module's plugin: the `gallery` retriever, for benchmarks of the skills on real (procedural) worlds
behind the `oracle` selector. The fake `phrase` retriever cannot rank those: it reads what an image shows
from the fake explorer's image ids (`<world>-<i>`), and a procedural world's image ids
(`w000_wp1_h2_t0`) say nothing of the kind. A benchmark's own double, it stays out of the shipped packages.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

from plugins import Provided, hookimpl
from plugins.types import Ranked, Ranking

ROOT = Path(__file__).resolve().parents[1]
PLUGIN_MODULES = "orchestrator.fakes,bench.doubles"


def use_test_doubles() -> None:
    # added to what is there, not in its place: the test suite imports the bench modules in a process whose
    # plugin path also names tests.doubles, which the tests after them need
    given = [m.strip() for m in os.environ.get("FETCHCARRY_PLUGINS", "").split(",") if m.strip()]
    os.environ["FETCHCARRY_PLUGINS"] = ",".join(dict.fromkeys([*given, *PLUGIN_MODULES.split(",")]))
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))


class GalleryRetriever:
    """Ranks every image of any world, in image-id order, all scored 0: with K at least the gallery's size
    the selector sees them all, and `oracle` takes the first that truly shows each entity. No retrieval is
    measured or read."""

    def __init__(self, config: dict[str, Any]):
        pass

    def rank(self, queries, images, k):
        ordered = sorted(images, key=lambda im: im.image_id)[:k]
        return [Ranking(q.mode, tuple(Ranked(im.image_id, 0.0) for im in ordered)) for q in queries]


@hookimpl
def fetchcarry_retrievers():
    return [Provided("gallery", GalleryRetriever, "benchmark double: every image in image-id order")]
