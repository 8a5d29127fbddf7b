"""Grasp and place, asserted from simulator state: the object is lifted off its surface and held; after
placing it rests on the chosen receptacle. The perception skills from a sighting of the selected images
(the episode scored from ground truth), the oracle ones by entity id. Also the plugin registration and the
planning-URDF cache."""

from __future__ import annotations

import pytest

from plugins.types import Pose2D

WORLD = "w5"
TARGET = "obj3"  # a medium toy duck on a table (graspable: 6.8 cm wide)
RECEPTACLE = "rec11"  # a coffee table with one object: room to place


def test_plugins_are_registered():
    from plugins import Registry

    reg = Registry(extra_modules=("skills.plugin",), entry_points=False)
    assert {"planar", "teleport"} <= set(reg.names("navigator"))
    assert {"perception", "oracle-mplib", "kinematic-attach"} <= set(reg.names("grasper"))
    assert {"perception", "oracle-surface"} <= set(reg.names("placer"))
    for role, name in (("grasper", "oracle-mplib"), ("placer", "oracle-surface"), ("grasper", "kinematic-attach")):
        assert "oracle: reads simulator ground truth" in reg.get(role, name).provided.description
    for role in ("grasper", "placer"):
        assert "oracle" not in reg.get(role, "perception").provided.description


def test_planning_urdf_is_prepared_once(tmp_path):
    import xml.etree.ElementTree as ET

    from skills.planning_urdf import prepared_urdf

    first = prepared_urdf(tmp_path)
    assert prepared_urdf(tmp_path) == first  # cached
    root = ET.parse(first).getroot()
    kinds = {j.get("name"): j.get("type") for j in root.findall("joint")}
    assert kinds["root_x_axis_joint"] == kinds["torso_lift_joint"] == "fixed"
    assert "continuous" not in kinds.values()
    assert first.with_suffix(".srdf").is_file()
    assert [p.name for p in tmp_path.iterdir()] == [first.parent.name]  # no temporary folders left
    # a planner for the torso down (a low table's edge pinched) has its own copy, the shoulder 0.27 m lower
    low = prepared_urdf(tmp_path, torso=0.1)
    assert low != first and low.is_file()

    def torso_z(urdf) -> float:
        joint = next(j for j in ET.parse(urdf).getroot().findall("joint") if j.get("name") == "torso_lift_joint")
        return float(joint.find("origin").get("xyz").split()[2])

    assert torso_z(first) - torso_z(low) == pytest.approx(0.37 - 0.1, abs=1e-4)


def _oracle_episode(world, navigator, grasper, placer) -> dict:
    """navigate -> grasp -> navigate -> place with the oracle skills called by entity id."""
    from skills.episode import image_pose_for

    obj, rec = world.spec.object(TARGET), world.spec.receptacle(RECEPTACLE)
    out = {}
    assert navigator.navigate(world, image_pose_for(world.spec, obj.position[:2], obj.room)).success
    out["grasp"] = grasper.grasp_entity(world, TARGET)
    if out["grasp"].success:
        assert navigator.navigate(world, image_pose_for(world.spec, rec.position[:2], rec.room)).success
        out["place"] = placer.place_on(world, RECEPTACLE)
    return out


@pytest.mark.slow
def test_kinematic_attach_and_surface_place(fresh_world):
    from skills.oracle_grasping import KinematicAttachGrasper
    from skills.oracle_navigation import TeleportNavigator
    from skills.oracle_placing import SurfacePlacer
    from worlds.shapes import lowest_point

    world = fresh_world(WORLD)
    ep = _oracle_episode(world, TeleportNavigator(), KinematicAttachGrasper(), SurfacePlacer())
    assert ep["grasp"].success, ep["grasp"].reason
    assert ep["grasp"].detail["lifted_m"] > 0.05
    assert ep["place"].success, ep["place"].reason
    pos = world.actor(TARGET).pose.sp.p
    rec = world.spec.receptacle(RECEPTACLE)
    x0, y0, x1, y1 = rec.footprint
    assert x0 <= pos[0] <= x1 and y0 <= pos[1] <= y1
    assert abs(lowest_point(world.actor(TARGET)) - rec.top_height) < 0.02
    # a placer that let go but did not see the object afterwards: the ground truth decides, and says so
    from plugins.types import SkillResult
    from skills.robot import robot_for
    from worlds.scoring import score_place

    def steps(n):
        robot_for(world).step(n=n)

    unsure = score_place(world, SkillResult(False, "not seen", {"released": True}), TARGET, RECEPTACLE, steps)
    assert unsure.success and unsure.detail["believed"] is False
    kept = score_place(world, SkillResult(False, "no free spot", {}), TARGET, RECEPTACLE, steps)
    assert not kept.success and kept.reason == "no free spot"  # never let go: nothing to judge
    elsewhere = score_place(world, SkillResult(False, "not seen", {"released": True}), TARGET, "rec0", steps)
    assert not elsewhere.success and elsewhere.reason == "not seen"


