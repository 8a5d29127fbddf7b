"""The one handle through which every skill moves Fetch: joint-position arm control, base velocity, gripper,
torso, and a kinematic attachment that follows the gripper.

Why one handle per World: skills of an episode run one after another on the same simulator (navigate,
grasp, navigate, place) and must share state that the simulator does not keep: the arm's commanded target,
which object is held and how (by friction or attached kinematically), and the navigator that brought the
base (the grasper and placer approach their stand-off with the same one). `robot_for(world)` returns the
handle, created on first use; a fresh World (the next episode) gets a fresh handle.

Control: the env is switched to ManiSkill's `pd_joint_pos` mode (absolute arm joint targets, the gripper's
normalised opening, body joint deltas, base forward/yaw velocity), whose 13-dim action has the same shape as
the env's default mode, so `env.step` accepts it. Planned arm trajectories are followed point by point.
"""

from __future__ import annotations

import dataclasses
import math
import weakref
from dataclasses import dataclass
from typing import Any

import numpy as np
import sapien
import torch

from plugins.roles.skills import simulator_of
from plugins.rotations import wrap_angle, yaw_quat
from plugins.types import Pose2D
from worlds.fetch import ARM_JOINTS, BASE_JOINTS, FINGER_TARGETS, TUCKED

CONTROL_MODE = "pd_joint_pos"
GRIPPER_JOINTS = ("l_gripper_finger_joint", "r_gripper_finger_joint")
GRIPPER_OPEN = 1.0  # normalised gripper action: +1 = 0.05 m per finger (fully open)


def finger_action(target: float) -> float:
    """The normalised gripper action that aims each finger at `target` metres (worlds/fetch.py)."""
    lo, hi = FINGER_TARGETS
    return 2.0 * (target - lo) / (hi - lo) - 1.0


GRIPPER_CLOSED = finger_action(-0.01)  # 1 cm past closed: squeezes thin objects with force (ManiSkill's)
GRIPPER_FIRM = finger_action(FINGER_TARGETS[0])  # 4 cm past: a vessel's 8 mm wall pinched with 44 N, not 14
TORSO_UP = 0.37  # torso height for manipulation; the planning URDF freezes the torso here

# Arm pose for carrying: gripper pointing down 0.28 m ahead of the base centre at 1.2 m (torso up), so a
# held object hangs upright above the base's front, every arm link stays within 0.32 m of the base centre
# (inside the floor plan's margin: a wider pose hit walls when the base turned) and the fingers clear the
# head, open or closed. Found once with mplib's IK (collision-free) and kept as data.
CARRY_ARM = (1.22, -1.019, -2.307, 1.796, 0.404, 1.725, -1.101)
# From the tucked arm (worlds.fetch.TUCKED) to CARRY_ARM: straighten the wrist, raise the shoulder, then
# unfold; every segment checked collision-free in the planner (the direct joint path hits the base).
UNFOLD = ((1.32, 1.40, -0.2, 1.72, 0.0, 0.0, 0.0), (1.32, 0.0, -0.2, 1.72, 0.0, 0.0, 0.0),
          (1.32, -0.8, 0.0, 0.0, 0.0, 0.0, 0.0), CARRY_ARM)
# Arm pose for looking: the gripper pointing down 0.5 m to the left of the base centre at 1.0 m (torso up),
# outside the head camera's view (the carry pose hangs the hand right in front of it). A straight joint move
# from CARRY_ARM; found once with mplib's IK and kept as data, like CARRY_ARM.
LOOK_ARM = (1.442, -1.204, -2.826, -1.818, -0.134, -0.978, 0.242)
HEAD_JOINTS = ("head_pan_joint", "head_tilt_joint")


@dataclass
class Attachment:
    """A held object. `kinematic`: the object is a kinematic body set to `gripper_pose * offset` after every
    step (the fast grasper); otherwise it is held by the fingers' friction and only remembered."""

    entity_id: str  # "" when the grasper does not know it (the perception grasper)
    actor: Any  # the simulator body, for the simulator's bookkeeping (teleports carry it); None if unknown
    offset: sapien.Pose
    kinematic: bool
    groups: list | None = None  # collision groups of a kinematic object's shapes, restored on release


