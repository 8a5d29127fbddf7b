"""Oracle graspers, which read simulator ground truth: `oracle-mplib` (collision-aware planning, a real
friction grasp checked by ManiSkill) and `kinematic-attach` (fast evaluation: the arm is set to an IK
solution at the object and the object is then attached kinematically to the gripper; no contact physics is
involved in holding it). Both find the entity the sighting shows from the image's ground-truth mask
(skills/oracle.py) and read its true pose.

Both start where the navigator left the base (the pose of the selected image), approach a stand-off in
front of the receptacle holding the target (skills/approach.py), and end with the object held above the
base in the carry pose, ready for the next navigation. The grasp motion itself is the one every grasper
shares (skills/grasping.py `attempt_grasps`); what is the oracles' own is how the hold is checked
(`OracleHold`: the simulator's contacts and the object's true height).
"""

from __future__ import annotations

import math
import time

import numpy as np
import sapien

from plugins.roles.skills import Sighting
from plugins.types import SkillResult
from skills.approach import FINGER_TIP, grasp_candidates
from skills.grasping import (
    MAX_CANDIDATES,
    STANDOFF_TRIES,
    approach_entity,
    attempt_grasps,
    back_to_carry,
    hand_hold,
    reach_yaw,
    unfold_clear,
)
from skills.motion import ArmPlanner
from skills.navigation import DriveParams
from skills.oracle import sighted_entity
from skills.robot import CARRY_ARM, Robot, robot_for
from worlds.fetch import MAX_OPENING
from worlds.shapes import local_extents, lowest_point

MIN_LIFT = 0.03  # metres above its surface for a grasp to count (the lift is shorter at the edge of reach)


def touching(world, actor, other_id: str) -> bool:
    force = world.base.scene.get_pairwise_contact_forces(actor, world.actor(other_id))
    return bool(np.linalg.norm(force.cpu().numpy()) > 1e-3)


class OracleHold:
    """How the oracle grasper knows it holds the object: ManiSkill's `is_grasping` on the true actor and the
    object's true height above its surface."""

    swings = False  # held from above, not hanging (ArmPlanner.attach_box)

    def __init__(self, target_id: str, actor, top: float):
        self.target_id, self.actor, self.top = target_id, actor, top

    def closed(self, robot: Robot) -> None:
        pass

    def check(self, robot: Robot) -> tuple[bool, dict]:
        lifted = float(self.actor.pose.sp.p[2]) - self.top
        grasping = bool(robot.agent.is_grasping(self.actor)[0])
        return grasping and lifted >= MIN_LIFT, {"lifted_m": round(lifted, 4), "is_grasping": grasping}

    def still(self, robot: Robot) -> bool:
        return bool(robot.agent.is_grasping(self.actor)[0])

    def slide_off(self, robot: Robot) -> float:
        """Where no straight lift was found: nothing (see `attempt_grasps`)."""
        return 0.0

    def attach(self, robot: Robot) -> None:
        robot.attach(self.target_id, self.actor, kinematic=False)
        robot.cache["held_geometry"] = held_geometry(robot, self.actor)

    def carry_box(self, robot: Robot) -> tuple[list[float], sapien.Pose]:
        return [0.08, 0.08, 0.1], robot.tcp_pose().inv() * self.actor.pose.sp


def held_geometry(robot: Robot, actor) -> dict:
    """What a placer needs to know of the held object (skills/perception_placing.py): how far its bottom hangs
    below the hand, its footprint radius and height; here from the simulator (the oracle graspers)."""
    lo, hi = local_extents(actor)
    return {"below_tcp": float(robot.tcp_pose().p[2]) - lowest_point(actor),
            "radius": 0.5 * float(np.linalg.norm(hi[:2] - lo[:2])), "height": float(hi[2] - lo[2]),
            "length": float(hi[0] - lo[0]), "width": float(hi[1] - lo[1]),
            **hand_hold(robot.tcp_pose(), actor.pose.sp * sapien.Pose((lo + hi) / 2))}


class _SightedEntity:
    """What both oracle graspers do first: the object is the entity the selected image's ground-truth mask
    shows at the sighting's pixel (skills/oracle.py); `grasp_entity` then works on that entity."""

    name = ""

    def grasp(self, world, target: Sighting) -> SkillResult:
        target_id = sighted_entity(world, target, "object")
        if target_id is None:
            return SkillResult(False, "the selected image shows no object there (ground-truth mask)",
                               {"grasper": self.name})
        return self.grasp_entity(world, target_id)

    def grasp_entity(self, world, target_id: str) -> SkillResult:
        raise NotImplementedError


