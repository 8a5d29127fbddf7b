"""Keeping a held object off the furniture on the way to a put-down and away from it after (skills/
perception_placing.py `held_standoff`, `lift_over`, `way_up`): a small kettle held by its knob hangs lower
than a 1.17 m shelf's top in the carry pose; its spout hit the shelf as the base drove in and as the hand
swept up over the edge, and it turned between the fingers and fell when let go. A finger left inside a large
mug dragged it off a 1.1 m top when the base backed away."""

import math

import numpy as np
import pytest
import sapien

from plugins.types import Pose2D
from skills.perception_placing import (
    ABOVE,
    HELD_CLEAR,
    LEAVE_RISES,
    LIFT_SHARES,
    clears_top,
    held_standoff,
    lift_over,
    way_up,
)
from worlds.fetch import STANDOFF

KETTLE = {"below_tcp": 0.19, "radius": 0.072, "height": 0.176, "in_hand": [0.09, 0.0, 0.0]}  # hand pointing down


class _Robot:
    """The base at `base` (x, y, yaw), the hand (pointing down) `ahead` metres in front of it at height `z`."""

    def __init__(self, base=(1.0, 2.0, 0.5), ahead=0.28, z=1.27):
        self.base = Pose2D(*base)
        self.hand = np.array([base[0] + ahead * math.cos(base[2]), base[1] + ahead * math.sin(base[2]), z])
        self.followed = []

    def base_pose(self) -> Pose2D:
        return self.base

    def tcp_pose(self) -> sapien.Pose:
        return sapien.Pose(self.hand, [0.7071068, 0.0, 0.7071068, 0.0])  # gripper_link x pointing down

    def follow(self, path, **_) -> None:
        self.followed.append(path)
        self.hand = np.asarray(path, dtype=np.float64)


class _Planner:
    """Straight moves reach up to `max_z` only."""

    def __init__(self, max_z: float):
        self.max_z, self.last_status = max_z, ""

    def plan_pose(self, pose: sapien.Pose, rrt: bool = True, use_attach: bool = False):
        assert not rrt and use_attach  # a straight move, with the held box checked
        if pose.p[2] > self.max_z + 1e-9:
            self.last_status = "IK Failed"
            return None
        return np.array(pose.p)


def test_a_held_object_below_the_top_moves_the_stand_off_out_by_its_reach_ahead():
    robot = _Robot()
    standoff = held_standoff(robot, KETTLE, top_z=1.17)
    # the object's centre hangs beside the hand's axis: 0.09 m below gripper_link along x, which points down
    assert standoff == pytest.approx(0.28 + KETTLE["radius"] + HELD_CLEAR, abs=1e-6)
    assert standoff > STANDOFF


def test_an_object_carried_over_the_top_keeps_the_standard_stand_off():
    assert held_standoff(_Robot(), KETTLE, top_z=0.75) == STANDOFF  # a table: the kettle passes over it
    near = _Robot(ahead=0.1)
    assert held_standoff(near, KETTLE, top_z=1.17) == STANDOFF  # not as far out as the standard one anyway


def test_the_hand_rises_until_the_object_clears_the_top():
    robot = _Robot(z=1.27)
    rise = lift_over(robot, _Planner(max_z=2.0), KETTLE, top_z=1.17)
    assert rise == pytest.approx(1.17 + HELD_CLEAR - (1.27 - KETTLE["below_tcp"]), abs=1e-3)
    assert robot.hand[2] - KETTLE["below_tcp"] == pytest.approx(1.17 + HELD_CLEAR, abs=1e-3)
    assert clears_top(robot, KETTLE, 1.17)  # the placer may creep in over the top now


def test_where_the_arm_cannot_get_that_high_it_rises_part_of_the_way():
    robot = _Robot(z=1.27)
    full = 1.17 + HELD_CLEAR - (1.27 - KETTLE["below_tcp"])
    rise = lift_over(robot, _Planner(max_z=1.27 + 0.6 * full), KETTLE, top_z=1.17)
    assert rise == pytest.approx(0.5 * full, abs=1e-3)  # the highest share in LIFT_SHARES that fits
    assert not clears_top(robot, KETTLE, 1.17)  # ... still lower than the top: no creeping in
    assert 0.5 in LIFT_SHARES


def test_no_rise_when_it_already_clears_the_top_or_cannot_rise_at_all():
    robot = _Robot(z=1.27)
    assert lift_over(robot, _Planner(max_z=2.0), KETTLE, top_z=0.9) == 0.0
    assert lift_over(robot, _Planner(max_z=1.27), KETTLE, top_z=1.17) == 0.0
    assert robot.followed == []


class _UpPlanner:
    """Straight moves to poses up to `max_z` high; records the heights asked for."""

    def __init__(self, max_z: float):
        self.max_z, self.asked = max_z, []

    def plan_pose(self, pose: sapien.Pose, rrt: bool = True, **_):
        assert not rrt
        self.asked.append(round(float(pose.p[2]), 3))
        return None if pose.p[2] > self.max_z + 1e-9 else np.array([pose.p])


def test_after_letting_go_the_hand_rises_clear_of_the_top_or_at_least_of_the_rim():
    release = sapien.Pose([1.2, 0.3, 1.235])
    mug = {"height": 0.122}
    high = way_up(_UpPlanner(max_z=2.0), release, mug)
    assert float(high[-1][2]) == pytest.approx(1.235 + ABOVE + 0.122)  # well clear of its top
    low = _UpPlanner(max_z=1.235 + 0.06)  # a 1.1 m top at 0.6 m reach: 10 cm higher is out of reach
    path = way_up(low, release, mug)
    assert float(path[-1][2]) == pytest.approx(1.235 + LEAVE_RISES[0])
    assert low.asked[:2] == [round(1.235 + ABOVE + 0.122, 3), round(1.235 + ABOVE, 3)]  # the high ones first
    assert way_up(_UpPlanner(max_z=1.235 + 0.01), release, mug) is None


def test_a_stand_off_within_reach_comes_before_one_with_room_to_turn_out_of_reach():
    """A bowl in a long dining table's middle, the wall and a neighbour along two sides: the side stand-off
    0.6 m from it has a wall behind it (no lead point to turn at), the end one has room and is 1.5 m from it;
    the side one is driven to (the end one failed as out of reach without a try)."""
    from types import SimpleNamespace

    from skills.approach import OUT_OF_REACH, stand_offs

    table = SimpleNamespace(footprint=(0.07, 2.0, 1.07, 3.96))
    spec = SimpleNamespace(receptacle=lambda rid: table)
    plan = SimpleNamespace(is_free=lambda x, y: 0.07 <= x and y <= 3.96 and not (0.0 <= x <= 1.07 and 2.0 <= y))
    lead_plan = SimpleNamespace(is_free=lambda x, y: x < 1.6)  # the wall 0.55 m out on the east
    options = stand_offs(spec, "rec3", (0.8, 3.17), plan, lead_plan)
    assert options[0].side == "east" and options[0].reach < 0.7 and not options[0].lead_free
    far = [o for o in options if o.reach > OUT_OF_REACH]
    assert far and far[0].lead_free and options.index(far[0]) > 0
