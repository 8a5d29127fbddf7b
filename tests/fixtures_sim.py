"""Session-wide simulator fixtures: ONE ManiSkill env per test session (env creation and shader compilation
cost seconds), shared by every worlds test. The dataset builder's per-process loader is the same object."""

from __future__ import annotations

import pytest

from worlds.generator import GeneratorParams

# Small but complete worlds for quick tests: one or two rooms, few pieces.
SMALL = GeneratorParams(rooms=(1, 2), receptacles_per_room=(3, 4), objects_per_receptacle=(1, 2))
TINY_EXPLORE = {"waypoints_per_room": 1, "headings": 3, "tilts": [0.3]}


@pytest.fixture(scope="session")
def world_loader():
    from worlds.dataset import process_loader

    loader = process_loader()  # worlds.env.CAMERA_SIZE, as the dataset builder's default
    yield loader
    loader.close()


@pytest.fixture(scope="session")
def small_dataset(world_loader, tmp_path_factory):
    """Five worlds with the benchmark's default generator and explorer settings, built once."""
    from worlds.dataset import BuildConfig, build_dataset

    out = tmp_path_factory.mktemp("dataset")
    summaries = []
    manifest = build_dataset(5, out, BuildConfig(seed=7), progress=summaries.append)
    return out, manifest, summaries