class Robot:
    """Stepping and state of one World's Fetch (see the module docstring)."""

    def __init__(self, world):
        self.world = world
        self.base = world.base
        agent = self.base.agent
        self.agent = agent
        if agent.control_mode != CONTROL_MODE:
            agent.set_control_mode(CONTROL_MODE)
            agent.controller.reset()
        self.control_freq = float(self.base.control_freq)
        names = [j.name for j in agent.robot.get_active_joints()]
        self.index = {n: i for i, n in enumerate(names)}
        self.arm_idx = [self.index[n] for n in ARM_JOINTS]
        self.gripper_idx = [self.index[n] for n in GRIPPER_JOINTS]
        self.base_idx = [self.index[n] for n in BASE_JOINTS]
        self.torso_idx = self.index["torso_lift_joint"]
        self.head_idx = [self.index[n] for n in HEAD_JOINTS]
        self.head_target: np.ndarray | None = None  # (pan, tilt) held while set (see `point_head`)
        self.torso_target = float(self.qpos()[self.torso_idx])
        self.arm_target = self.qpos()[self.arm_idx].copy()
        self.gripper = GRIPPER_OPEN if self.qpos()[self.gripper_idx].mean() > 0.02 else GRIPPER_CLOSED
        self.steps = 0
        self.held: Attachment | None = None
        self.cache: dict[str, Any] = {}
        self.approach = None  # set by the navigator that ran last: callable(world, Pose2D) -> SkillResult
        # Localisation: the planar rigid transform (tx, ty, tyaw) from the simulator's frame to the frame the
        # robot believes it is in. Identity: the robot knows its pose (the default, the README's localisation
        # assumption). `mislocalise` sets it (`planar`'s `pose_noise`). Every pose a skill reads from the
        # robot (base, base link, hand, arm links, head camera) is a believed one, so live perception, the arm
        # and the base agree with one another and only what was mapped before (the map, the selected
        # images' poses) is off by the error, as with a real robot's localisation error.
        self.belief = (0.0, 0.0, 0.0)
        self.pose_error = (0.0, 0.0, 0.0)  # (dx, dy, dyaw) of the believed base pose when `mislocalise` ran

    # -- state --------------------------------------------------------------------------------------
    def qpos(self) -> np.ndarray:
        return self.agent.robot.get_qpos()[0].cpu().numpy().astype(np.float64)

    def arm_qpos(self) -> np.ndarray:
        return self.qpos()[self.arm_idx]

    def base_pose(self) -> Pose2D:
        """Where the robot believes its base is (the base joints, through `belief`)."""
        q = self.qpos()
        x, y, yaw = float(q[self.base_idx[0]]), float(q[self.base_idx[1]]), float(q[self.base_idx[2]])
        dx, dy, dyaw = self.belief
        if dx == dy == dyaw == 0.0:
            return Pose2D(x, y, yaw)
        c, s = math.cos(dyaw), math.sin(dyaw)
        return Pose2D(c * x - s * y + dx, s * x + c * y + dy, yaw + dyaw)

    def believed(self, pose: sapien.Pose) -> sapien.Pose:
        """A simulator-frame pose of the robot's own body as the robot believes it (see `belief`)."""
        dx, dy, dyaw = self.belief
        if dx == dy == dyaw == 0.0:
            return pose
        return sapien.Pose([dx, dy, 0.0], yaw_quat(dyaw)) * pose

    def mislocalise(self, dx: float = 0.0, dy: float = 0.0, dyaw: float = 0.0) -> None:
        """From now on the robot believes its base stands at (x + dx, y + dy, yaw + dyaw) where it truly stands
        at (x, y, yaw), and reads every other pose of its body through the same rigid transform (a heading
        error turns the belief about the robot, not about the world's origin); all zero: the true pose."""
        q = self.qpos()
        x, y = float(q[self.base_idx[0]]), float(q[self.base_idx[1]])
        c, s = math.cos(dyaw), math.sin(dyaw)
        self.belief = (x + dx - (c * x - s * y), y + dy - (s * x + c * y), float(dyaw))
        self.pose_error = (float(dx), float(dy), float(dyaw))

    def base_link_pose(self) -> sapien.Pose:
        return self.believed(self.agent.base_link.pose.sp)

    def tcp_pose(self) -> sapien.Pose:
        return self.believed(self.agent.tcp.pose.sp)

    def link_position(self, name: str) -> np.ndarray:
        """Believed position of one of the robot's links (the arm chain, the head)."""
        return self.believed(self.agent.robot.links_map[name].pose.sp).p

    def head_camera_pose(self) -> sapien.Pose:
        """Believed pose of the head camera (SAPIEN camera frame)."""
        return self.believed(self.world.head_camera().camera.get_global_pose().sp)

    def gripper_opening(self) -> float:
        return float(self.qpos()[self.gripper_idx].sum())

    # -- stepping -----------------------------------------------------------------------------------
    def step(self, base: tuple[float, float] = (0.0, 0.0), n: int = 1) -> None:
        action = np.zeros(13, dtype=np.float32)
        action[:7] = self.arm_target
        action[7] = self.gripper
        action[11] = float(np.clip(base[0], -1.0, 1.0))
        action[12] = float(np.clip(base[1] / 3.14, -1.0, 1.0))
        for _ in range(n):
            # The body controller takes deltas from the current position, so a zero delta holds nothing and
            # the torso sinks under the arm: command the remaining error to the torso target every step.
            q = self.qpos()
            action[10] = float(np.clip((self.torso_target - q[self.torso_idx]) / 0.1, -1.0, 1.0))
            if self.head_target is not None:
                action[8:10] = np.clip((self.head_target - q[self.head_idx]) / 0.1, -1.0, 1.0)
            self.base.step(action)
            self.steps += 1
            self._follow_attachment()
            for observe in self.world.step_observers:
                observe()

    def point_head(self, pan: float, tilt: float, max_steps: int = 40, tol: float = 0.01) -> float:
        """Drive the head to (pan, tilt) radians and hold it there; returns the final error."""
        self.head_target = np.array([pan, tilt], dtype=np.float64)
        err = math.inf
        for _ in range(max_steps):
            err = float(np.abs(self.qpos()[self.head_idx] - self.head_target).max())
            if err < tol:
                break
            self.step()
        return err

    def body_in_hand(self):
        """(entity id, actor) of the object the fingers hold, or ("", None). The simulator's bookkeeping only:
        a teleport must carry a held body along (`teleport_joints` asks when it moves one whose body no
        skill named). No skill decides anything on it; it reads the world's entities."""
        for obj in self.world.spec.objects:
            actor = self.world.actor(obj.id)
            if bool(self.agent.is_grasping(actor)[0]):
                return obj.id, actor
        return "", None

    def _follow_attachment(self) -> None:
        h = self.held
        if h is None or not h.kinematic:
            return
        h.actor.set_pose(self.agent.tcp.pose.sp * h.offset)

    def follow(self, positions: np.ndarray, settle: int = 6, tol: float = 0.02) -> float:
        """Track a planned arm trajectory (one point per control step), then wait until the arm is within
        `tol` rad of the last point or `settle` extra steps pass. Returns the final max joint error."""
        cur = self.arm_target
        for q in positions:
            self.arm_target = unwrap_like(np.asarray(q, dtype=np.float64), cur)
            cur = self.arm_target
            self.step()
        for _ in range(settle):
            if np.abs(self.arm_qpos() - self.arm_target).max() < tol:
                break
            self.step()
        return float(np.abs(self.arm_qpos() - self.arm_target).max())

    def move_arm(self, goal: np.ndarray, speed: float = 1.2, settle: int = 10) -> float:
        """Straight joint-space move to `goal` at `speed` rad/s (no collision checking: for short moves
        the caller has checked, or for moves in free space above the base)."""
        start = self.arm_target.copy()
        goal = unwrap_like(np.asarray(goal, dtype=np.float64), start)
        n = max(2, int(math.ceil(np.abs(goal - start).max() / speed * self.control_freq)))
        return self.follow([start + (goal - start) * t for t in np.linspace(0, 1, n + 1)[1:]], settle)

    def tucked(self) -> bool:
        return bool(np.abs(self.arm_qpos() - np.asarray(TUCKED)).max() <= 0.15)

    def unfold(self, speed: float = 1.5) -> None:
        """Bring the arm from the tucked pose to the carry pose along UNFOLD (no-op when not tucked)."""
        if not self.tucked():
            return
        for q in UNFOLD:
            self.move_arm(np.asarray(q), speed=speed, settle=2)

    def set_gripper(self, value: float, steps: int = 12) -> None:
        self.gripper = value
        self.step(n=steps)

    def raise_torso(self, height: float = TORSO_UP, max_steps: int = 120) -> float:
        """Drive the torso to `height` (it moves at most 0.1 m/s: ~4 s from the bottom). The planning URDF
        freezes the torso at TORSO_UP, so plans are only valid once it is there. Returns the final error."""
        self.torso_target = height
        for _ in range(max_steps):
            if abs(height - self.qpos()[self.torso_idx]) < 0.003:
                break
            self.step()
        return float(abs(height - self.qpos()[self.torso_idx]))

    def settle_base(self, max_steps: int = 10) -> int:
        used = 0
        while used < max_steps:
            qv = self.agent.robot.get_qvel()[0].cpu().numpy()[self.base_idx]
            if np.abs(qv).max() < 0.01:
                break
            self.step()
            used += 1
        return used

    # -- teleports (fast evaluation paths) ----------------------------------------------------------
    def teleport_joints(self, values: dict[int, float]) -> None:
        """Set joints without physics. A held object (by friction too) is carried along with the gripper."""
        robot = self.agent.robot
        held = self.held
        if held is not None and held.actor is None:  # held by a perception grasper: the simulator finds it
            eid, actor = self.body_in_hand()
            if actor is not None:
                self.held = held = dataclasses.replace(held, entity_id=held.entity_id or eid, actor=actor)
        held = held if held is not None and held.actor is not None else None
        hand = self.agent.tcp.pose.sp  # the simulator's own bookkeeping: true poses, not believed ones
        rel = hand.inv() * held.actor.pose.sp if held is not None else None
        q = robot.get_qpos().clone()
        for i, v in values.items():
            q[0, i] = v
        robot.set_qpos(q)
        robot.set_qvel(torch.zeros_like(robot.get_qvel()))
        # The PD targets must follow, or the next step drags the joints back.
        self.agent.controller.reset()
        self.arm_target = self.qpos()[self.arm_idx].copy()
        if held is not None:
            held.actor.set_pose(self.agent.tcp.pose.sp * rel)
            if not held.kinematic:
                held.actor.set_linear_velocity(torch.zeros((1, 3)))
                held.actor.set_angular_velocity(torch.zeros((1, 3)))

    def teleport_base(self, pose: Pose2D) -> None:
        """Put the base where the robot would believe it at `pose` (`belief` undone)."""
        dx, dy, dyaw = self.belief
        c, s = math.cos(-dyaw), math.sin(-dyaw)
        x, y = pose.x - dx, pose.y - dy
        self.teleport_joints({self.base_idx[0]: c * x - s * y, self.base_idx[1]: s * x + c * y,
                              self.base_idx[2]: pose.yaw - dyaw})

    def teleport_arm(self, q: np.ndarray) -> None:
        self.teleport_joints({i: float(v) for i, v in zip(self.arm_idx, q, strict=True)})

    def teleport_torso(self, height: float = TORSO_UP) -> None:
        self.torso_target = height
        self.teleport_joints({self.torso_idx: height})

    # -- holding ------------------------------------------------------------------------------------
    def attach(self, entity_id: str, actor, kinematic: bool) -> None:
        offset = self.agent.tcp.pose.sp.inv() * actor.pose.sp  # true poses: the simulator's bookkeeping
        groups = None
        if kinematic:
            # A kinematic body overlapping the fingers would push the arm off its targets with unbounded
            # force: while attached it collides with nothing.
            body = actor._objs[0].find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
            body.kinematic = True
            groups = [list(s.get_collision_groups()) for s in body.get_collision_shapes()]
            for shape in body.get_collision_shapes():
                shape.set_collision_groups([0, 0, 0, 0])
        self.held = Attachment(entity_id, actor, offset, kinematic, groups)

    def release(self) -> Attachment | None:
        h = self.held
        if h is not None and h.kinematic:
            body = h.actor._objs[0].find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
            for shape, groups in zip(body.get_collision_shapes(), h.groups, strict=True):
                shape.set_collision_groups(groups)
            body.kinematic = False
            body.set_linear_velocity([0.0, 0.0, 0.0])
            body.set_angular_velocity([0.0, 0.0, 0.0])
            body.wake_up()  # a body that was kinematic may be asleep: it would hang in the air
        self.held = None
        return h


