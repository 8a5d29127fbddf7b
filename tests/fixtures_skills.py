"""Shared fixtures of the skills tests: ONE SAPIEN env per test session (a `WorldLoader`; building the env and
compiling shaders costs seconds), and a world reloaded fresh for each test that drives it.

Registered as a plugin (tests/conftest.py: `pytest_plugins = ["tests.fixtures_skills"]`; or on the command
line: `pytest -p tests.fixtures_skills`), never imported by test modules, so there is one fixture definition
and hence one env per session.
"""

from __future__ import annotations

import os

import pytest


class MappedLoader:
    """The session's WorldLoader, whose worlds come with the `oracle-spec` robot map installed: the skills
    tests test the skills on a perfect map (the `rgbd` map has its own tests, tests/test_mapping.py)."""

    def __init__(self, loader):
        self.loader = loader

    def _mapped(self, world):
        from skills.mapping_oracle import OracleSpecMapper

        world.robot_map = OracleSpecMapper().build(None, world)
        return world

    def load(self, world_id: str):
        return self._mapped(self.loader.load(world_id))

    def load_spec(self, spec):
        return self._mapped(self.loader.load_spec(spec))

    def __getattr__(self, name):
        return getattr(self.loader, name)


@pytest.fixture(scope="session")
def skills_loader(world_loader, tmp_path_factory):
    """The session's one WorldLoader (shared with the worlds tests), its worlds mapped (`MappedLoader`); the
    prepared planning URDF goes to a session cache folder."""
    os.environ.setdefault("FETCHCARRY_CACHE", str(tmp_path_factory.mktemp("fetchcarry-cache")))
    return MappedLoader(world_loader)


@pytest.fixture
def fresh_world(skills_loader):
    """`fresh_world(world_id)` loads the world anew (objects back where the spec puts them)."""
    return skills_loader.load


@pytest.fixture(scope="session")
def mapped_w5(world_loader, tmp_path_factory):
    """World w5's spec, its exploration with the default explorer (room sweeps and close views) and the rgbd
    map built from that exploration alone; made once per session (about 40 s)."""
    from skills.mapping_rgbd import RgbdMapper
    from worlds.explore import WaypointExplorer

    world = world_loader.load("w5")
    ex = WaypointExplorer({}).explore(world, str(tmp_path_factory.mktemp("map-w5")))
    return world.spec, ex, RgbdMapper().build(ex)
