"""The after-the-fact scoring (`worlds.scoring`) against a robot that is wrong about itself: each verdict is
set up directly in a world by setting actor poses, the skill's own report says "done", and the score must
follow the simulator instead. Each case has its true positive beside it, so a scoring that trusts the report
(or that fails everything) goes red either way.

The world is w5: obj0 and obj5 are both large blue mugs (a look-alike pair), on rec0 and rec3."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plugins.types import SkillResult

pytestmark = pytest.mark.slow  # builds a world in the session's simulator

WORLD = "w5"
TARGET = "obj0"  # a large blue mug on the dining table rec0
LOOK_ALIKE = "obj5"  # another large blue mug, on the table rec3
RECEPTACLE = "rec2"  # the episode's receptacle: a table holding the toy duck obj3
OTHER = "rec11"  # another receptacle: a coffee table holding one can

DONE = SkillResult(True, "", {"released": True})  # what a placer or grasper that believes it is done says


def _steps(world):
    from skills.robot import robot_for

    robot = robot_for(world)
    return lambda n: robot.step(n=n)


def _clear_spot(world, receptacle_id: str, margin: float = 0.1) -> tuple[float, float]:
    """World xy on the receptacle's top farthest from the objects lying there, `margin` inside its edges."""
    rec = world.spec.receptacle(receptacle_id)
    x0, y0, x1, y1 = rec.surface
    others = [world.actor(o.id).pose.sp.p[:2] for o in world.spec.objects if o.on == receptacle_id]
    best, far = None, -1.0
    for lx in np.linspace(x0 + margin, x1 - margin, 9):
        for ly in np.linspace(y0 + margin, y1 - margin, 9):
            xy = np.array(rec.to_world(float(lx), float(ly)))
            d = min((float(np.linalg.norm(xy - p)) for p in others), default=math.inf)
            if d > far:
                best, far = xy, d
    assert far > 0.12, (receptacle_id, far)  # room for a mug beside what lies there
    return float(best[0]), float(best[1])


def _put(world, obj_id: str, xy: tuple[float, float], bottom: float):
    """Move the object upright-as-it-was to `xy` with its lowest point at height `bottom`; returns the actor."""
    import sapien

    from worlds.shapes import lowest_point

    actor = world.actor(obj_id)
    q = actor.pose.sp.q
    actor.set_pose(sapien.Pose([xy[0], xy[1], bottom + 0.3], q))
    actor.set_pose(sapien.Pose([xy[0], xy[1], bottom + 0.3 - (lowest_point(actor) - bottom)], q))
    return actor


def _rest_on(world, obj_id: str, receptacle_id: str):
    """The object lying on the receptacle's top, at a clear spot, 2 mm above it (it settles in the score)."""
    return _put(world, obj_id, _clear_spot(world, receptacle_id), world.spec.receptacle(receptacle_id).top_height
                + 0.002)


def test_an_object_still_held_above_or_on_the_receptacle_is_not_placed(fresh_world):
    """(a) The placer believes it put the target down, but the hand still holds it: 10 cm above the right
    receptacle's top, and then level with the top (inside the footprint, still, at the right height: only the
    missing contact tells). Both are failures; let go there, it rests, and that is the success — also when the
    placer's own look afterwards did not confirm it."""
    from skills.robot import robot_for
    from worlds.scoring import score_place
    from worlds.shapes import lowest_point

    world = fresh_world(WORLD)
    rec = world.spec.receptacle(RECEPTACLE)
    robot = robot_for(world)
    xy = _clear_spot(world, RECEPTACLE)
    actor = _put(world, TARGET, xy, rec.top_height + 0.10)
    robot.attach(TARGET, actor, kinematic=True)  # the hand has not let go: the mug moves with the gripper
    above = score_place(world, DONE, TARGET, RECEPTACLE, _steps(world))
    assert not above.success, above.detail.get("scored")
    assert above.reason == "target does not rest on the receptacle (ground truth)"
    assert above.detail["believed"] is True and above.detail["scored"]["touching"] is False
    assert above.detail["scored"]["height_error_m"] > 0.08

    robot.release()
    actor = _put(world, TARGET, xy, rec.top_height + 0.001)
    robot.attach(TARGET, actor, kinematic=True)
    level = score_place(world, DONE, TARGET, RECEPTACLE, _steps(world))
    scored = level.detail["scored"]
    assert scored["inside_footprint"] and scored["height_error_m"] < 0.01 and scored["settle_speed_mps"] < 0.01
    assert not scored["touching"] and not level.success, scored  # held at the top, not put on it

    robot.release()  # let go where it was held: it lies on the top
    placed = score_place(world, DONE, TARGET, RECEPTACLE, _steps(world))
    assert placed.success, placed.detail.get("scored")
    assert placed.detail["scored"]["touching"] and abs(lowest_point(actor) - rec.top_height) < 0.01
    unsure = score_place(world, SkillResult(False, "not seen on the top", {"released": True}), TARGET, RECEPTACLE,
                         _steps(world))
    assert unsure.success and unsure.detail["believed"] is False


