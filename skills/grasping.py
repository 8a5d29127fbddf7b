"""The grasp motion every grasper shares: the approach to a stand-off in front of the receptacle holding the
target (skills/approach.py), unfolding the arm clear of the furniture (`unfold_clear`), the grasp itself
(`attempt_grasps`: pre-grasp, descent, close, lift, carry) and the way back to the carry pose, ready for
the next navigation.

No grasper lives here: the perception grasper (skills/perception_grasping.py, the default) and the oracle
graspers (skills/oracle_grasping.py, which read simulator ground truth) both drive this motion; what
differs is how they find the object and how the hold is checked (`Hold`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import sapien

from plugins.roles.mapping import map_of
from plugins.rotations import wrap_angle, yaw_quat
from plugins.types import Pose2D, SkillResult
from skills.approach import (
    LEAD,
    OUT_OF_REACH,
    stand_offs,
    standoff_plan,
    top_down,
)
from skills.motion import IK_MORE_STARTS, ArmPlanner
from skills.navigation import DriveParams, back_straight, drive, floor_plan
from skills.robot import CARRY_ARM, GRIPPER_CLOSED, GRIPPER_OPEN, Robot, carry_arm_near, unfold_path
from worlds.fetch import STANDOFF

LIFT = 0.12  # metres the object is lifted straight up after closing
PRE_GRASP = 0.10  # metres above the grasp pose the gripper comes down from
MAX_CANDIDATES = 6
STANDOFF_TRIES = 2  # stand-offs tried when the target is out of the arm's reach from the first
MAX_REACH = 0.95  # metres, shoulder to target: a second stand-off farther than this is not worth driving to
CARRY_SPEED = 0.5  # rad/s of the arm's move to the carry pose with the object in the hand
CARRY_LEANS = (math.pi / 2, 2.0, 1.0, 0.0)  # radians from the base's heading a leaning carried hand may point
UNREACHED = 2  # further stand-offs tried when the drive to one found no path
# After a lift shorter than LIFT (no IK for 12 cm up with the hand pointing down at ~1.3 m, over a tall shelf)
# the base backs this far (at BACK_SPEED m/s) before the carry: the hand-down carry spots 0.30 m ahead of the
# base left a kettle held by its knob hanging 1 cm above a 1.03 m shelf, over its top.
BACK_AFTER_SHORT_LIFT = 0.2
BACK_SPEED = 0.1


def approach_entity(world, robot: Robot, receptacle_id: str, point: tuple[float, float], detail: dict,
                    drive_params: DriveParams | None = None, choice: int = 0,
                    standoff: float = STANDOFF, furniture=None) -> SkillResult | None:
    """Bring the base to the `choice`-th best stand-off (0: the best) for reaching `point` on the receptacle,
    `standoff` out from its edge, with the navigator that ran last (driving when none did); when the drive
    there did not even start (no path on the grid: the stand-off lies in a pocket between furniture), the
    next ones, up to UNREACHED more. Returns a failed SkillResult, or None.

    `furniture`: where `receptacle_id` is looked up, the robot map by default (an oracle skill passes the
    world's spec, whose ids its ground truth names); the floor grids are always the robot map's."""
    robot_map = map_of(world)
    options = stand_offs(robot_map if furniture is None else furniture, receptacle_id, point,
                         standoff_plan(robot_map), floor_plan(world), standoff)
    if len(options) <= choice or (choice and options[choice].reach > MAX_REACH):
        return SkillResult(False, f"no {'further ' if choice else ''}place to stand in front of {receptacle_id}",
                           detail)
    if options[choice].reach > OUT_OF_REACH:
        return SkillResult(False, f"out of reach: {options[choice].reach:.2f} m from the shoulder at the best "
                           f"stand-off in front of {receptacle_id}", detail)
    fail = None
    for best in options[choice:choice + 1 + UNREACHED]:
        if best.reach > OUT_OF_REACH:
            break
        start = robot.base_pose()
        fail = _drive_to_standoff(world, robot, best, detail, drive_params)
        moved = math.hypot(robot.base_pose().x - start.x, robot.base_pose().y - start.y) > 0.02
        if fail is None or moved:
            return fail
        detail.setdefault("standoffs_unreached", []).append(best.side)
    return fail


def _navigator(robot: Robot, drive_params: DriveParams | None):
    """How the base moves from here: the navigator that ran last (`Robot.approach`), else driving."""
    return robot.approach or (lambda w, pose: drive(w, pose, drive_params))


def _drive_to_standoff(world, robot: Robot, best, detail: dict, drive_params: DriveParams | None):
    detail["standoff"] = {"side": best.side, "pose": [round(best.pose.x, 3), round(best.pose.y, 3),
                                                      round(best.pose.yaw, 3)], "reach": round(best.reach, 3)}
    go = _navigator(robot, drive_params)
    # First to a point LEAD metres further out, turning there in open floor to face the target, then straight
    # in: a base turning on the spot at the stand-off would sweep the carried arm over the furniture.
    pose = best.pose
    lead = Pose2D(pose.x - LEAD * math.cos(pose.yaw), pose.y - LEAD * math.sin(pose.yaw), pose.yaw)
    res = go(world, lead) if best.lead_free else None
    if res is not None:
        detail["approach_lead"] = {k: v for k, v in res.detail.items() if k != "path"}
    if res is None or res.success:
        res = go(world, pose)
    detail["approach"] = {k: v for k, v in res.detail.items() if k != "path"}
    if not res.success:
        return SkillResult(False, f"approach failed: {res.reason}", detail)
    return None


TOP_SPACE = 0.35  # metres above a furniture top that objects standing on it may fill
UNFOLD_TURNS = (0.0, 0.7, -0.7, 1.4, -1.4, 2.1, -2.1, math.pi)  # radians the base may turn before unfolding
UNFOLD_MOVES = (0.25, 0.5)  # metres it may drive first when no turn on the spot is clear


def top_spaces(robot_map, near: tuple[float, float], radius: float = 2.0) -> list[tuple[str, list[float], sapien.Pose]]:
    """Planner boxes over the map's furniture tops near `near`, TOP_SPACE high: where objects may stand (a
    robot does not know where they are until it looks)."""
    out = []
    for rec in robot_map.receptacles:
        x0, y0, x1, y1 = rec.footprint
        if math.dist(((x0 + x1) / 2, (y0 + y1) / 2), near) > radius + max(x1 - x0, y1 - y0):
            continue
        out.append((f"top_{rec.id}", [x1 - x0, y1 - y0, TOP_SPACE],
                    sapien.Pose([(x0 + x1) / 2, (y0 + y1) / 2, rec.top_height + TOP_SPACE / 2])))
    return out


def unfold_clear(world, robot: Robot, planner: ArmPlanner, detail: dict,
                 drive_params: DriveParams | None = None) -> None:
    """Unfold the arm (Robot.unfold) where its sweep misses the furniture, the walls and the space over the
    furniture tops: the unfolding arm swings up to a metre out to the left and 0.65 m ahead at head height,
    and a close-view image is taken half a metre from a shelf (unfolding there swept a bottle off it). The
    base turns on the spot first, by the smallest of UNFOLD_TURNS that is clear, or else drives to the
    nearest clear spot of UNFOLD_MOVES (free on the navigation grid); nothing clear: it unfolds as it stands,
    and the detail says what it may touch."""
    if not robot.tucked():
        return
    b = robot.base_pose()
    planner.set_scene(world, (b.x, b.y), objects=False, seen=top_spaces(map_of(world), (b.x, b.y)), radius=2.5)
    path = unfold_path()
    z = float(robot.base_link_pose().p[2])
    plan = floor_plan(world)
    hits: list[str] = []
    for r in (0.0, *UNFOLD_MOVES):
        for k in range(8 if r else 1):
            x, y = b.x + r * math.cos(b.yaw + k * math.pi / 4), b.y + r * math.sin(b.yaw + k * math.pi / 4)
            if r and not plan.is_free(x, y):
                continue
            for turn in UNFOLD_TURNS:
                yaw = b.yaw + turn
                touched = planner.path_touches(path, sapien.Pose([x, y, z], yaw_quat(yaw)))
                if not touched:
                    if r or turn:
                        res = _navigator(robot, drive_params)(world, Pose2D(x, y, wrap_angle(yaw)))
                        detail["unfold_from"] = {"moved_m": r, "turned_rad": turn, "ok": res.success}
                    robot.unfold()
                    return
                hits = hits or touched
    detail["unfold_touches"] = hits
    robot.unfold()


def reach_yaw(robot: Robot, point) -> float:
    b = robot.base_pose()
    return math.atan2(point[1] - b.y, point[0] - b.x)


ROLLED = 0.1  # radians of `hand_hold`'s roll: a hand leaning along its closing direction


def hand_hold(tcp: sapien.Pose, centre) -> dict:
    """How the hand held the object when it closed, for the placer to put it down the same way up: `tilt`
    (radians of the fingers from pointing straight down, signed as `approach.top_down`'s: a side grasp is
    +-pi/2; the fingers always close horizontally), `ahead` (metres from gripper_link to the object's centre,
    horizontally, the way the fingers lean), `yaw_in_hand` (the object's x axis from the closing direction,
    about the vertical), `roll` (radians the closing direction rises from the horizontal: a hand leaning
    along the way it closes, `approach.top_down`'s roll; 0 for all others), and `in_hand` / `in_hand_q`: the
    object's frame (`centre`, a pose: its box centre, its axes; or a point) in gripper_link's frame, where
    the planner carries its box."""
    centre = centre if isinstance(centre, sapien.Pose) else sapien.Pose(np.asarray(centre, dtype=np.float64))
    rel = tcp.inv() * centre
    m = tcp.to_transformation_matrix()
    gx, gy = m[:3, 0], m[:3, 1]
    cy = math.atan2(gy[1], gy[0])
    out = np.array([math.sin(cy), -math.cos(cy), 0.0])
    tilt = math.atan2(float(gx @ out), float(-gx[2]))
    lean = gx[:2] / max(float(np.linalg.norm(gx[:2])), 1e-9)
    c = np.asarray(centre.p, dtype=np.float64)
    ox = centre.to_transformation_matrix()[:3, 0]
    return {"tilt": tilt, "roll": math.asin(max(-1.0, min(1.0, float(gy[2])))),
            "yaw_in_hand": wrap_angle(math.atan2(ox[1], ox[0]) - cy),
            "ahead": float(np.dot(c[:2] - tcp.p[:2], lean)) if abs(tilt) > 0.1 else 0.0,
            "in_hand": [float(v) for v in rel.p], "in_hand_q": [float(v) for v in rel.q]}


def back_to_carry(robot: Robot, planner: ArmPlanner, planning_time: float, use_attach: bool = False) -> bool:
    return move_arm_to(robot, planner, CARRY_ARM, planning_time, use_attach)


def move_arm_to(robot: Robot, planner: ArmPlanner, goal, planning_time: float, use_attach: bool = False,
                rrt: bool = True, speed: float = 0.9, retry: bool = True) -> bool:
    """Straight (at `speed` rad/s) when free, else planned (`rrt`; `retry`: see `ArmPlanner.plan_qpos`);
    False when neither was found (the arm stays)."""
    traj = planner.straight(np.asarray(goal), use_attach=use_attach, speed=speed)
    if traj is None and rrt:
        traj = planner.plan_qpos(np.asarray(goal), use_attach=use_attach, planning_time=planning_time, retry=retry)
    if traj is None:
        return False
    robot.follow(traj)
    return True


def carry_goal(robot: Robot, planner: ArmPlanner) -> np.ndarray:
    """The arm configuration to carry the held object in: CARRY_ARM at the nearest wrist half turn
    (`carry_arm_near`); for an object a leaning or level hand holds (`hand_hold`'s tilt), the hand where
    CARRY_ARM puts it (in front of the head) but leaning as it grasped, so the object stays upright (a box
    held from the side and turned by CARRY_ARM slipped out): pointing left across the body, where Fetch's
    wrist gets to, else less far round."""
    held = robot.cache.get("held_geometry", {})
    if "carry_arm" in held:  # where `to_carry_pose` brought it with the hand pointing down
        return np.asarray(held["carry_arm"], dtype=np.float64)
    carry = carry_arm_near(robot.arm_qpos())
    tilt = float(held.get("tilt", 0.0))
    if abs(tilt) <= 0.1:
        return carry
    at = planner.fk(carry).p
    yaw = robot.base_pose().yaw
    for lean in CARRY_LEANS:  # the way the fingers point, from the base's heading; the first Fetch reaches
        q = planner.ik(top_down(float(at[0]), float(at[1]), float(at[2]),
                                yaw + lean + (math.pi / 2 if tilt > 0 else -math.pi / 2), tilt))
        if q is not None:
            return q
    return carry


def closing_yaw(robot: Robot) -> float:
    """The hand's closing direction (gripper_link y) as a yaw."""
    m = robot.tcp_pose().to_transformation_matrix()
    return math.atan2(m[1, 1], m[0, 1])


HAND_DOWN = 0.7  # cosine: a hand pointing within 45 degrees of straight down


def hand_stays_down(planner: ArmPlanner, path: np.ndarray, samples: int = 12) -> bool:
    """Whether the fingers point down (within 45 degrees) all along `path` (arm configurations)."""
    for k in np.linspace(0, len(path) - 1, min(samples, len(path))).astype(int):
        if -float(planner.fk(path[k]).to_transformation_matrix()[2, 0]) < HAND_DOWN:
            return False
    return True


# Hand positions (ahead of the base centre, to its left, height; metres) tried for carrying an object held by
# a hand pointing down without turning it over: CARRY_ARM's hand is 0.28 m ahead at 1.2 m, and on the grasp's
# elbow branch the arm reaches hand-down poses a little further out.
DOWN_CARRY_SPOTS = ((0.30, 0.0, 1.25), (0.30, 0.0, 1.15), (0.35, 0.0, 1.2), (0.35, 0.15, 1.15),
                    (0.35, -0.15, 1.15), (0.35, 0.0, 1.1), (0.30, 0.15, 1.2))
CARRY_REACH = 0.38  # metres from the base centre the carrying arm may reach (CARRY_ARM's elbow: 0.32)
CARRY_IKS = 3  # arm configurations tried per hand-down spot (the nearest one's way there may turn the hand)
BESIDE_HAND = 0.03  # metres between the hand and the held object's centre, horizontally: held beside it


def down_carry_spots(lifted: float) -> list[tuple[float, float, float]]:
    """DOWN_CARRY_SPOTS for a hand lifted to `lifted` metres: a spot lower than the lift would carry the
    object into its support's edge, so it is raised to the lift's height (an object taken off a 1.03 m shelf
    is carried higher, hand down, rather than turned over in the carry pose: a kettle held by its knob
    slipped out there); repeats dropped."""
    out: list[tuple[float, float, float]] = []
    for fwd, left, z in DOWN_CARRY_SPOTS:
        spot = (fwd, left, round(max(z, lifted), 3))
        if spot not in out:
            out.append(spot)
    return out


def beside_hand(held: dict) -> float:
    """How far beside a pointing-down hand the held object's centre hung when the fingers closed (a vessel
    held by its rim: about its radius), horizontally; 0 when unknown (`held`: the held geometry)."""
    p = held.get("in_hand")
    return math.hypot(p[1], p[2]) if p is not None else 0.0


def to_carry_pose(robot: Robot, planner: ArmPlanner, planning_time: float) -> str:
    """Bring the held object to the carry pose (`carry_goal`), slowly: a straight joint-space move where it
    is free, else a planned one, else unchecked. Returns how it went (for the detail).

    An object held by a hand pointing down is first carried with the hand pointing down all the way, to one of
    DOWN_CARRY_SPOTS, when a straight joint-space move there is free and keeps the hand down: CARRY_ARM is
    often on the other elbow and wrist branch than the grasp, and the move there turns the hand upside down
    on the way; a tall object pivots between the fingers (a candle held 37 degrees off upright was put down
    and toppled)."""
    held = robot.cache.get("held_geometry", {})
    if abs(float(held.get("tilt", 0.0))) <= 0.1 and "carry_arm" not in held:
        b = robot.base_pose()
        c, s = math.cos(b.yaw), math.sin(b.yaw)
        closing = closing_yaw(robot)
        roll = float(held.get("roll", 0.0))  # kept: turning a rolled hand down would tip the object over
        lifted = float(robot.tcp_pose().p[2])
        closings = [closing]
        beside = held.get("in_hand")
        if beside_hand(held) > BESIDE_HAND:
            # held beside the hand (a bowl by its rim): the hand may turn about the vertical, the object
            # level, and it is best carried out in front, clear of the body
            def ahead(cy: float) -> float:
                p = (top_down(0.0, 0.0, 0.0, cy) * sapien.Pose(beside)).p
                return float(p[0] * c + p[1] * s)

            closings = sorted((closing + k * math.pi / 2 for k in range(4)), key=lambda cy: -ahead(cy))
        elif abs(roll) > ROLLED:  # leaning as it closed, the hand may lean any way round: the object stays upright
            closings = [closing + k * math.pi / 2 for k in (0, 1, -1, 2)]
        for fwd, left, z in down_carry_spots(lifted):
            for cy in closings:
                pose = top_down(b.x + fwd * c - left * s, b.y + fwd * s + left * c, z, cy, roll=roll)
                for q in [q for q in planner.iks(pose) if planner.reach(q) <= CARRY_REACH][:CARRY_IKS]:
                    path = planner.straight(q, use_attach=True, speed=CARRY_SPEED)
                    if path is not None and hand_stays_down(planner, path):
                        robot.follow(path, settle=10)
                        held["carry_arm"] = [float(v) for v in path[-1]]
                        return "hand down"
    carry = carry_goal(robot, planner)
    how = "leaning" if np.abs(carry - carry_arm_near(robot.arm_qpos())).max() > 1e-6 else "carry pose"
    if not move_arm_to(robot, planner, carry, planning_time, use_attach=True, speed=CARRY_SPEED):
        robot.move_arm(carry, speed=0.6)
        how += ", unchecked"
    return how


def pull_clear(robot: Robot, lift: float) -> float:
    """After a lift of `lift` metres: the base backs straight away BACK_AFTER_SHORT_LIFT, slowly, where the
    lift was shorter than LIFT, so the object hangs off its support's front edge, not just above its top,
    before the arm folds in (the carry spots lie less far ahead than the grasp). Returns metres backed."""
    return 0.0 if lift >= LIFT else back_straight(robot, BACK_AFTER_SHORT_LIFT, BACK_SPEED)


def attempt_grasps(robot: Robot, planner: ArmPlanner, cands, detail: dict, hold, planning_time: float,
                   squeeze: float = GRIPPER_CLOSED, carry: Callable = to_carry_pose, guard=None):
    """Try the candidates in order: plan to a pre-grasp above, descend straight, close, lift straight up (at
    the edge of the reach: up and back), check the hold, carry. A SkillResult once the fingers closed on
    something and it held through the carry; None (and `detail["reason"]`) when no candidate got that far or
    the hold failed (then the gripper is open again). `squeeze`: the closing command (a vessel's wall is
    pinched harder than the default, which flicks nothing thin out); `carry`: how the held object is brought to
    where it is carried (`to_carry_pose`'s signature); `guard`: a box (name, size, pose) around the object that
    the path to a pre-grasp must miss (a hand coming in level from the side swept a book off a sofa on its
    way), left out for the straight move in."""
    if not cands:
        detail["reason"] = f"object too wide for the gripper ({detail['width']:.3f} m)"
        return None
    robot.set_gripper(GRIPPER_OPEN, steps=3)
    planner.unstick(np.asarray(CARRY_ARM))
    for k, cand in enumerate(cands[:MAX_CANDIDATES]):
        detail["tried"] = k + 1
        pre = sapien.Pose(cand.pose.p - PRE_GRASP * np.asarray(cand.approach), cand.pose.q)
        if guard is not None:
            planner.add_box(*guard)
        traj = planner.plan_pose(pre, planning_time=planning_time, ik_more=IK_MORE_STARTS)
        if traj is None and cand.pre_q is not None:
            why = planner.last_status
            traj = planner.plan_qpos(np.asarray(cand.pre_q), planning_time=planning_time)
            planner.last_status = f"{why}; to the configuration found before: {planner.last_status}"
        if guard is not None:
            planner.remove_box(guard[0])
        if traj is None:
            detail["reason"] = f"no collision-free path to a pre-grasp ({planner.last_status})"
            detail.setdefault("failed_pre", []).append(planner.last_status[:120])
            continue
        robot.follow(traj, settle=15, tol=0.01)
        detail["pre_error_m"] = round(float(np.linalg.norm(robot.tcp_pose().p - pre.p)), 4)
        down = planner.plan_pose(cand.pose, rrt=False)
        if down is None:
            detail["reason"] = f"no straight move into the grasp ({planner.last_status})"
            continue
        robot.follow(down, settle=10, tol=0.01)
        robot.set_gripper(squeeze, steps=15)
        hold.closed(robot)
        detail["candidate"] = k
        detail["tcp_error_m"] = round(float(np.linalg.norm(robot.tcp_pose().p - cand.pose.p)), 4)
        # Straight up; at the edge of the reach, up and back towards the base; then less high.
        here = robot.tcp_pose()
        back = -np.array([math.cos(reach_yaw(robot, here.p)), math.sin(reach_yaw(robot, here.p)), 0.0])
        up = None
        for dz, db in ((LIFT, 0.0), (LIFT, 0.08), (0.06, 0.1), (0.05, 0.0)):
            lift = sapien.Pose(here.p + np.array([0.0, 0.0, dz]) + db * back, here.q)
            up = planner.plan_pose(lift, rrt=False)
            detail["lift_plan"] = planner.last_status
            if up is not None:
                robot.follow(up, settle=10)
                detail["lift_m"] = dz
                break
        if up is None:  # carried off from here, the object would be dragged across its support
            slid = hold.slide_off(robot)  # unless that is how it is carried off (a book pinched by its edge)
            if not slid:
                detail["reason"] = f"no straight lift after closing ({planner.last_status})"
                robot.set_gripper(GRIPPER_OPEN, steps=10)
                return None
            detail["slid_off_m"], dz = round(slid, 3), LIFT
        held, info = hold.check(robot)
        detail.update(info)
        if not held:
            detail["reason"] = "object not held after closing and lifting"
            robot.set_gripper(GRIPPER_OPEN, steps=10)
            return None
        hold.attach(robot)
        size, offset = hold.carry_box(robot)
        planner.attach_box(size, offset, checked=hold.swings)
        backed = pull_clear(robot, dz)
        if backed:
            detail["backed_m"] = round(backed, 3)
        detail["carry"] = carry(robot, planner, planning_time)
        still = hold.still(robot)
        detail["held_after_carry"] = still
        if not still:
            detail["reason"] = "object slipped on the way to the carry pose"
            robot.release()
            return None
        return SkillResult(True, "", detail)
    return None