def unfold_path(per_segment: int = 8) -> list[np.ndarray]:
    """Arm configurations along Robot.unfold's joint-space moves, from TUCKED (for checking the sweep)."""
    out, prev = [], np.asarray(TUCKED, dtype=np.float64)
    for q in UNFOLD:
        q = np.asarray(q, dtype=np.float64)
        out += [prev + (q - prev) * t for t in np.linspace(0.0, 1.0, per_segment + 1)[1:]]
        prev = q
    return out


def carry_arm_near(q: np.ndarray) -> np.ndarray:
    """CARRY_ARM with the wrist roll turned by half turns to lie nearest `q`'s: the two fingers are
    symmetric, so the hand holds the object the same way, and the arm need not spin a held object through
    up to 4 radians on the way (a friction grip lets go under that)."""
    goal = np.asarray(CARRY_ARM, dtype=np.float64).copy()
    goal[6] += math.pi * round((float(q[6]) - goal[6]) / math.pi)
    return goal


def unwrap_like(q: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Shift the continuous joints (upperarm, forearm and wrist roll) by whole turns to lie nearest `ref`, so
    a planned angle of 0.1 does not make the PD controller spin a joint that reads 2*pi + 0.1."""
    q = q.copy()
    for k in (2, 4, 6):
        q[k] = ref[k] + wrap_angle(q[k] - ref[k])
    return q


_ROBOTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def robot_for(world) -> Robot:
    """The Robot handle of `world` (one per World object: a skill given the World and one given its
    `RobotView` drive the same body, with the same held object and joint targets)."""
    world = simulator_of(world)
    robot = _ROBOTS.get(world)
    if robot is None:
        robot = Robot(world)
        _ROBOTS[world] = robot
        world.hold_step = lambda n: robot.step(n=n)  # the world's judge settles the body through it
    return robot
