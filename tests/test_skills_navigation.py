"""Navigation: the A* path stays on free cells; driving by velocity ends within tolerance of the goal."""

from __future__ import annotations

import math

import numpy as np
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


def test_pose_noise_is_drawn_per_goal_and_seed_and_checked():
    from skills.navigation import PoseNoise

    goal = Pose2D(1.0, 2.0, 0.5)
    assert PoseNoise.from_dict({}).draw(goal) == (0.0, 0.0, 0.0)  # the default: the true pose
    noise = PoseNoise.from_dict({"pose_noise": 0.05, "pose_noise_yaw": 0.02, "pose_noise_seed": 1})
    drawn = noise.draw(goal)
    assert drawn == noise.draw(goal) and drawn != noise.draw(Pose2D(1.5, 2.0, 0.5))
    assert drawn != PoseNoise(0.05, 0.02, 2).draw(goal)
    assert PoseNoise(0.05, 0.0, 1).draw(goal)[2] == 0.0
    many = np.array([PoseNoise(0.05, 0.0, seed).draw(goal)[:2] for seed in range(400)])
    assert 0.04 < many.std() < 0.06 and abs(many.mean()) < 0.01  # metres of spread per axis, unbiased
    for bad in ({"pose_noise": -0.1}, {"pose_noise": "far"}, {"pose_noise_yaw": float("nan")}):
        with pytest.raises(ValueError, match="planar: pose_noise"):
            PoseNoise.from_dict(bad)


@pytest.mark.slow
def test_with_pose_noise_the_robot_ends_on_the_goal_believing_itself_off_by_the_error(fresh_world):
    """The drive ends on the goal; there the robot's estimate of its base is off by the drawn error (about the
    robot, not the world's origin), and the hand and head camera it reads move by the same transform, so they
    agree with its base. After `teleport` belief and truth are one again."""
    from skills.navigation import PlanarNavigator, PoseNoise
    from skills.oracle_navigation import TeleportNavigator
    from skills.robot import robot_for
    from worlds.floorplan import FloorPlan

    world = fresh_world("w3")
    wp = FloorPlan(world.spec).waypoints(3)[-1]
    goal = Pose2D(wp.x, wp.y, 1.0)
    config = {"pose_noise": 0.08, "pose_noise_yaw": 0.05, "pose_noise_seed": 3}
    res = PlanarNavigator(config).navigate(world, goal)
    assert res.success, res.reason
    robot = robot_for(world)
    dx, dy, dyaw = PoseNoise.from_dict(config).draw(goal)
    assert math.hypot(dx, dy) > 0.01 and res.detail["pose_error"] == [round(v, 4) for v in (dx, dy, dyaw)]
    true, believed = world.base_pose(), robot.base_pose()
    assert math.hypot(true.x - goal.x, true.y - goal.y) < 0.1  # the drive itself ends on the goal
    assert abs(believed.x - true.x - dx) < 1e-6 and abs(believed.y - true.y - dy) < 1e-6
    assert abs(believed.yaw - true.yaw - dyaw) < 1e-6
    hand_believed = robot.base_link_pose().inv() * robot.tcp_pose()
    hand_true = robot.agent.base_link.pose.sp.inv() * robot.agent.tcp.pose.sp
    assert np.allclose(hand_believed.p, hand_true.p, atol=1e-5)
    camera = robot.head_camera_pose().p
    true_camera = world.head_camera().camera.get_global_pose().sp.p
    lever = math.hypot(true_camera[0] - true.x, true_camera[1] - true.y)  # the camera turns about the base
    assert math.dist(camera[:2], true_camera[:2]) <= math.hypot(dx, dy) + lever * abs(dyaw) + 1e-6
    TeleportNavigator({}).navigate(world, goal)
    assert robot.base_pose() == world.base_pose()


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