@pytest.mark.slow
def test_mplib_grasp_lifts_and_holds(fresh_world):
    from skills.oracle_grasping import MplibGrasper
    from skills.oracle_navigation import TeleportNavigator

    world = fresh_world(WORLD)
    obj = world.spec.object(TARGET)
    top = world.spec.receptacle(obj.on).top_height
    from skills.episode import image_pose_for

    TeleportNavigator().navigate(world, image_pose_for(world.spec, obj.position[:2], obj.room))
    res = MplibGrasper().grasp_entity(world, TARGET)
    assert res.success, res.reason
    actor = world.actor(TARGET)
    assert float(actor.pose.sp.p[2]) > top + 0.05  # off its surface, in the carry pose
    assert bool(world.base.agent.is_grasping(actor)[0])  # held by the fingers (ManiSkill's check)
    assert res.detail["plan_s"] > 0 and res.detail["env_steps"] > 0


def test_too_wide_object_is_a_failure_not_an_exception(fresh_world):
    from skills.oracle_grasping import MplibGrasper
    from skills.oracle_navigation import TeleportNavigator

    world = fresh_world(WORLD)
    wide = next(o for o in world.spec.objects if o.category in ("plate", "ball", "book"))
    from skills.episode import image_pose_for

    TeleportNavigator().navigate(world, image_pose_for(world.spec, wide.position[:2], wide.room))
    res = MplibGrasper().grasp_entity(world, wide.id)
    assert not res.success and "too wide" in res.reason


def test_place_without_holding_fails(fresh_world):
    from skills.oracle_placing import SurfacePlacer

    world = fresh_world(WORLD)
    world.set_base_pose(Pose2D(*world.spec.robot_start))
    res = SurfacePlacer().place_on(world, RECEPTACLE)
    assert not res.success and res.reason == "nothing is held"


def test_planner_kinematics_agree_with_the_simulator(fresh_world):
    """`ArmPlanner.miss` (used to reject mplib screw plans that end off target) measures with the planner's
    kinematics what the simulator shows: zero at the gripper's pose, the offset when the goal is moved."""
    import numpy as np
    import sapien

    from skills.motion import ArmPlanner
    from skills.robot import robot_for

    world = fresh_world(WORLD)
    robot = robot_for(world)
    robot.teleport_torso()
    robot.unfold()
    planner = ArmPlanner(robot)
    here = robot.tcp_pose()
    q = robot.arm_qpos()
    assert planner.miss(q, here) < 0.005
    moved = sapien.Pose(here.p + np.array([0.0, 0.0, 0.1]), here.q)
    assert abs(planner.miss(q, moved) - 0.1) < 0.005


@pytest.mark.slow
def test_grasp_at_the_edge_of_reach(skills_loader):
    """A toy block moved to the far edge of a washing machine (over 0.8 m from the shoulder; the generator
    puts objects nearer): mplib's screw plan to the pre-grasp ends 12 cm off there and must be rejected for a
    leaning grasp that gets there."""
    import dataclasses

    from skills.episode import image_pose_for
    from skills.navigation import PlanarNavigator
    from skills.oracle_grasping import MplibGrasper

    spec = skills_loader.spec("w100")
    obj = spec.object("obj14")
    rec = spec.receptacle(obj.on)
    assert obj.category == "toy block" and rec.kind == "washing machine"
    assert [o.id for o in spec.objects if o.on == rec.id] == [obj.id]
    far = (*rec.to_world(0.0, rec.surface[1] + 0.06), obj.position[2])
    spec = dataclasses.replace(spec, objects=tuple(dataclasses.replace(o, position=far) if o.id == obj.id else o
                                                   for o in spec.objects))
    world = skills_loader.load_spec(spec)
    nav = PlanarNavigator()
    assert nav.navigate(world, image_pose_for(world.spec, far[:2], obj.room)).success
    res = MplibGrasper().grasp_entity(world, obj.id)
    assert res.success, res.reason
    assert res.detail["standoff"]["reach"] > 0.8 and res.detail["tcp_error_m"] < 0.02


