"""Per-episode seeding of the process's random streams (plugins/seeding.py)."""

from __future__ import annotations

import ctypes
import os
import random
import subprocess
import sys

import numpy as np
import pytest

from plugins.seeding import episode_seed, seed_episode


def _draws() -> tuple:
    return ctypes.CDLL(None).rand(), random.random(), float(np.random.random())


def test_one_key_repeats_every_stream_and_another_key_does_not():
    seed_episode("w003/obj-2/rec-1")
    first = _draws()
    _draws()  # what other episodes drew in between
    seed_episode("w003/obj-2/rec-1")
    assert _draws() == first
    seed_episode("w003/obj-2/rec-0")
    assert all(a != b for a, b in zip(_draws(), first, strict=True))


def test_the_seed_is_stable_across_processes():
    """Python's str hash is salted per process; a replay in another process must get the same seed."""
    code = "from plugins.seeding import episode_seed; print(episode_seed('s03-e2'))"
    seeds = {subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                            env={**os.environ, "PYTHONHASHSEED": salt}).stdout.strip() for salt in ("1", "2")}
    assert seeds == {str(episode_seed("s03-e2"))}


def test_mplibs_ik_random_starts_follow_the_episode_seed():
    """The stream that matters: pinocchio's random configurations, which mplib's IK starts from."""
    pytest.importorskip("mplib")
    from skills.motion import _planner
    from skills.planning_urdf import prepared_urdf

    model = _planner(str(prepared_urdf(None))).pinocchio_model
    seed_episode("s03-e2")
    first = [model.get_random_configuration() for _ in range(3)]
    seed_episode("s03-e2")
    assert all(np.array_equal(a, model.get_random_configuration()) for a in first)
