"""Per-episode seeding of the process-wide random streams a simulator host's skills draw from.

Why: mplib's IK tries random joint starts drawn from the C library's `rand()` (through pinocchio). Unseeded,
that stream runs on from episode to episode in a host process, so what an episode's skills plan depended on
the episodes run before it: a book's drag near the edge of the reach failed or not by the stream's offset
alone, and a failure did not come back when its episode was run again alone. Seeding once per world instead
made a protocol setup's five episodes (one world, one target) near-repeats of each other. So the key is the
episode: its id in the orchestrator, its world, target and receptacle in the skills benchmark. RRTConnect's
sampling (OMPL's own generator) and the planners' wall-clock budgets stay unseeded, so an episode replays
alike most of the time, not always.
"""

from __future__ import annotations

import ctypes
import random
import zlib

import numpy as np


def episode_seed(key: str) -> int:
    """A stable 32-bit seed for `key` (Python's `hash` of a str changes between processes)."""
    return zlib.crc32(key.encode("utf-8"))


def seed_episode(key: str) -> int:
    """Seed the C library's `rand()`, Python's `random` and numpy's global generator from `key`; the seed."""
    seed = episode_seed(key)
    ctypes.CDLL(None).srand(ctypes.c_uint(seed))
    random.seed(seed)
    np.random.seed(seed)
    return seed
