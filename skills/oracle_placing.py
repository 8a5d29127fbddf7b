"""Placer `oracle-surface`: put the held object down on a receptacle's top and check, from the simulator's
state, that it rests there. Oracle: it reads simulator ground truth (the receptacle the image's mask shows
at the sighting's pixel, skills/oracle.py; the held object's true pose and the other objects' poses).

Steps: pick a free spot on the receptacle's usable rectangle (away from the objects already on it, near the
side the robot can stand at), approach the stand-off in front of it (skills/approach.py), plan the arm to a
pose above the spot with the object as an attached box, lower it straight down until the object's bottom is
just above the top, open the gripper (or end the kinematic attachment), lift the hand away, and wait a short
settle time. Success (worlds/scoring.py `rests_on`): the object's bottom lies within `REST_TOL` of the
receptacle's top, its centre inside the receptacle's footprint, it touches the receptacle, and it barely
moves over the settle time.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import sapien

from plugins.roles.mapping import map_of
from plugins.roles.skills import Sighting
from plugins.rotations import yaw_quat
from plugins.types import SkillResult
from skills.approach import stand_offs, standoff_plan
from skills.grasping import approach_entity
from skills.motion import ArmPlanner
from skills.navigation import DriveParams, floor_plan
from skills.oracle import sighted_entity
from skills.robot import CARRY_ARM, GRIPPER_OPEN, Robot, robot_for
from worlds.scoring import rests_on
from worlds.shapes import local_extents

DROP = 0.015  # object bottom this far above the top when released
ABOVE = 0.10  # the hand comes down from this far above the release pose


def place_spots(world, receptacle_id: str, radius: float, exclude: str, plan) -> list[tuple[float, float, float]]:
    """Free spots (x, y, reach) on the receptacle's top with a stand-off, easiest reach first."""
    rec = world.spec.receptacle(receptacle_id)
    sx0, sy0, sx1, sy1 = rec.surface
    margin = 0.8 * radius + 0.01  # a wide object may overhang the edge a little, its centre well inside
    others = []
    for obj in world.spec.objects:
        if obj.id == exclude:
            continue
        p = world.actor(obj.id).pose.sp.p
        others.append((float(p[0]), float(p[1]), obj.radius))
    spots = []
    for lx in np.linspace(sx0 + margin, sx1 - margin, 9) if sx1 - sx0 > 2 * margin else [(sx0 + sx1) / 2]:
        for ly in np.linspace(sy0 + margin, sy1 - margin, 5) if sy1 - sy0 > 2 * margin else [(sy0 + sy1) / 2]:
            x, y = rec.to_world(float(lx), float(ly))
            if any(math.dist((x, y), (ox, oy)) < radius + r + 0.015 for ox, oy, r in others):
                continue
            options = stand_offs(world.spec, receptacle_id, (x, y), plan, floor_plan(world))
            if options:
                spots.append((x, y, options[0].reach))
    return sorted(spots, key=lambda s: s[2])