def test_the_target_resting_on_another_receptacle_is_the_wrong_receptacle(fresh_world):
    """(b) The target lies still on OTHER's top; the placer believes it put it on RECEPTACLE: "wrong
    receptacle". For an episode whose receptacle is OTHER the same pose is the success."""
    from worlds.scoring import place_failure, score_place

    world = fresh_world(WORLD)
    _rest_on(world, TARGET, OTHER)
    wrong = score_place(world, DONE, TARGET, RECEPTACLE, _steps(world))
    assert not wrong.success and wrong.reason == "wrong receptacle", (wrong.reason, wrong.detail.get("scored"))
    assert not wrong.detail["scored"]["inside_footprint"] and wrong.detail["believed"] is True
    assert place_failure(world, TARGET, RECEPTACLE) == "wrong receptacle"
    right = score_place(world, DONE, TARGET, OTHER, _steps(world))
    assert right.success and right.detail["scored"]["rests"], right.detail.get("scored")


def test_a_look_alike_taken_instead_of_the_target_is_the_wrong_object(fresh_world):
    """(c) The other large blue mug is lifted off its table, the grasper believes it holds the target: "wrong
    object"; carried to the receptacle and put down there, the placement is "wrong object" too. The target
    lifted is the success, and only the target counts as taken."""
    from worlds.scoring import score_grasp, score_place

    world = fresh_world(WORLD)
    target, other = world.spec.object(TARGET), world.spec.object(LOOK_ALIKE)
    assert (target.category, target.colour, target.size) == (other.category, other.colour, other.size)
    start, back = world.spec.receptacle(other.on), world.actor(LOOK_ALIKE).pose.sp
    _put(world, LOOK_ALIKE, other.position[:2], start.top_height + 0.25)  # in the hand, over its table
    grasp = score_grasp(world, SkillResult(True, "", {"closed": True}), TARGET)
    assert not grasp.success and grasp.reason == "wrong object", grasp.reason
    assert grasp.detail["scored"] == {"target_taken": False, "taken": [LOOK_ALIKE]}

    _rest_on(world, LOOK_ALIKE, RECEPTACLE)  # the look-alike carried and put down on the episode's receptacle
    place = score_place(world, DONE, TARGET, RECEPTACLE, _steps(world))
    assert not place.success and place.reason == "wrong object", place.reason

    world.actor(LOOK_ALIKE).set_pose(back)  # back where it stood
    lifted = world.spec.receptacle(target.on)
    _put(world, TARGET, target.position[:2], lifted.top_height + 0.25)
    right = score_grasp(world, SkillResult(True, "", {"closed": True}), TARGET)
    assert right.success, right.reason
    assert right.detail["scored"] == {"target_taken": True, "taken": [TARGET]}


def test_fingers_closed_on_nothing_is_no_grasp(fresh_world):
    """(d) The gripper closed where the target was believed to be, and nothing came off its surface: the
    grasper says it holds something, the score says the target is not held. The target nudged along its top
    (moved, not taken) is no grasp either; the target lifted is."""
    from skills.robot import GRIPPER_CLOSED, robot_for
    from worlds.scoring import score_grasp

    world = fresh_world(WORLD)
    robot = robot_for(world)
    robot.gripper = GRIPPER_CLOSED
    robot.step(n=10)
    assert robot.gripper_opening() < 0.01  # the fingers are shut, on nothing
    believed = SkillResult(True, "", {"closed": True, "opening_m": robot.gripper_opening()})
    empty = score_grasp(world, believed, TARGET)
    assert not empty.success and empty.reason == "target not held (ground truth)", empty.reason
    assert empty.detail["scored"] == {"target_taken": False, "taken": []}

    target = world.spec.object(TARGET)
    top = world.spec.receptacle(target.on).top_height
    x, y = target.position[:2]
    _put(world, TARGET, (x + 0.04, y), top + 0.001)  # pushed 4 cm along the table by the closing fingers
    pushed = score_grasp(world, believed, TARGET)
    assert not pushed.success and pushed.reason == "target not held (ground truth)", pushed.reason

    _put(world, TARGET, (x, y), top + 0.25)
    held = score_grasp(world, believed, TARGET)
    assert held.success and held.detail["scored"]["target_taken"], held.reason
