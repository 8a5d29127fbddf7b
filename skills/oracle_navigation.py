"""Navigator `teleport`: sets the base joints to the goal with no physics in between, as MS-HAB's fast
evaluation does. Registered as an oracle (`ground_truth=True`): it needs no map and no path, so it cannot
fail where a real base would (a blocked doorway, a goal inside furniture); use it to measure the manipulation
skills alone, never for a headline figure. Kept apart from the default `planar` navigator
(skills/navigation.py) so that no default plugin shares a module with an oracle one.
"""

from __future__ import annotations

import math
import time

from plugins.types import Pose2D, SkillResult
from skills.robot import robot_for


def teleport(world, goal: Pose2D, navigator: str = "teleport") -> SkillResult:
    """Set the base joints to `goal` (no physics in between), as MS-HAB's fast evaluation does."""
    t0 = time.perf_counter()
    robot = robot_for(world)
    robot.teleport_base(goal)
    end = robot.base_pose()
    return SkillResult(True, "", {"navigator": navigator, "env_steps": 0, "wall_s":
                                  round(time.perf_counter() - t0, 4),
                                  "final_error_m": round(math.hypot(end.x - goal.x, end.y - goal.y), 4)})


class TeleportNavigator:
    """`teleport`: sets the base pose directly (fast evaluation; no driving is simulated)."""

    name = "teleport"

    def __init__(self, config: dict | None = None):
        self.config = config or {}

    def navigate(self, world, goal: Pose2D) -> SkillResult:
        robot = robot_for(world)
        robot.approach = self.approach
        robot.mislocalise()  # the true pose: teleporting models no localisation
        return teleport(world, goal, self.name)

    def approach(self, world, goal: Pose2D) -> SkillResult:
        return teleport(world, goal, self.name)