def test_an_object_lying_across_the_reach_at_the_back_is_grasped_leaning_forward(skills_loader):
    """A large toy duck (11 x 5 cm, 11 cm high) at the back of a 0.96 m cabinet, lying across the reach: only
    its 5 cm side fits between the fingers, which then close along the reach, and no hand pointing down gets
    there (the natural leaning grasps would close across its 11 cm). The fingers lean forward about the
    closing direction (`approach.ROLLS`), from the first stand-off, and the duck is carried with the hand
    leaning as it closed, upright (the protocol's duck at the back of a 0.98 m counter: no IK, 5 of 5)."""
    import dataclasses
    import math

    from skills.episode import image_pose_for
    from skills.navigation import PlanarNavigator
    from skills.oracle_grasping import MplibGrasper
    from skills.robot import robot_for

    spec = skills_loader.spec("w100")
    rec = spec.receptacle("rec5")
    assert rec.kind == "cabinet" and rec.top_height > 0.95
    back = (*rec.to_world(0.0, rec.surface[1] + 0.07), rec.top_height)
    # a sponge of the spec made a duck, lying along the cabinet (across the reach from its front)
    duck = dataclasses.replace(spec.object("obj19"), category="toy duck", size="large", scale=1.22, position=back,
                               on=rec.id, room=rec.room, yaw=math.pi)
    spec = dataclasses.replace(spec, objects=tuple(duck if o.id == duck.id else o for o in spec.objects
                                                   if o.on != rec.id))
    world = skills_loader.load_spec(spec)
    assert PlanarNavigator().navigate(world, image_pose_for(world.spec, back[:2], duck.room)).success
    res = MplibGrasper().grasp_entity(world, duck.id)
    assert res.success, res.reason
    held = robot_for(world).cache["held_geometry"]
    assert res.detail["standoff"]["reach"] > 0.7 and held["roll"] > 0.3, (res.detail["standoff"], held)
    assert res.detail["carry"] == "hand down"
    assert world.actor(duck.id).pose.sp.to_transformation_matrix()[2, 2] > 0.95, "carried upright"


@pytest.fixture(scope="module")
def explored_w5(skills_loader, tmp_path_factory):
    """World w5's exploration (few room views, the default close views), made once for this module."""
    from worlds.explore import WaypointExplorer

    world = skills_loader.load(WORLD)
    return WaypointExplorer({"waypoints_per_room": 1, "headings": 3, "tilts": [0.3]}).explore(
        world, str(tmp_path_factory.mktemp("explore-w5")))


@pytest.mark.slow
def test_perception_grasp_and_place_carry_the_target(fresh_world, explored_w5):
    """The default skills from what the robot sees: the target image's segment and depth, a fresh head-camera
    view; judged from ground truth afterwards. Fails when the grasp or the placement fails."""
    from skills.episode import run_episode, sighting_of
    from skills.navigation import PlanarNavigator
    from skills.perception_grasping import PerceptionGrasper
    from skills.perception_placing import PerceptionPlacer
    from worlds.shapes import lowest_point

    world = fresh_world(WORLD)
    target, receptacle = sighting_of(explored_w5, world, TARGET), sighting_of(explored_w5, world, RECEPTACLE)
    assert target is not None and receptacle is not None
    assert not target.image.visible and not target.image.bbox  # the skills get no ground truth
    ep = run_episode(world, PlanarNavigator(), PerceptionGrasper(), PerceptionPlacer(), target, receptacle,
                     TARGET, RECEPTACLE)
    grasp = ep.results["grasp"]
    assert grasp.success, (grasp.reason, grasp.detail)
    assert grasp.detail["scored"]["taken"] == [TARGET]
    assert grasp.detail["seen"]["offset_m"] < 0.05  # re-observed where the image showed it
    assert ep.placed, (ep.results["place"].reason, ep.results["place"].detail)
    # the robot's own look after the release usually confirms it; where it did not, the score says so
    place = ep.results["place"].detail
    assert place["seen_on_surface"] == place["believed"]
    assert place["backed_m"] > 0.15  # away from what it put down before the arm folded in
    rec = world.spec.receptacle(RECEPTACLE)
    pos = world.actor(TARGET).pose.sp.p
    x0, y0, x1, y1 = rec.footprint
    assert x0 <= pos[0] <= x1 and y0 <= pos[1] <= y1
    assert abs(lowest_point(world.actor(TARGET)) - rec.top_height) < 0.02