class SurfacePlacer:
    """`oracle-surface`: place on the receptacle's top; success from the simulator (see the module docstring)."""

    name = "oracle-surface"

    def __init__(self, config: dict | None = None):
        config = config or {}
        self.cache_dir = config.get("cache_dir")
        self.planning_time = float(config.get("planning_time", 1.0))
        self.drive = DriveParams.from_dict(config.get("drive", {}))

    def place(self, world, receptacle: Sighting) -> SkillResult:
        receptacle_id = sighted_entity(world, receptacle, "receptacle")
        if receptacle_id is None:
            return SkillResult(False, "the selected image shows no receptacle there (ground-truth mask)",
                               {"placer": self.name})
        return self.place_on(world, receptacle_id)

    def place_on(self, world, receptacle_id: str) -> SkillResult:
        t0 = time.perf_counter()
        robot = robot_for(world)
        steps0 = robot.steps
        detail: dict = {"placer": self.name, "receptacle": receptacle_id}
        held = robot.held
        if held is None:
            return SkillResult(False, "nothing is held", detail)
        if not held.entity_id:  # held by a grasper that does not know what: the oracle looks it up
            eid, actor = robot.body_in_hand()
            if actor is None:
                return SkillResult(False, "nothing is held", detail)
            robot.held = held = dataclasses.replace(held, entity_id=eid, actor=actor,
                                                    offset=robot.tcp_pose().inv() * actor.pose.sp)
        detail.update(entity=held.entity_id, kinematic=held.kinematic)
        radius = world.spec.object(held.entity_id).radius
        spots = place_spots(world, receptacle_id, radius, held.entity_id, standoff_plan(map_of(world)))
        if not spots:
            return SkillResult(False, f"no free spot on {receptacle_id} that the robot can reach", detail)
        robot.raise_torso()  # a no-op after either grasper; plans assume the torso at its manipulation height
        result = None
        for k, (x, y, _) in enumerate(spots[:3]):
            fail = approach_entity(world, robot, receptacle_id, (x, y), detail, self.drive, furniture=world.spec)
            if fail is not None:
                result = fail
                continue
            result = self._put_down(world, robot, receptacle_id, (x, y), detail)
            detail["spot"] = [round(x, 3), round(y, 3), k]
            if result is not None:
                break
        detail.update(env_steps=robot.steps - steps0, wall_s=round(time.perf_counter() - t0, 3))
        if result is None:
            return SkillResult(False, detail.get("reason", "could not put the object down"), detail)
        return SkillResult(result.success, result.reason, detail)

    def _put_down(self, world, robot: Robot, receptacle_id: str, spot, detail: dict) -> SkillResult | None:
        held = robot.held
        actor = held.actor
        top = world.spec.receptacle(receptacle_id).top_height
        planner = ArmPlanner(robot, self.cache_dir)
        planner.set_scene(world, spot, exclude=(held.entity_id,))
        offset = robot.tcp_pose().inv() * actor.pose.sp  # tcp -> object, as it hangs now
        lo, hi = local_extents(actor)
        planner.attach_box(list(hi - lo + 0.01), offset * sapien.Pose((lo + hi) / 2))
        # Target the object's pose, upright, and derive the hand's from the grip: correct for any grasp
        # (a leaning one included), and the object lands on its bottom.
        rot = actor.pose.sp.to_transformation_matrix()[:3, :3]
        yaw0 = math.atan2(rot[1, 0], rot[0, 0])
        quarter = math.pi / 2
        tries = [(yaw0, ABOVE), (yaw0 + quarter, ABOVE), (yaw0 - quarter, ABOVE), (yaw0, 0.03), (yaw0 + math.pi, ABOVE)]
        for yaw, height in tries:
            upright = yaw_quat(yaw)
            obj_target = sapien.Pose([spot[0], spot[1], top + DROP - lo[2]], upright)
            release = obj_target * offset.inv()
            above = sapien.Pose(release.p + np.array([0.0, 0.0, height]), release.q)
            traj = planner.plan_pose(above, use_attach=True, planning_time=self.planning_time)
            if traj is None:
                detail["reason"] = f"no path above the spot ({planner.last_status})"
                continue
            robot.follow(traj)
            down = planner.plan_pose(release, rrt=False, use_attach=False)
            if down is None:
                down = np.array([robot.arm_target])
            robot.follow(down, settle=10, tol=0.01)
            detail["release_error_m"] = round(float(np.linalg.norm(robot.tcp_pose().p - release.p)), 4)
            # open first: a kinematic object overlaps the fingers and must not collide with them when freed
            robot.set_gripper(GRIPPER_OPEN, steps=8)
            robot.release()
            up = planner.plan_pose(above, rrt=False)
            robot.follow(up if up is not None else np.array([robot.arm_target]))
            check = rests_on(world, held.entity_id, receptacle_id, lambda n: robot.step(n=n))
            detail.update(check, **planner.stats())
            self._retract(robot, planner)
            ok = check["rests"]
            return SkillResult(ok, "" if ok else "object does not rest on the receptacle", detail)
        return None

    def _retract(self, robot: Robot, planner: ArmPlanner) -> None:
        traj = planner.straight(np.asarray(CARRY_ARM))
        if traj is None:
            traj = planner.plan_qpos(np.asarray(CARRY_ARM), planning_time=0.3)
        if traj is not None:
            robot.follow(traj, settle=0)
