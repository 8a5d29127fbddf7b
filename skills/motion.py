"""Collision-aware arm planning for Fetch with mplib, over the prepared planning URDF.

The static world reaches the planner as the robot map's obstacle boxes (plugins/roles/mapping.py: fitted
to what the exploration saw by the `rgbd` mapper, the catalog's parts under `oracle-spec`); the objects as
boxes around what the live camera sees (`set_scene(seen=...)`). The planner's base pose is set from the
simulator's `base_link` before each plan (the base joints are frozen in the planning URDF).

One `mplib.Planner` per process (building it parses the URDF and meshes: about a second); it is reused for
every world, its obstacle set replaced per call of `set_scene`.
"""

from __future__ import annotations

import math
import time
from functools import cache

import numpy as np
import sapien

from plugins.roles.mapping import map_of
from plugins.rotations import wrap_angle
from skills.planning_urdf import prepared_urdf
from skills.robot import TORSO_UP, Robot, unwrap_like
from worlds.fetch import ARM_JOINTS
from worlds.shapes import local_extents

_SCENE_NAMES: dict[int, list[str]] = {}  # obstacles currently in each shared planner
PLAN_SPEED = 1.5  # joint velocity limit (rad/s) for time parametrisation
PLAN_ACCEL = 2.0
# mplib's screw planner integrates the Jacobian open loop and reports success when the twist is used up,
# not when the gripper is there: near the edge of the reach it can end 10 cm off. Its result is kept
# only when it ends this close to the goal (metres; see ArmPlanner.miss).
SCREW_TOL = 0.01
# A short straight move (descend, lift, lower onto a surface) takes the straight joint-space path to the IK
# goal only when the hand stays within this of the straight line (metres): IK from random seeds can return
# the other elbow or wrist branch, and the path there swings the hand through a wide arc (it released
# objects 0.6 m above the surface).
SHORT_STRAY = 0.03
STRAIGHT_IKS = 4  # IK solutions whose straight joint-space paths a short move tries, nearest first
RRT_RETRY = 2.0  # a failed RRTConnect is tried once more with this many times its time budget
RRT_RANGE = 0.1  # RRTConnect's step (rad), mplib's default
ARM_LINKS = ("elbow_flex_link", "forearm_roll_link", "wrist_flex_link", "wrist_roll_link", "gripper_link")
# The links that hold the held box, or touch it where the hand closed on it: left out of its collision checks
HAND_LINKS = frozenset({"gripper_link", "l_gripper_finger_link", "r_gripper_finger_link", "wrist_roll_link"})
HELD_SHRINK = 0.005  # metres off each side of the held box in its own collision checks (the seen box's error)
HELD_SCREW_CHECKS = 16  # control steps of a screw motion the held box is checked at (the end and middles first)
HELD_RETRIES = 2  # more RRT tries where the held box touched the map's furniture on the path found
IK_MORE_STARTS = 40  # random IK starts a pre-grasp is tried with where the first ones found none (ArmPlanner.ik)


@cache
def _planner(urdf: str):
    import mplib

    planner = mplib.Planner(urdf=urdf, srdf=urdf.replace(".urdf", ".srdf"), move_group="gripper_link")
    n = len(planner.move_group_joint_indices)
    planner.joint_vel_limits = np.full(n, PLAN_SPEED)
    planner.joint_acc_limits = np.full(n, PLAN_ACCEL)
    return planner


def fcl_box(size, pose: sapien.Pose):
    from mplib.pymp.collision_detection import fcl

    return fcl.CollisionObject(fcl.Box(np.asarray(size, dtype=np.float64)), pose.p, pose.q)


def map_boxes(robot_map) -> list[tuple[str, list[float], sapien.Pose]]:
    """(name, full size, world pose) of every obstacle box of the robot map (furniture and walls)."""
    return [(b.name, list(b.size), sapien.Pose(list(b.centre), list(b.quat))) for b in robot_map.boxes]