@pytest.mark.slow
def test_a_look_alike_grasped_is_scored_wrong_object(fresh_world, explored_w5):
    """Pointing at another object than the episode's target: the skill may well succeed, the score says
    "wrong object" (ground truth, after the fact)."""
    from skills.episode import sighting_of
    from skills.oracle_navigation import TeleportNavigator
    from worlds.scoring import score_grasp

    world = fresh_world(WORLD)
    other = sighting_of(explored_w5, world, TARGET)
    TeleportNavigator().navigate(world, other.image.base_pose)
    from skills.oracle_grasping import KinematicAttachGrasper

    res = score_grasp(world, KinematicAttachGrasper().grasp(world, other), "obj0" if TARGET != "obj0" else "obj1")
    assert not res.success and res.reason == "wrong object", res.reason


def test_taken_means_off_its_surface_even_below_its_top(fresh_world):
    """An object held over the base sits lower than a tall cabinet's top and is still taken; one on the floor
    or back on its surface is not."""
    import sapien

    from worlds.scoring import taken

    world = fresh_world(WORLD)
    obj = world.spec.object(TARGET)
    rec = world.spec.receptacle(obj.on)
    actor = world.actor(TARGET)
    x0, y0, x1, y1 = rec.footprint
    assert TARGET not in taken(world)
    actor.set_pose(sapien.Pose([x1 + 0.4, (y0 + y1) / 2, rec.top_height - 0.1]))
    assert TARGET in taken(world)
    actor.set_pose(sapien.Pose([x1 + 0.4, (y0 + y1) / 2, 0.0]))
    assert TARGET not in taken(world)
    actor.set_pose(sapien.Pose([(x0 + x1) / 2, (y0 + y1) / 2, rec.top_height + 0.2]))
    assert TARGET in taken(world)


def test_the_arm_unfolds_facing_away_from_a_furniture_top(fresh_world):
    """Beside a table (a close-view image is taken as near), unfolding sweeps the arm up to a metre out to the
    left, through the space over the table top where objects stand: `unfold_clear` sees that in the planner
    (the map's furniture and the space above its tops, no object poses), turns the base first, and nothing on
    the table moves."""
    import math

    import numpy as np

    from skills.approach import stand_offs, standoff_plan
    from skills.grasping import unfold_clear
    from skills.motion import ArmPlanner
    from skills.navigation import floor_plan
    from skills.oracle_navigation import TeleportNavigator
    from skills.robot import robot_for, unfold_path

    world = fresh_world(WORLD)
    robot = robot_for(world)
    obj = world.spec.object(TARGET)
    best = stand_offs(world.spec, obj.on, obj.position[:2], standoff_plan(world.robot_map), floor_plan(world))[0]
    pose = Pose2D(best.pose.x, best.pose.y, best.pose.yaw - math.pi / 2)  # the table on the left
    TeleportNavigator().navigate(world, pose)
    assert robot.raise_torso() < 0.01 and robot.tucked()
    planner = ArmPlanner(robot)
    from skills.grasping import top_spaces

    planner.set_scene(world, (pose.x, pose.y), objects=False, seen=top_spaces(world.robot_map, (pose.x, pose.y)))
    assert f"top_{obj.on}" in planner.path_touches(unfold_path(), robot.base_link_pose()), \
        "the premise: straight ahead, the unfolding arm passes over the table top"
    on_it = [o.id for o in world.spec.objects if o.on == obj.on]
    before = {i: world.actor(i).pose.sp.p.copy() for i in on_it}
    detail: dict = {}
    unfold_clear(world, robot, planner, detail)
    assert detail.get("unfold_from", {}).get("ok"), detail
    assert not robot.tucked() and "unfold_touches" not in detail
    for i in on_it:
        assert np.linalg.norm(world.actor(i).pose.sp.p - before[i]) < 0.01, f"{i} moved"


