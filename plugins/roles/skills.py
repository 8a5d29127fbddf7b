"""Roles `navigator`, `grasper`, `placer`: the manipulation skills run on the world host's simulator.

Each returns a `SkillResult`; a failure the robot can have (object slipped, goal unreachable) is a
`SkillResult(success=False, reason=...)`, not an exception. Exceptions are for bugs and broken input.
"""

from __future__ import annotations

from typing import Any, Protocol

from plugins.markers import hookspec
from plugins.provided import Provided
from plugins.types import Pose2D, SkillResult


class Navigator(Protocol):
    def navigate(self, world: Any, goal: Pose2D) -> SkillResult:
        """Move the robot base to `goal` (the pose an exploration image was taken from)."""


class Grasper(Protocol):
    def grasp(self, world: Any, target_id: str) -> SkillResult:
        """Grasp and lift the object `target_id` from where the robot stands."""


class Placer(Protocol):
    def place(self, world: Any, receptacle_id: str) -> SkillResult:
        """Put the held object on `receptacle_id`; the navigator has already brought the robot to the
        pose of the selected receptacle image. Success means the object rests on the receptacle, as the
        simulator's state says, and stays there for a short settle time.
        """


@hookspec
def fetchcarry_navigators() -> list[Provided]:
    """Offer navigators: `Provided(name, factory)` where `factory(config)` returns a `Navigator`."""


@hookspec
def fetchcarry_graspers() -> list[Provided]:
    """Offer graspers: `Provided(name, factory)` where `factory(config)` returns a `Grasper`."""


@hookspec
def fetchcarry_placers() -> list[Provided]:
    """Offer placers: `Provided(name, factory)` where `factory(config)` returns a `Placer`."""
