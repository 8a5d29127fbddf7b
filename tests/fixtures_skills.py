"""Shared fixtures of the skills tests: ONE SAPIEN env per test session (a `WorldLoader`; building the env and
compiling shaders costs seconds), and a world reloaded fresh for each test that drives it.

Registered as a plugin (tests/conftest.py: `pytest_plugins = ["tests.fixtures_skills"]`; or on the command
line: `pytest -p tests.fixtures_skills`), never imported by test modules, so there is one fixture definition
and hence one env per session.
"""

from __future__ import annotations

import os

import pytest


@pytest.fixture(scope="session")
def skills_loader(world_loader, tmp_path_factory):
    """The session's one WorldLoader (shared with the worlds tests); the prepared planning URDF goes to a
    session cache folder."""
    os.environ.setdefault("FETCHCARRY_CACHE", str(tmp_path_factory.mktemp("fetchcarry-cache")))
    return world_loader


@pytest.fixture
def fresh_world(skills_loader):
    """`fresh_world(world_id)` loads the world anew (objects back where the spec puts them)."""
    return skills_loader.load