def test_a_carrying_arm_over_the_furniture_edge_backs_the_base_until_the_planner_sees_it_clear(fresh_world):
    """The base drove in to a stand-off with the arm reaching over the furniture (a leaning hand's upper arm
    at a 1.17 m shelf): every plan from a start in collision fails. `touches_scene` names the furniture (not
    the robot touching itself), and `back_while` reverses the base until it does not any more."""
    import math

    from skills.approach import stand_offs, standoff_plan, top_down
    from skills.motion import ArmPlanner
    from skills.navigation import back_while, floor_plan
    from skills.oracle_navigation import TeleportNavigator
    from skills.robot import robot_for

    world = fresh_world(WORLD)
    robot = robot_for(world)
    obj = world.spec.object(TARGET)
    top = world.spec.receptacle(obj.on).top_height
    best = stand_offs(world.spec, obj.on, obj.position[:2], standoff_plan(world.robot_map), floor_plan(world))[0]
    back = Pose2D(best.pose.x - 0.15 * math.cos(best.pose.yaw), best.pose.y - 0.15 * math.sin(best.pose.yaw),
                  best.pose.yaw)
    TeleportNavigator().navigate(world, back)
    robot.teleport_torso()
    robot.unfold()
    planner = ArmPlanner(robot)
    planner.set_scene(world, obj.position[:2], objects=False)
    assert planner.touches_scene() == [], "unfolded in the open, touching only itself if anything"
    # the finger tips 6 cm short of the edge here, 2 cm into the top 9 cm inside it once the base stands at
    # the stand-off, 0.15 m further in
    b = robot.base_pose()
    q = planner.ik(top_down(b.x + 0.45 * math.cos(b.yaw), b.y + 0.45 * math.sin(b.yaw), top + 0.011,
                            b.yaw + math.pi / 2))
    assert q is not None
    robot.teleport_arm(q)
    TeleportNavigator().navigate(world, best.pose)
    touched = planner.touches_scene()
    assert touched and all(n.startswith(obj.on) for n in touched), touched
    backed = back_while(robot, lambda: bool(planner.touches_scene()), 0.5)
    assert 0.02 < backed < 0.45 and planner.touches_scene() == [], backed


def _unfolded_at_start(fresh_world):
    """A fresh world WORLD with the robot at its start, torso up, arm unfolded; and an arm planner."""
    from skills.motion import ArmPlanner
    from skills.robot import robot_for

    world = fresh_world(WORLD)
    robot = robot_for(world)
    world.set_base_pose(Pose2D(*world.spec.robot_start))
    robot.teleport_torso()
    robot.unfold()
    return world, robot, ArmPlanner(robot)


def _top_down_ahead(robot, planner, fwds, z):
    """An arm configuration with the hand pointing down `fwd` metres ahead of the base at height `z`, for the
    first of `fwds` the planner's IK (from random seeds) reaches."""
    import math

    from skills.approach import top_down

    b = robot.base_pose()
    for fwd in fwds:
        q = planner.ik(top_down(b.x + fwd * math.cos(b.yaw), b.y + fwd * math.sin(b.yaw), z, b.yaw + math.pi / 2))
        if q is not None:
            return q
    raise AssertionError(f"no IK for a hand pointing down {fwds} m ahead at {z} m")


@pytest.mark.slow
def test_the_guarded_lowering_goes_straight_down_whatever_turn_a_roll_joint_reads(fresh_world):
    """A roll joint reading a whole turn more than the planner's angle for it (the arm got there by turning)
    is the same pose: lowering the hand 10 cm must go straight down, not spin the joint back through a turn
    (that swept held objects away and let them go 0.6 m above the surface)."""
    import math

    import numpy as np
    import sapien

    from skills.perception_placing import GUARD, lower_until_contact

    world, robot, planner = _unfolded_at_start(fresh_world)
    q = _top_down_ahead(robot, planner, (0.6,), 1.0)
    q[2] += 2 * math.pi  # upperarm roll: the same arm pose
    robot.teleport_arm(q)
    here = robot.tcp_pose().p.copy()
    lower_until_contact(robot, planner, sapien.Pose(here - np.array([0.0, 0.0, 0.1]), robot.tcp_pose().q))
    end = robot.tcp_pose().p
    assert np.linalg.norm(end[:2] - here[:2]) < 0.02, (here, end)
    assert abs(end[2] - (here[2] - 0.1 - GUARD)) < 0.02, (here, end)



