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


@pytest.mark.slow
def test_a_drive_that_stopped_short_goes_on_from_where_it_stands(fresh_world):
    """A step budget too small for the path stops the base short of the goal; the drive plans again from there
    and gets closer (on the rim benchmark, carries ended 0.10-0.13 m short and failed)."""
    from skills.navigation import DriveParams, drive
    from worlds.floorplan import FloorPlan

    world = fresh_world("w3")
    start = world.base_pose()
    wp = max(FloorPlan(world.spec).waypoints(3), key=lambda w: math.hypot(w.x - start.x, w.y - start.y))
    goal = Pose2D(wp.x, wp.y, 0.0)
    res = drive(world, goal, DriveParams(max_steps=STEPS_SHORT))
    first, _ = res.detail["stopped_short"]
    assert first > 0.1 and res.detail["final_error_m"] < first - 0.05


STEPS_SHORT = 120  # control steps: about half of what the drive across w3 takes


def test_teleport_navigator_sets_the_pose(fresh_world):
    from skills.oracle_navigation import TeleportNavigator

    world = fresh_world("w3")
    goal = Pose2D(world.spec.robot_start[0] + 0.5, world.spec.robot_start[1], 0.7)
    res = TeleportNavigator({}).navigate(world, goal)
    assert res.success and res.detail["navigator"] == "teleport"
    end = world.base_pose()
    assert math.hypot(end.x - goal.x, end.y - goal.y) < 1e-3


def test_a_gap_the_base_fits_through_is_taken_on_the_tight_grid():
    """Two beds across a room with 0.65 m between them (Fetch's base is 0.56 m wide): the default grid's
    turning margin closes the gap, so `route` plans on the tight grid, through the gap."""
    import dataclasses

    from skills.navigation import TIGHT_RADIUS, path_cells_free, route
    from worlds.floorplan import FloorPlan
    from worlds.generator import generate

    spec = generate(3, "w3")
    room = spec.rooms[0]
    mid_x, mid_y = (room.x0 + room.x1) / 2, (room.y0 + room.y1) / 2
    gap, depth = 0.65, 0.6

    def bed(rid, x0, x1):
        return dataclasses.replace(spec.receptacles[0], id=rid, room=room.id, kind="bed", yaw=0.0,
                                   position=((x0 + x1) / 2, mid_y, 0.0), dims=(x1 - x0, depth, 0.5))

    beds = [bed("left", room.x0, mid_x - gap / 2), bed("right", mid_x + gap / 2, room.x1)]
    walled = dataclasses.replace(spec, receptacles=beds, objects=[])
    start, goal = (mid_x, mid_y - depth / 2 - 0.6), (mid_x, mid_y + depth / 2 + 0.6)
    default, tight = FloorPlan(walled), FloorPlan(walled, radius=TIGHT_RADIUS)
    assert default.is_free(*start) and default.is_free(*goal)
    path, plan = route([default], start, goal)
    assert path is None, "the default grid closes the gap"
    path, plan = route([default, tight], start, goal)
    assert path is not None and plan is tight and path_cells_free(tight, path)
    assert any(abs(y - mid_y) < depth / 2 and abs(x - mid_x) < gap / 2 for x, y in path) or len(path) == 2
