"""Role `explorer`: the robot's pre-exploration of a world, producing the image gallery to retrieve from."""

from __future__ import annotations

from typing import Any, Protocol

from plugins.markers import hookspec
from plugins.provided import Provided
from plugins.types import Exploration


class Explorer(Protocol):
    def explore(self, world: Any, cache_dir: str) -> Exploration:
        """Visit the world, store each image under `cache_dir` and return their records.

        Results for the same world and config must be reused from `cache_dir` (rerun skips work) and be
        identical for the same world seed. Raises `ExplorationError` when the world cannot be explored.
        """


class ExplorationError(RuntimeError):
    """The explorer could not collect images (no reachable waypoint, renderer failure)."""


@hookspec
def fetchcarry_explorers() -> list[Provided]:
    """Offer explorers: `Provided(name, factory)` where `factory(config)` returns an `Explorer`."""