def test_seen_boxes_the_arm_is_inside_are_forgotten_the_rest_stay(fresh_world):
    """Boxes built from the camera's points where the self-filter missed the robot (around its hand, or the
    box it holds) must leave the planner's scene, or every plan starts in collision; a seen box clear of the
    arm, and the map's furniture, stay."""
    import numpy as np
    import sapien


    world, robot, planner = _unfolded_at_start(fresh_world)
    tcp = robot.tcp_pose()
    wrist = robot.agent.robot.links_map["gripper_link"].pose.sp.p
    held_at = tcp.p - np.array([0.0, 0.0, 0.12])  # a held 10 cm box hangs below the hand
    far = tcp.p + np.array([0.0, 0.0, 0.6])
    seen = [("at_hand", [0.1, 0.1, 0.1], sapien.Pose(wrist)), ("at_held", [0.04, 0.04, 0.04], sapien.Pose(held_at)),
            ("clear", [0.05, 0.05, 0.05], sapien.Pose(far))]
    b = robot.base_pose()
    planner.set_scene(world, (b.x, b.y), objects=False, seen=seen)
    furniture = [n for n in planner.names_in_scene if n not in {"at_hand", "at_held", "clear"}]
    planner.attach_box([0.1, 0.1, 0.1], tcp.inv() * sapien.Pose(held_at))
    touching = planner.in_collision()  # the premise: the hand is in one box (the held box is not listed)
    assert ("gripper_link", "at_hand") in touching and {box for _, box in touching} == {"at_hand"}, touching
    assert planner.forget_touching([name for name, _, _ in seen]) == ["at_hand", "at_held"]
    assert "clear" in planner.names_in_scene and all(n in planner.names_in_scene for n in furniture)
    assert not planner.in_collision() and planner.plan_pose(sapien.Pose(tcp.p + np.array([0.0, 0.0, 0.03]), tcp.q),
                                                            use_attach=True) is not None


def test_the_held_box_is_checked_against_the_scene_and_the_robot(fresh_world):
    """mplib's attached box takes part in none of its own collision checks, so the planner checks it itself:
    a straight move that brings the held box into a piece of furniture (the arm itself clear of it) is
    refused, the same move is free without it, a box hanging into the robot's base is seen there, and what the
    box touches where the move starts (what it was just taken off) does not block the move. A box over seen
    points there is not checked (on its coarse grid a neighbour's reaches over a free spot), nor a held box
    attached unchecked (an object held from above, not hanging)."""
    import numpy as np
    import sapien

    world, robot, planner = _unfolded_at_start(fresh_world)
    tcp = robot.tcp_pose()
    b = robot.base_pose()
    planner.set_scene(world, (b.x, b.y), objects=False)
    offset = tcp.inv() * sapien.Pose(tcp.p - np.array([0.0, 0.0, 0.15]))  # a 10 cm box 15 cm below the hand
    planner.attach_box([0.1, 0.1, 0.1], offset, checked=True)
    goal = _top_down_ahead(robot, planner, (0.6, 0.55, 0.65), float(tcp.p[2]) - 0.2)
    assert planner.straight(goal, use_attach=True) is not None  # the premise: the move is free
    planner.add_box("seen_there", [0.1, 0.1, 0.1], planner.fk(goal) * offset)
    assert planner.straight(goal, use_attach=True) is not None, planner.last_status
    planner.remove_box("seen_there")
    planner.add_box("in_the_way", [0.1, 0.1, 0.1], planner.fk(goal) * offset, furniture=True)
    assert "in_the_way" in planner.held_hits(goal)
    assert planner.straight(goal) is not None, planner.last_status  # the arm itself is clear of it
    assert planner.straight(goal, use_attach=True) is None and "in_the_way" in planner.last_status
    planner.attach_box([0.1, 0.1, 0.1], offset)  # a box not to be checked (held from above, not hanging)
    assert planner.straight(goal, use_attach=True) is not None
    planner.attach_box([0.1, 0.1, 0.1], offset, checked=True)
    planner.remove_box("in_the_way")
    planner.add_box("under_it_now", [0.1, 0.1, 0.1], planner.fk(robot.arm_qpos()) * offset, furniture=True)
    assert planner.straight(goal, use_attach=True) is not None, planner.last_status
    bl = robot.base_link_pose()
    planner.attach_box([0.1, 0.1, 0.1], tcp.inv() * sapien.Pose(bl.p + np.array([0.0, 0.0, 0.3])))
    assert "base_link" in planner.held_hits(robot.arm_qpos())