class ArmPlanner:
    """mplib planning for one World: obstacles from the spec plus the objects' current poses."""

    def __init__(self, robot: Robot, cache_dir: str | None = None, torso: float = TORSO_UP):
        """`torso`: the torso height its plans are for (`Robot.raise_torso` must have brought it there)."""
        self.robot = robot
        self.urdf = str(prepared_urdf(cache_dir, torso=torso))
        t0 = time.perf_counter()
        self.planner = _planner(self.urdf)
        self.build_s = time.perf_counter() - t0
        names = list(self.planner.user_joint_names)
        self.full_names = names
        self.group = [names[i] for i in self.planner.move_group_joint_indices]
        assert self.group == list(ARM_JOINTS), f"unexpected move group {self.group}"
        self.names_in_scene: list[str] = []
        self.furniture: set[str] = set()  # the map's boxes (furniture, walls) among them
        self.walls: set[str] = set()  # those of them that are no surface's furniture (walls, tall obstacles)
        self.held_box: tuple[np.ndarray, sapien.Pose] | None = None  # (size, offset from gripper_link)
        self.held_checked = False  # whether moves with it keep it clear (`attach_box`)
        self.plan_s = 0.0
        self.plans = 0
        self.last_status = ""

    # -- scene --------------------------------------------------------------------------------------
    def set_scene(self, world, near: tuple[float, float], exclude: tuple[str, ...] = (), radius: float = 2.0,
                  object_margin: float = 0.005, objects: bool = True,
                  seen: list[tuple[str, list[float], sapien.Pose]] = ()) -> None:
        """Obstacles within `radius` of `near`: furniture and wall boxes (the robot map), and every object but
        `exclude` as a box around its current pose (objects move; the spec's positions are only where they
        began). `objects=False` leaves the objects' true poses out (the perception skills): `seen` boxes
        (name, size, pose), from what the camera saw, stand in for them."""
        # The mplib planner is shared by every ArmPlanner of the process: clear what any of them added.
        for name in _SCENE_NAMES.pop(id(self.planner), []):
            self.planner.remove_normal_object(name)
        self.names_in_scene = []
        _SCENE_NAMES[id(self.planner)] = self.names_in_scene
        robot_map = map_of(world)
        boxes = [b for b in map_boxes(robot_map) if math.dist(b[2].p[:2], near) < radius + max(b[1][:2])]
        self.furniture = {name for name, _, _ in boxes}
        self.walls = {name for name in self.furniture
                      if not any(name.startswith(f"{s.id}_") for s in robot_map.surfaces)}
        boxes += list(seen)
        for obj in world.spec.objects if objects else ():
            if obj.id in exclude:
                continue
            pose = world.actor(obj.id).pose.sp
            if math.dist(pose.p[:2], near) > radius:
                continue
            lo, hi = local_extents(world.actor(obj.id))
            size = (hi - lo) + object_margin
            centre = pose * sapien.Pose((lo + hi) / 2)
            boxes.append((obj.id, list(size), centre))
        for name, size, pose in boxes:
            self.planner.set_normal_object(name, fcl_box(size, pose))
            self.names_in_scene.append(name)

    def add_box(self, name: str, size, pose: sapien.Pose, furniture: bool = False) -> None:
        """One more obstacle box (world frame), until `remove_box` or the next `set_scene`; `furniture`: one of
        the map's, which the held box is kept clear of too (`held_hits`)."""
        self.planner.set_normal_object(name, fcl_box(size, pose))
        self.names_in_scene.append(name)
        if furniture:
            self.furniture.add(name)

    def remove_box(self, name: str) -> None:
        if name in self.names_in_scene:
            self.planner.remove_normal_object(name)
            self.names_in_scene.remove(name)
            self.furniture.discard(name)

    def attach_box(self, size, offset: sapien.Pose, checked: bool = False) -> None:
        """Let the planner know the gripper carries a box of `size` at `offset` from gripper_link; `checked`:
        keep it clear of the furniture and the robot itself in every move that carries it (`held_check`).
        Only an object that hangs far below the hand is checked so (a book carried by its edge swung into
        the table it came off and into the robot's shoulder): the seen box of one held from above stands in
        for it only roughly (a kettle's whole seen box under its knob), and checked it cost the protocol 3
        placements of 5 on a shelving unit that the unchecked moves made."""
        link = self.planner.link_name_2_idx["gripper_link"]
        self.held_checked = checked
        self.held_box = (np.asarray(size, dtype=np.float64), offset)
        self.planner.update_attached_box(self.held_box[0], np.concatenate([offset.p, offset.q]), link_id=link)

    def held_hits(self, arm_q: np.ndarray, walls_only: bool = False) -> set[str]:
        """What the held box (`attach_box`) touches with the arm at configuration `arm_q`: the map's furniture
        and walls and the robot's links but the hand's (HAND_LINKS), by name; the planning world left there.
        Why: mplib's attached box takes part in none of its collision checks (`collide`, `collide_full`, the
        RRT's), so a carried book was swung into the table it came off and into the robot's shoulder. Boxes
        over what the camera saw are left out: on a 5 cm grid, those of a neighbour beside a free spot reach
        over it, and the held box above the spot touched them (3 placements of the protocol's lost so).
        `walls_only`: the map's boxes that are no surface's furniture (walls), nothing else."""
        if self.held_box is None:
            return set()
        from mplib.pymp.collision_detection import fcl

        size, offset = self.held_box
        box = fcl_box(np.maximum(size - 2 * HELD_SHRINK, 0.005), self.fk(arm_q) * offset)
        request = fcl.CollisionRequest()
        world = self.planner.planning_world
        world.set_qpos_all(np.asarray(arm_q, dtype=np.float64))  # the links' collision shapes posed there
        model = self.planner.robot.get_fcl_model()
        obstacles = self.walls if walls_only else self.furniture
        pairs = [(n, o) for n, o in zip(world.get_normal_object_names(), world.get_normal_objects(), strict=True)
                 if n in obstacles]
        if not walls_only:
            pairs += [(n, o) for n, o in zip(model.get_collision_link_names(), model.get_collision_objects(),
                                             strict=True) if n not in HAND_LINKS]
        return {n for n, o in pairs if fcl.collide(box, o, request).is_collision()}

    def held_check(self, start: np.ndarray):
        """For a move from arm configuration `start` with the held box: configuration -> what the box touches
        there that it did not touch at `start` (it rests on, or stands in, what it was just taken off: the box is
        the seen one). None when nothing is held. A box not `checked` (`attach_box`) is still kept off the walls:
        an RRT path above a dresser by a wall swung a held bottle into it, and it fell to the floor."""
        if self.held_box is None:
            return None
        walls_only = not self.held_checked
        already = self.held_hits(start, walls_only)
        return lambda q: self.held_hits(q, walls_only) - already

    def _posed(self) -> np.ndarray:
        """Put the planner's robot where the real one is (base and joints); its full configuration."""
        full = self._sync()
        self.planner.robot.set_qpos(full, True)
        self.planner.planning_world.set_qpos_all(full[self.planner.move_group_joint_indices])
        return full

    def in_collision(self) -> list[tuple[str, str]]:
        self._posed()
        return [(c.link_name1, c.link_name2) for c in self.planner.planning_world.collide_full()]

    def base_touches(self) -> list[str]:
        """The scene's obstacles the base touches where it stands: every arm configuration collides then, so
        every IK and plan fails whatever the arm does."""
        return sorted({n for pair in self.in_collision() if "base_link" in pair for n in pair
                       if n in self.names_in_scene})

    def touches_scene(self) -> list[str]:
        """The scene's obstacles (the map's furniture and walls, seen boxes) the arm touches where it is now;
        the robot touching itself is not counted."""
        self._posed()
        return sorted({n for c in self.planner.planning_world.collide_full()
                       for n in (c.object_name1, c.object_name2) if n in self.names_in_scene})

    def forget_touching(self, among) -> list[str]:
        """Remove those of the scene's obstacles named `among` that the arm, or what it holds, touches where it
        is now; their names.
        Boxes built from what the camera saw stand where the robot itself is when the self-filter missed some
        of its points (a forearm's edge, a held object's side): the arm cannot be inside a real obstacle, and a
        start in collision fails every plan. Only seen boxes are given: the map's furniture stays whatever the arm
        touches. Call it once the seen boxes and the held box are set."""
        from mplib.pymp.collision_detection import fcl

        among = set(among) & set(self.names_in_scene)
        full = self._posed()
        world = self.planner.planning_world
        hit = {n for c in world.collide_full() for n in (c.object_name1, c.object_name2) if n in among}
        if self.held_box is not None:  # collide_full leaves the attached box out
            size, offset = self.held_box
            held = fcl_box(size, self.fk(full[self.planner.move_group_joint_indices]) * offset)
            objects = dict(zip(world.get_normal_object_names(), world.get_normal_objects(), strict=True))
            hit |= {n for n in among - hit if fcl.collide(held, objects[n], fcl.CollisionRequest()).is_collision()}
        for name in hit:
            self.planner.remove_normal_object(name)
            self.names_in_scene.remove(name)
        return sorted(hit)

    def path_touches(self, arm_path, base: sapien.Pose) -> list[str]:
        """The scene's obstacles the arm would touch going through `arm_path` (configurations) with the base
        at `base`, a pose it has not taken yet (which way to turn before a wide move). The robot touching
        itself is not counted (the tucked arm touches the torso's hull)."""
        full = self._sync()
        self.planner.set_base_pose(np.concatenate([base.p, base.q]))
        world = self.planner.planning_world
        hit: set[str] = set()
        try:
            for q in arm_path:
                world.set_qpos_all(np.asarray(q, dtype=np.float64))
                for c in world.collide_full():
                    hit.update(n for n in (c.object_name1, c.object_name2) if n in self.names_in_scene)
        finally:
            world.set_qpos_all(full[self.planner.move_group_joint_indices])
            self._sync()
        return sorted(hit)

    def unstick(self, toward: np.ndarray, max_tries: int = 5) -> None:
        """Move the arm a little toward `toward` while its current configuration collides in the planner
        (the tucked arm touches the torso's convex hull there, which makes every plan from it fail)."""
        for _ in range(max_tries):
            if not self.in_collision():
                return
            cur = self.robot.arm_target
            self.robot.move_arm(cur + 0.06 * (unwrap_like(np.asarray(toward), cur) - cur), settle=2)

    # -- planning -----------------------------------------------------------------------------------
    def _sync(self) -> np.ndarray:
        base = self.robot.base_link_pose()
        self.planner.set_base_pose(np.concatenate([base.p, base.q]))
        q = self.robot.qpos()
        full = np.zeros(len(self.full_names))
        for k, n in enumerate(self.full_names):
            full[k] = q[self.robot.index[n]]
        for k, n in enumerate(self.full_names):
            if n in ("upperarm_roll_joint", "forearm_roll_joint", "wrist_roll_joint"):
                full[k] = wrap_angle(full[k])
        return full

    def _timed(self, fn, *args, **kwargs):
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            self.plan_s += time.perf_counter() - t0
            self.plans += 1

    def ik(self, pose: sapien.Pose, n_init: int = 12, more: int = 0) -> np.ndarray | None:
        """A collision-free arm configuration putting gripper_link at `pose` (world frame), nearest to the
        current one; None if none was found. Where `n_init` starts find none, `more` are tried (IK_MORE_STARTS
        for a pre-grasp: near the edge of the reach, a level hand close to the shoulder, 12 random starts found
        one in 4 to 9 calls of 10, 40 in every call; not for every call: a failing one took 55 ms, with 40 141 ms)."""
        found = self.iks(pose, n_init)
        if not found and more:
            found = self.iks(pose, more)
        return found[0] if found else None

    def iks(self, pose: sapien.Pose, n_init: int = 12, seed: np.ndarray | None = None) -> list[np.ndarray]:
        """The distinct collision-free arm configurations found for `pose` (the current one, or the arm
        configuration `seed`, and `n_init` - 1 random starts), nearest to that one first: the nearest is not
        always the one whose way there is free (`last_status` says why when none was found)."""
        full = self._sync()
        if seed is not None:
            full[self.planner.move_group_joint_indices] = seed
        goal = self.planner.transform_goal_to_wrt_base(np.concatenate([pose.p, pose.q]))
        status, results = self._timed(self.planner.IK, goal, full, n_init_qpos=n_init)
        if status != "Success" or not results:
            self.last_status = f"{status} {self.why_ik_failed(goal, full)}"
            return []
        idx = self.planner.move_group_joint_indices
        cur = full[idx]
        return [np.asarray(r[idx], dtype=np.float64)
                for r in sorted(results, key=lambda r: float(np.abs(r[idx] - cur).sum()))]

    def why_ik_failed(self, goal: np.ndarray, full: np.ndarray, tries: int = 6) -> str:
        """What blocks the IK solutions that ignore collisions (for the failure's detail)."""
        model = self.planner.pinocchio_model
        link = self.planner.link_name_2_idx["gripper_link"]
        idx = self.planner.move_group_joint_indices
        seen: dict[str, int] = {}
        reached = 0
        for k in range(tries):
            q, ok, _ = model.compute_IK_CLIK(link, goal, full if k == 0 else model.get_random_configuration(), [])
            if not ok or not self.planner.wrap_joint_limit(q):
                continue
            reached += 1
            self.planner.planning_world.set_qpos_all(q[idx])
            for c in self.planner.planning_world.collide_full():
                key = f"{c.link_name1}/{c.object_name2 if c.object_name2 != 'robot' else c.link_name2}"
                seen[key] = seen.get(key, 0) + 1
        return f"(reached {reached}/{tries}; collisions: {sorted(seen, key=seen.get, reverse=True)[:3]})"

    def plan_pose(self, pose: sapien.Pose, screw: bool = True, rrt: bool = True, use_attach: bool = False,
                  planning_time: float = 1.0, ik_more: int = 0) -> np.ndarray | None:
        """Arm positions (one per control step) that take gripper_link to `pose`: an IK solution near the
        current configuration reached by a straight joint-space path when that path is collision-free (the
        common case for short moves: descend, lift, retreat), else a screw motion, else RRTConnect
        (`rrt=False` for moves that must stay short and straight: then a joint-space path whose hand strays
        more than SHORT_STRAY from the straight line is left for the screw motion; `ik_more`: `ik`'s `more`).
        Where the nearest IK solution's straight path is not free or strays, a short move tries the next
        STRAIGHT_IKS - 1 solutions' too before the screw motion: a level hand over a 0.96 m top, its book to be
        lowered 30 cm, found no straight move down on its nearest branch, and the screw motion stopped 2 cm short.
        None when nothing was found."""
        found = self.iks(pose)
        if not found and ik_more:
            found = self.iks(pose, ik_more)
        goal = found[0] if found else None
        for q in found[:1 if rrt else STRAIGHT_IKS]:
            path = self.straight(q, use_attach)
            stray = self.strays(path, pose) if path is not None and not rrt else 0.0
            if stray > SHORT_STRAY:
                self.last_status = f"the joint-space path strays {stray:.2f} m off the line"
                path = None
            if path is not None:
                return path
        if screw:
            ik_status = self.last_status if goal is None else ""
            path = self.plan_screw(pose, use_attach)
            if path is not None:
                return path
            if ik_status:  # why there was no IK goal says more than the screw motion's failure
                self.last_status = f"IK: {ik_status}; screw: {self.last_status}"
        if rrt and goal is not None:
            return self.plan_qpos(goal, use_attach=use_attach, planning_time=planning_time)
        return None

    def plan_screw(self, pose: sapien.Pose, use_attach: bool = False) -> np.ndarray | None:
        """Arm positions (one per control step) moving gripper_link along the straight line (and the
        shortest turn) to `pose`, collision-checked: the Jacobian follows the arm's current branch all the way.
        None when it collides or ends more than SCREW_TOL off."""
        full = self._sync()
        res = self._timed(self.planner.plan_screw, np.concatenate([pose.p, pose.q]), full,
                          time_step=1.0 / self.robot.control_freq, use_attach=use_attach)
        self.last_status = res["status"]
        if res["status"] != "Success" or not len(res["position"]):
            return None
        path = np.asarray(res["position"])
        miss = self.miss(path[-1], pose)
        if miss > SCREW_TOL:
            self.last_status = f"screw plan ends {miss:.3f} m off"
            return None
        held = self.held_check(full[self.planner.move_group_joint_indices]) if use_attach else None
        if held is not None:
            for k in bisection_order(len(path))[:HELD_SCREW_CHECKS]:
                if touched := held(path[k]):
                    self.last_status = f"screw plan: the held object touches {sorted(touched)[:3]}"
                    return None
        return path

    def strays(self, path: np.ndarray, pose: sapien.Pose, samples: int = 8) -> float:
        """How far (m) gripper_link strays along `path` from the straight line from where it is to `pose`."""
        a, b = self.robot.tcp_pose().p, np.asarray(pose.p)
        ab = b - a
        worst = 0.0
        for k in np.linspace(0, len(path) - 1, min(samples, len(path))).astype(int):
            p = self.fk(path[k]).p
            t = float(np.clip(np.dot(p - a, ab) / max(float(np.dot(ab, ab)), 1e-9), 0.0, 1.0))
            worst = max(worst, float(np.linalg.norm(p - (a + t * ab))))
        return worst

    def miss(self, arm_q: np.ndarray, pose: sapien.Pose) -> float:
        """Distance (m, plus 0.1 m per radian of rotation) between gripper_link at arm configuration `arm_q`
        and `pose`, by the planner's own kinematics."""
        got = self._fk_base(arm_q)
        want = self.planner.transform_goal_to_wrt_base(np.concatenate([pose.p, pose.q]))
        dot = min(1.0, abs(float(np.dot(got[3:], want[3:]))))
        return float(np.linalg.norm(got[:3] - want[:3])) + 0.1 * 2 * math.acos(dot)

    def _fk_base(self, arm_q: np.ndarray) -> np.ndarray:
        """gripper_link's pose (xyz, wxyz) in the base frame at arm configuration `arm_q`."""
        full = self._sync()
        full[self.planner.move_group_joint_indices] = arm_q
        model = self.planner.pinocchio_model
        model.compute_forward_kinematics(full)
        return model.get_link_pose(self.planner.link_name_2_idx["gripper_link"])

    def reach(self, arm_q: np.ndarray) -> float:
        """How far (m, horizontally) the elbow, forearm, wrist and hand reach from the base centre at `arm_q`:
        what the navigator's clearance around the base must cover while the arm is held so."""
        full = self._sync()
        full[self.planner.move_group_joint_indices] = arm_q
        model = self.planner.pinocchio_model
        model.compute_forward_kinematics(full)
        idx = self.planner.link_name_2_idx
        return max(float(np.hypot(*model.get_link_pose(idx[n])[:2])) for n in ARM_LINKS if n in idx)

    def fk(self, arm_q: np.ndarray) -> sapien.Pose:
        """gripper_link's world pose at arm configuration `arm_q`, by the planner's kinematics."""
        got = self._fk_base(arm_q)
        return self.robot.base_link_pose() * sapien.Pose(got[:3], got[3:])

    def straight(self, goal: np.ndarray, use_attach: bool = False, speed: float = PLAN_SPEED * 0.6,
                 check_every: float = 0.05) -> np.ndarray | None:
        """The straight joint-space path from the current arm configuration to `goal`, sampled one point
        per control step, if every `check_every` rad along it is collision-free; else None."""
        full = self._sync()
        idx = self.planner.move_group_joint_indices
        start = full[idx]
        goal = unwrap_like(np.asarray(goal, dtype=np.float64), start)
        span = float(np.abs(goal - start).max())
        world = self.planner.planning_world
        world.set_use_attach(use_attach)
        t0 = time.perf_counter()
        held = self.held_check(start) if use_attach else None
        try:
            for t in np.linspace(0.0, 1.0, max(2, int(span / check_every) + 1))[1:]:
                q = start + (goal - start) * t
                world.set_qpos_all(q)
                if world.collide_full():
                    self.last_status = "straight path collides"
                    return None
                if held is not None and (touched := held(q)):
                    self.last_status = f"straight path: the held object touches {sorted(touched)[:3]}"
                    return None
        finally:
            world.set_use_attach(False)
            self.plan_s += time.perf_counter() - t0
        return self.segment(start, goal, speed)

    def segment(self, a: np.ndarray, b: np.ndarray, speed: float = PLAN_SPEED * 0.6) -> np.ndarray:
        """Arm configurations (one per control step, `a` itself left out) along the straight joint-space line
        from `a` to `b`, at `speed` rad/s on average for the joint that moves most, easing in and out (no
        velocity jumps at the ends)."""
        span = float(np.abs(b - a).max())
        n = max(2, int(np.ceil(span / speed * self.robot.control_freq)))
        s = np.linspace(0.0, 1.0, n + 1)[1:]
        s = 0.5 - 0.5 * np.cos(np.pi * s)
        return a + (b - a) * s[:, None]

    def plan_qpos(self, goal: np.ndarray, use_attach: bool = False, planning_time: float = 1.0,
                  retry: bool = True) -> np.ndarray | None:
        """RRTConnect to arm configuration `goal`: one arm configuration per control step along its shortcut
        path (`shortcut`); `retry=False` for moves that may fail at no cost (one try).

        OMPL's own path simplification is skipped: it took 1.3 s of a 1.4 s plan (the search 0.08 s), most of
        an episode's planning time; greedy shortcutting over the waypoints takes a few hundred collision
        checks."""
        if self.in_collision():  # RRT from a colliding start spends its whole time budget and fails
            self.last_status = f"start in collision {self.in_collision()[:2]}"
            return None
        full = self._sync()
        limits = self.planner.joint_limits  # as mplib does: a start a hair outside a limit is invalid to OMPL
        full = np.clip(full, limits[:len(full), 0] + 1e-3, limits[:len(full), 1] - 1e-3)
        idx = self.planner.move_group_joint_indices
        goal = np.asarray(goal, dtype=np.float64)
        world = self.planner.planning_world
        held = self.held_check(full[idx]) if use_attach else None
        if held is not None and (touched := held(goal)):
            self.last_status = f"the held object touches {sorted(touched)[:3]} at the goal"
            return None
        world.set_use_point_cloud(False)
        world.set_use_attach(use_attach)
        self.planner.robot.set_qpos(full, True)
        try:
            # RRTConnect's budget is wall time: on a loaded machine (parallel workers, CI) one second holds
            # fewer samples, and a path found in 0.7 s when idle is missed. A second try gets twice the time.
            budgets = [planning_time, RRT_RETRY * planning_time][:2 if retry else 1]
            for budget in budgets:
                status, path = self._timed(self.planner.planner.plan, full[idx], [goal], time=budget,
                                           range=RRT_RANGE, no_simplification=True)
                self.last_status = "Success" if status == "Exact solution" else f"RRT Failed. {status}"
                if status == "Exact solution":
                    t0 = time.perf_counter()
                    path = self.shortcut(np.asarray(path), held)
                    self.plan_s += time.perf_counter() - t0
                    if path is not None:
                        return path
                    self.last_status = "RRT path touches an obstacle between OMPL's checks"
                    if held is not None and len(budgets) < 2 + HELD_RETRIES:
                        # OMPL plans blind to the held box: another random path may keep it clear
                        budgets.append(planning_time)
            return None
        finally:
            world.set_use_attach(False)
            self._sync()

    def shortcut(self, waypoints: np.ndarray, held=None) -> np.ndarray | None:
        """The control steps of straight segments (`segment`) through `waypoints` (first the start), where
        every run of waypoints that one segment can skip is skipped: from each kept waypoint, to the farthest
        one whose segment is collision-free at each of its control steps. The steps are what was checked (a
        spline through the kept points, as a time parametrisation fits one, bulges off the segments: mplib's
        own paths touched an obstacle at up to 7 control steps in such a test). None when an edge of the
        RRT's own path collides at a control step (OMPL checks its edges more coarsely), or the held box
        touches something there (`held`: `held_check`'s; OMPL does not check it at all). The planning world
        must hold what the path was planned in."""
        world = self.planner.planning_world

        def steps_if_free(a, b):
            steps = self.segment(a, b)
            for k in bisection_order(len(steps)):  # every step, the middle ones first: a blocked segment
                world.set_qpos_all(steps[k])      # is mostly blocked in its middle, found in a few checks
                if world.collide() or (held is not None and held(steps[k])):
                    return None
            return steps

        out: list[np.ndarray] = []
        i = 0
        while i < len(waypoints) - 1:
            for j in range(len(waypoints) - 1, i, -1):
                steps = steps_if_free(waypoints[i], waypoints[j])
                if steps is not None:
                    out.append(steps)
                    i = j
                    break
            else:
                return None
        return np.concatenate(out) if out else np.asarray(waypoints[-1:])

    def stats(self) -> dict:
        return {"planner_build_s": round(self.build_s, 3), "plan_s": round(self.plan_s, 4), "plans": self.plans}


def bisection_order(n: int) -> list[int]:
    """0..n-1, each once: the last, then the middle, then the middles of the halves, of the quarters, ..."""
    out = [n - 1] if n > 0 else []
    spans = [(0, n - 2)]
    while spans:
        nxt = []
        for lo, hi in spans:
            if lo > hi:
                continue
            mid = (lo + hi) // 2
            out.append(mid)
            nxt += [(lo, mid - 1), (mid + 1, hi)]
        spans = nxt
    return out