class MplibGrasper(_SightedEntity):
    """`oracle-mplib`: plan to a pre-grasp above the object, screw down, close, lift straight up, plan to the
    carry pose; success is ManiSkill's `is_grasping` plus the object raised above its surface. Oracle: the
    object is the one the image's ground-truth mask shows at the sighting's pixel, at its true pose."""

    name = "oracle-mplib"

    def __init__(self, config: dict | None = None):
        config = config or {}
        self.cache_dir = config.get("cache_dir")
        self.planning_time = float(config.get("planning_time", 1.0))
        self.drive = DriveParams.from_dict(config.get("drive", {}))

    def grasp_entity(self, world, target_id: str) -> SkillResult:
        t0 = time.perf_counter()
        robot = robot_for(world)
        steps0 = robot.steps
        obj = world.spec.object(target_id)
        actor = world.actor(target_id)
        detail: dict = {"grasper": self.name, "target": target_id, "category": obj.category}
        top = world.spec.receptacle(obj.on).top_height
        p = actor.pose.sp.p
        lo, hi = local_extents(actor)
        width = float(min(hi[:2] - lo[:2]))
        if width > MAX_OPENING:  # known before moving: no top-down grasp closes around it
            detail["width"] = round(width, 3)
            return SkillResult(False, f"object too wide for the gripper ({width:.3f} m)", detail)
        # Unfold here, at the image pose, facing open floor: the unfolding arm sweeps wide of the base.
        torso_err = robot.raise_torso()
        if torso_err > 0.01:
            return SkillResult(False, f"torso stopped {torso_err:.3f} m short of its manipulation height", detail)
        planner = ArmPlanner(robot, self.cache_dir)
        unfold_clear(world, robot, planner, detail, self.drive)
        result = None
        for choice in range(STANDOFF_TRIES):
            fail = approach_entity(world, robot, obj.on, (float(p[0]), float(p[1])), detail, self.drive, choice,
                                   furniture=world.spec)
            if fail is not None:
                result = fail if choice == 0 else None  # after the first: report why the first failed
                break
            planner.set_scene(world, (float(p[0]), float(p[1])), exclude=(target_id,))
            cands, width = grasp_candidates(actor, reach_yaw(robot, p), top)
            detail["width"] = round(width, 3)
            result = attempt_grasps(robot, planner, cands, detail, OracleHold(target_id, actor, top),
                                    self.planning_time)
            if result is not None or "candidate" in detail:
                break  # done, or the fingers closed on it: the object may have moved, no second stand-off
            back_to_carry(robot, planner, self.planning_time)  # unreachable from here: try the next stand-off
        detail.update(planner.stats(), env_steps=robot.steps - steps0, wall_s=round(time.perf_counter() - t0, 3))
        if result is None or not isinstance(result, SkillResult):
            return SkillResult(False, detail.get("reason", "no grasp"), detail)
        return result


class KinematicAttachGrasper(_SightedEntity):
    """`kinematic-attach`: set the arm to a collision-free IK solution at the object, attach the object to the
    gripper kinematically, set the arm to the carry pose. For fast evaluation only: it proves that the pose
    was reachable, not that a real grasp would hold. Oracle, like `oracle-mplib`."""

    name = "kinematic-attach"

    def __init__(self, config: dict | None = None):
        config = config or {}
        self.cache_dir = config.get("cache_dir")
        self.drive = DriveParams.from_dict(config.get("drive", {}))

    def grasp_entity(self, world, target_id: str) -> SkillResult:
        t0 = time.perf_counter()
        robot = robot_for(world)
        obj = world.spec.object(target_id)
        actor = world.actor(target_id)
        detail: dict = {"grasper": self.name, "target": target_id, "category": obj.category}
        top = world.spec.receptacle(obj.on).top_height
        p = actor.pose.sp.p
        robot.teleport_torso()
        planner = ArmPlanner(robot, self.cache_dir)
        for choice in range(STANDOFF_TRIES):
            fail = approach_entity(world, robot, obj.on, (float(p[0]), float(p[1])), detail, self.drive, choice,
                                   furniture=world.spec)
            if fail is not None:
                return fail if choice == 0 else SkillResult(False, "no collision-free arm pose at the object",
                                                             detail)
            result = self._attach(world, robot, planner, target_id, top, detail)
            if result is not None:
                detail.update(wall_s=round(time.perf_counter() - t0, 3))
                return result
        detail.update(planner.stats(), ik=planner.last_status, wall_s=round(time.perf_counter() - t0, 3))
        return SkillResult(False, "no collision-free arm pose at the object", detail)

    def _attach(self, world, robot: Robot, planner: ArmPlanner, target_id: str, top: float, detail: dict):
        actor = world.actor(target_id)
        obj = world.spec.object(target_id)
        p = actor.pose.sp.p
        planner.set_scene(world, (float(p[0]), float(p[1])), exclude=(target_id,))
        # No width limit: the fingers need not close around the object for a kinematic attachment.
        cands, width = grasp_candidates(actor, reach_yaw(robot, p), top, max_width=math.inf)
        detail["width"] = round(width, 3)
        start = actor.pose.sp.p.copy()
        # The hand hovers with its finger tips just above the object's top: nothing of the gripper overlaps
        # the object, so when it is let go it drops free instead of wedging between the fingers.
        _, hi = local_extents(actor)
        hover_z = float(start[2] + hi[2]) + FINGER_TIP + 0.01
        for k, cand in enumerate(cands[:MAX_CANDIDATES]):
            at = sapien.Pose([cand.pose.p[0], cand.pose.p[1], max(hover_z, float(cand.pose.p[2]))], cand.pose.q)
            q = planner.ik(at)
            if q is None:
                continue
            robot.teleport_arm(q)
            robot.attach(target_id, actor, kinematic=True)  # the fingers stay open: nothing to squeeze
            robot.cache["held_geometry"] = held_geometry(robot, actor)
            robot.teleport_arm(np.asarray(CARRY_ARM))
            robot.step(n=2)
            moved = float(np.linalg.norm(actor.pose.sp.p - start))
            off_surface = not touching(world, actor, obj.on)
            ok = moved > 0.05 and off_surface
            detail.update(candidate=k, moved_m=round(moved, 4), lifted_m=round(float(actor.pose.sp.p[2]) - top, 4),
                          **planner.stats(), env_steps=robot.steps)
            return SkillResult(ok, "" if ok else "object did not come off its surface", detail)
        return None