def test_a_base_backed_into_something_is_seen_and_driven_ahead_until_clear(fresh_world):
    """A base that backed into a cabinet behind it makes every arm configuration collide in the planner
    (every IK and carry plan failed for a pinched book): `base_touches` names what it touches, the arm's own
    contacts not counted, and `ahead_until_clear` drives ahead until it touches nothing."""
    import math

    import numpy as np
    import sapien

    from skills import edge_pinch
    from skills.perception_grasping import ahead_until_clear

    world, robot, planner = _unfolded_at_start(fresh_world)
    b = robot.base_pose()
    planner.set_scene(world, (b.x, b.y), objects=False)
    assert planner.base_touches() == []
    behind = np.array([b.x - 0.36 * math.cos(b.yaw), b.y - 0.36 * math.sin(b.yaw), 0.2])
    planner.add_box("behind", [0.2, 0.2, 0.4], sapien.Pose(behind), furniture=True)
    try:  # the mplib planner is shared by the process's tests: the box goes with this one
        assert planner.base_touches() == ["behind"]
        moved = ahead_until_clear(robot, planner)
        assert 0.01 < moved <= edge_pinch.CLEAR_MOST + 0.01 and planner.base_touches() == [], moved
    finally:
        planner.remove_box("behind")
    after = robot.base_pose()
    assert (after.x - b.x) * math.cos(b.yaw) + (after.y - b.y) * math.sin(b.yaw) > 0.01  # ahead, not back


@pytest.mark.slow
@pytest.mark.parametrize("lift_z", [1.05], ids=["table"])
def test_a_hand_pointing_down_is_carried_pointing_down(fresh_world, lift_z):
    """After a top-down grasp off a table, the move to the carry position keeps the fingers pointing down all
    the way and ends near the base (the fixed carry pose lies on the other elbow branch: the move there turned
    the hand upside down, and tall objects pivoted between the fingers). Off a high shelf too: the hand is
    lifted above every carry spot's height there (a kettle by its knob off a 1.03 m shelf), and it is carried
    at the lift's height rather than turned over in the carry pose — not parametrised here: with mplib's
    random IK starts that case passed alone and failed once in the full suite."""

    import numpy as np

    from skills.grasping import CARRY_REACH, HAND_DOWN, to_carry_pose

    world, robot, planner = _unfolded_at_start(fresh_world)
    # a lift over a 0.8 m table, or over a 1.1 m shelf
    lifted = _top_down_ahead(robot, planner, (0.65, 0.6, 0.7, 0.55, 0.5), lift_z)
    robot.teleport_arm(lifted)
    robot.cache["held_geometry"] = {"tilt": 0.0}
    samples = []
    follow = robot.follow

    def watched(path, *args, **kwargs):
        samples.extend(-float(planner.fk(q).to_transformation_matrix()[2, 0]) for q in path)
        return follow(path, *args, **kwargs)

    robot.follow = watched
    assert to_carry_pose(robot, planner, 1.0) == "hand down"
    assert samples and min(samples) >= HAND_DOWN, min(samples)
    assert -robot.tcp_pose().to_transformation_matrix()[2, 0] >= HAND_DOWN
    assert planner.reach(np.asarray(robot.arm_target)) <= CARRY_REACH + 1e-6
    assert robot.cache["held_geometry"]["carry_arm"]  # where the navigator's clearance and the placer start


def test_an_rrt_path_around_an_obstacle_is_free_at_every_control_step(fresh_world):
    """A box where the straight joint-space move would take the hand: the RRT path (`ArmPlanner.plan_qpos`:
    shortcut straight segments) ends at the goal, and every control step of it is collision-free in the
    planner's world (mplib's spline-timed paths touched the box at up to 7 steps in such a setup)."""

    import numpy as np
    import sapien


    world, robot, planner = _unfolded_at_start(fresh_world)
    goal = _top_down_ahead(robot, planner, (0.6, 0.55, 0.65), 1.0)
    start = robot.arm_qpos()
    middle = planner.fk((np.asarray(start) + goal) / 2).p
    b = robot.base_pose()
    planner.set_scene(world, (b.x, b.y), objects=False, seen=[("block", [0.08, 0.08, 0.08], sapien.Pose(middle))])
    assert planner.straight(goal) is None, (robot.tcp_pose().p, middle, planner.fk(goal).p)  # the premise
    path = planner.plan_qpos(goal)
    assert path is not None, planner.last_status
    assert np.abs(path[-1] - goal).max() < 1e-3
    world_ = planner.planner.planning_world
    blocked = []
    for k, q in enumerate(path):
        world_.set_qpos_all(np.asarray(q, dtype=np.float64))
        if world_.collide():
            blocked.append(k)
    assert not blocked, (len(path), blocked[:5])


