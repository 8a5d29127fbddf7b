"""Navigation: the A* path stays on free cells; driving by velocity ends within tolerance of the goal."""

from __future__ import annotations

import math

import pytest

from plugins.types import Pose2D


def test_grid_path_avoids_occupied_cells():
    from skills.navigation import GridPlanner, path_cells_free
    from worlds.floorplan import FloorPlan
    from worlds.generator import generate

    spec = generate(3, "w3")
    plan = FloorPlan(spec)
    wps = plan.waypoints(3)
    a, b = wps[0], wps[-1]  # different rooms: the path must go through a door
    path = GridPlanner(plan).plan_path((a.x, a.y), (b.x, b.y))
    assert path is not None and len(path) >= 2
    assert path_cells_free(plan, path)
    for rec in spec.receptacles:  # and never over a footprint
        x0, y0, x1, y1 = rec.footprint
        for x, y in path:
            assert not (x0 <= x <= x1 and y0 <= y <= y1)


def test_unreachable_goal_is_a_failure_not_an_exception():
    from skills.navigation import GridPlanner
    from worlds.floorplan import FloorPlan
    from worlds.generator import generate

    plan = FloorPlan(generate(3, "w3"))
    plan.free[:, :] = False
    assert GridPlanner(plan).plan_path((1.0, 1.0), (2.0, 2.0)) is None


@pytest.mark.slow
def test_planar_navigator_drives_to_the_goal(fresh_world):
    from skills.navigation import PlanarNavigator
    from worlds.floorplan import FloorPlan

    world = fresh_world("w3")
    plan = FloorPlan(world.spec)
    wp = plan.waypoints(3)[-1]
    goal = Pose2D(wp.x, wp.y, 1.0)
    res = PlanarNavigator({}).navigate(world, goal)
    assert res.success, res.reason
    end = world.base_pose()
    assert math.hypot(end.x - goal.x, end.y - goal.y) < 0.1
    assert abs(math.remainder(end.yaw - goal.yaw, 2 * math.pi)) < 0.1
    assert res.detail["navigator"] == "planar" and res.detail["env_steps"] > 0


def test_teleport_navigator_sets_the_pose(fresh_world):
    from skills.navigation import TeleportNavigator

    world = fresh_world("w3")
    goal = Pose2D(world.spec.robot_start[0] + 0.5, world.spec.robot_start[1], 0.7)
    res = TeleportNavigator({}).navigate(world, goal)
    assert res.success and res.detail["navigator"] == "teleport"
    end = world.base_pose()
    assert math.hypot(end.x - goal.x, end.y - goal.y) < 1e-3