@pytest.mark.slow
def test_a_book_lying_flat_is_dragged_out_pinched_by_its_edge_and_put_down(skills_loader, tmp_path):
    """A medium book (16 x 23.6 x 3.5 cm: wider than the 9.7 cm opening every way, no rim) 24 cm in from a
    0.8 m table's edge: the default skills drag it out over the edge, pinch the overhang with the hand level
    (`skills/edge_pinch.py`), carry it hanging and put it down flat on another table with the held edge over
    that table's edge. Judged from ground truth afterwards."""
    import dataclasses
    import warnings

    from skills.episode import run_episode, sighting_of
    from skills.navigation import PlanarNavigator
    from skills.perception_grasping import PerceptionGrasper
    from skills.perception_placing import PerceptionPlacer
    from worlds.explore import WaypointExplorer

    spec = skills_loader.spec("w100")
    rec, dest = spec.receptacle("rec12"), spec.receptacle("rec13")
    assert rec.kind == dest.kind == "table"
    victim = next(o for o in spec.objects if o.on != rec.id)
    book = dataclasses.replace(victim, category="book", size="medium", scale=1.0, on=rec.id, room=rec.room,
                               position=(*rec.to_world(0.0, 0.2), rec.top_height), yaw=0.3, colour="red")
    assert book.fits(0.097) and book.grip_width > 0.097 and book.rim == 0.0
    spec = dataclasses.replace(spec, objects=tuple(book if o.id == book.id else o for o in spec.objects
                                                   if o.on != rec.id))
    world = skills_loader.load_spec(spec)
    explored = WaypointExplorer({"waypoints_per_room": 1, "headings": 3, "tilts": [0.3]}).explore(
        world, str(tmp_path / "explore"))
    target, receptacle = sighting_of(explored, world, book.id), sighting_of(explored, world, dest.id)
    assert target is not None and receptacle is not None
    # What the code achieves: on the benchmark's books, grasps 90 of 98 and placements 87 of 90 over runs J and K
    # (README), about 0.89 of episodes doing all of it; this setup did all of it in 5 of 5 tries (8-14 s each,
    # 2026-12-25). Each episode is seeded from its ids (plugins/seeding.py), so a try replays the one before
    # nearly alike; RRT's sampling and the planners' wall-clock budgets are not seeded, which on a loaded CI
    # machine can still tip one try. So one of two tries must do all of it (a failed first try is reported as a
    # warning): at 0.89 a try the test passes 0.988 of the time, at this setup's rate more often, while a code
    # that does it half the time fails 1 run in 4 and one that fails it for a reason the seed replays fails
    # every run. (One of five tries before: a code doing it 1 time in 5 passed 2 runs in 3.)
    failures = []
    for _ in range(2):
        world = skills_loader.load_spec(spec)
        ep = run_episode(world, PlanarNavigator(), PerceptionGrasper(), PerceptionPlacer(), target, receptacle,
                         book.id, dest.id)
        why = _book_episode_failure(ep, world, book.id, dest)
        if why is None:
            if failures:
                warnings.warn(f"the book's first try failed, its second did it: {failures[0]}", stacklevel=1)
            return
        failures.append(why)
    pytest.fail(f"neither of two tries carried the book: {failures}")


def _book_episode_failure(ep, world, book_id: str, dest) -> str | None:
    """What the edge-pinch episode did wrong (judged from ground truth), or None."""
    from worlds.shapes import lowest_point

    grasp = ep.results["grasp"]
    if not grasp.success:
        return f"grasp: {grasp.reason}"
    if grasp.detail["scored"]["taken"] != [book_id]:
        return f"took {grasp.detail['scored']['taken']}"
    pinch = grasp.detail.get("edge_pinch", {})
    if not (sum(pinch.get("drags_m", [])) > 0.1 and pinch.get("overhang_seen_m", 0) > 0.04):
        return f"not dragged out and pinched: {pinch}"
    if not grasp.detail["carry"].startswith("hanging"):
        return f"carried {grasp.detail['carry']}"
    if not ep.placed:
        return f"place: {ep.results['place'].reason}"
    actor = world.actor(book_id)
    if abs(lowest_point(actor) - dest.top_height) >= 0.01:
        return f"lowest point {lowest_point(actor):.3f} m, the top is at {dest.top_height} m"
    if actor.pose.sp.to_transformation_matrix()[2, 2] <= 0.99:
        return "not lying flat"
    return None
