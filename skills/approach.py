"""Where the base stands to reach into a piece of furniture, and what the gripper does there.

Who approaches: the navigator brings the base to the pose the selected image was taken from (a waypoint
in the room); the grasper and the placer then compute a stand-off in front of the furniture that holds
their target (this module) and drive there with the navigator that ran last (`Robot.approach`: driving for
`planar`, a teleport for `teleport`). The stand-off is computed here, in one place, because grasp and
place reach into furniture the same way.

Stand-off: for each side of the receptacle's footprint, a point `STANDOFF` out from that edge, facing it,
level with the target; kept only if the base fits there (a floor plan grown by a slightly smaller radius
than the navigation grid's, since the last metre is driven straight in); the one that puts the shoulder
nearest the target wins.

Grasp frames: Fetch's `gripper_link` has x along the fingers (approach) and y along the closing direction;
its origin is the middle of the finger pads, whose tips reach 0.031 m further and whose palm starts 0.030 m
behind it. A top-down grasp points x down and y across the object's narrowest horizontal extent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import sapien

from plugins.roles.mapping import FloorGrid
from plugins.rotations import matrix_to_quat, wrap_angle
from plugins.types import Pose2D
from worlds.fetch import (
    FINGER_TIP,
    FULLY_OPEN,
    MAX_OPENING,
    PALM,
    SHOULDER_FORWARD,
    STANDOFF,
    STANDOFF_RADIUS,
    TIP_CLEAR,
)
from worlds.shapes import local_extents

ELONGATED = 1.5  # a footprint this many times longer than wide is grasped across its short side first
TILTS = (0.45, 0.9)  # radians from the vertical, tried after the straight top-down grasps
# radians the fingers lean forward when they close along the reach (`top_down`'s roll), after the straight
# grasps: a hand pointing down reaches no further than 0.7 m at a 0.98 m counter (a toy duck lying along
# the reach at its back: no IK for 5 of 5), and only this lean keeps a narrow side between the fingers there.
# Not past 45 degrees: the carry keeps a hand within that of pointing down (grasping.hand_stays_down).
ROLLS = (0.45, 0.7)
# metres an object must stand higher than the rise of a rolled hand's closing line across it: lower, the far
# finger closes over its top (a 4 cm sponge), and the near one, lower by the rise, meets the support
ROLL_HEADROOM = 0.03
SIDE_Z = 0.05  # metres from the support up to gripper_link for a level (side) grasp
SIDE_MIN_HEIGHT = 0.08  # objects lower than this are grasped from above only
SIDE_ANGLE = 1.7  # radians off the direction from the shoulder: past a right angle (from beside)


@dataclass(frozen=True)
class StandOff:
    pose: Pose2D
    side: str
    reach: float  # horizontal distance from the shoulder to the target point
    lead_free: bool = True  # the lead point LEAD further out is free on the navigation grid


OUT_OF_REACH = 1.1  # metres, shoulder to target: not even a leaning grasp gets there
PLACE_REACH = 0.75  # metres, shoulder to a put-down point moved in from out of reach (grasps reach 0.6-0.8)
INSIDE = 0.1  # metres a moved put-down point keeps inside the furniture's footprint
LEAD = 0.35  # metres: the base turns to face the target this far out from the stand-off, then drives in
SLIDES = (0.0, -0.15, 0.15, -0.3, 0.3)  # metres along a side from level with the target that a stand-off tries
# metres past a side's end a stand-off goes where no spot along any side is free, facing the target across the
# corner: a washing machine in a nook (a wall on one side, its twin 0.32 m off on the other, a third 0.42 m
# before it) had no stand-off at all (5 of 5 put-downs failed), though the base fits beside its front's end
PAST_END = 0.15


def stand_offs(furniture, receptacle_id: str, point: tuple[float, float], plan: FloorGrid,
               lead_plan: FloorGrid | None = None, standoff: float = STANDOFF) -> list[StandOff]:
    """Feasible stand-offs for reaching `point` on `receptacle_id` of `furniture` (the robot map, or a spec
    for the oracle skills: anything whose `receptacle(id)` has a `footprint`), nearest reach first,
    `standoff` out from the edge. With `lead_plan` (the navigation grid), the lead point LEAD further out must
    be free there too: the base turns on the spot at the lead point, with the arm in its carry pose. Where no
    spot along any side is free, the spots PAST_END beyond the sides' ends."""
    footprint = furniture.receptacle(receptacle_id).footprint
    out = _side_stand_offs(footprint, point, plan, lead_plan, standoff, past_end=False)
    if not out:
        out = _side_stand_offs(footprint, point, plan, lead_plan, standoff, past_end=True)
    # within reach first (a bowl in a dining table's middle: the free lead point at its end was 1.49 m from it,
    # the side's stand-off 0.60 m with a wall behind it), a free lead point first (turning there is safe), then
    # the nearest reach
    return sorted(out, key=lambda s: (s.reach > OUT_OF_REACH, not s.lead_free, s.reach))


def _side_stand_offs(footprint, point, plan: FloorGrid, lead_plan: FloorGrid | None, standoff: float,
                     past_end: bool) -> list[StandOff]:
    """Per side of `footprint`, the free spots `standoff` out from it, up to its first with a free lead point:
    level with `point`, then slid along the edge (a neighbour may block the straight spot); with `past_end`,
    beyond either end of the edge instead."""
    x0, y0, x1, y1 = footprint
    px, py = point
    out = []
    sides = (("south", (0.0, -1.0)), ("north", (0.0, 1.0)), ("west", (-1.0, 0.0)), ("east", (1.0, 0.0)))
    for name, (nx, ny) in sides:
        lo, hi, level_with = (x0, x1, px) if nx == 0.0 else (y0, y1, py)
        along = ([lo - PAST_END, hi + PAST_END] if past_end
                 else [float(np.clip(level_with + shift, lo + 0.05, hi - 0.05)) for shift in SLIDES])
        for t in along:
            if nx == 0.0:
                sx, sy = t, (y0 if ny < 0 else y1) + ny * standoff
            else:
                sx, sy = (x0 if nx < 0 else x1) + nx * standoff, t
            if not plan.is_free(sx, sy):
                continue
            # face the target (not only the edge), so the arm reaches straight ahead
            yaw = math.atan2(py - sy, px - sx)
            lead_free = lead_plan is None or lead_plan.is_free(sx - LEAD * math.cos(yaw), sy - LEAD * math.sin(yaw))
            shoulder = shoulder_xy_at(Pose2D(sx, sy, yaw))
            out.append(StandOff(Pose2D(sx, sy, yaw), name, math.dist(shoulder, point), lead_free))
            if lead_free:
                break
    return out


def shoulder_xy(robot) -> tuple[float, float]:
    """Where the arm's shoulder is over the floor (for reach distances)."""
    return shoulder_xy_at(robot.base_pose())


def shoulder_xy_at(base: Pose2D) -> tuple[float, float]:
    """The shoulder's floor position for the base at `base` (SHOULDER_FORWARD ahead of its centre)."""
    return (base.x + SHOULDER_FORWARD * math.cos(base.yaw), base.y + SHOULDER_FORWARD * math.sin(base.yaw))


def standoff_plan(robot_map) -> FloorGrid:
    """Where the base fits at a stand-off (a smaller radius than the navigation grid's: driven straight in)."""
    return robot_map.floor_plan(STANDOFF_RADIUS)


def top_down(x: float, y: float, z: float, closing_yaw: float, tilt: float = 0.0, roll: float = 0.0) -> sapien.Pose:
    """gripper_link pose pointing down at (x, y, z), fingers closing along `closing_yaw`; `tilt` leans the
    fingers away from the vertical, towards the horizontal direction at closing_yaw - pi/2 (for a natural
    grasp that is away from the robot: reaching further over a deep surface); `roll` (instead) leans them
    towards closing_yaw itself, the closing direction rising as much from the horizontal: the lean of a hand
    whose fingers close along the reach (`top_down_candidates`)."""
    down, up = np.array([0.0, 0.0, -1.0]), np.array([0.0, 0.0, 1.0])
    along = np.array([math.cos(closing_yaw), math.sin(closing_yaw), 0.0])
    out = np.array([math.sin(closing_yaw), -math.cos(closing_yaw), 0.0])
    gx = down * math.cos(tilt) + out * math.sin(tilt)
    gy = along
    if roll:
        gx, gy = down * math.cos(roll) + along * math.sin(roll), along * math.cos(roll) + up * math.sin(roll)
    gz = np.cross(gx, gy)
    return sapien.Pose([x, y, z], matrix_to_quat(np.stack([gx, gy, gz], axis=1)))


@dataclass(frozen=True)
class GraspCandidate:
    pose: sapien.Pose
    width: float
    closing_yaw: float
    approach: tuple[float, float, float] = (0.0, 0.0, -1.0)  # the hand's last straight move: down, or level
    # an arm configuration already found for the pre-grasp: near the edge of the reach IK from random starts
    # finds a pose one time and not the next (edge pinches whose pre-grasp a reach check had just solved failed)
    pre_q: tuple[float, ...] | None = None


def level(x: float, y: float, z: float, approach_yaw: float, up: bool = True) -> sapien.Pose:
    """gripper_link pose at (x, y, z) with the fingers pointing level along `approach_yaw` and closing
    horizontally across it; `up`: the gripper's z axis up (False: the hand rolled half a turn)."""
    gx = np.array([math.cos(approach_yaw), math.sin(approach_yaw), 0.0])
    gz = np.array([0.0, 0.0, 1.0 if up else -1.0])
    gy = np.cross(gz, gx)
    return sapien.Pose([x, y, z], matrix_to_quat(np.stack([gx, gy, gz], axis=1)))


def side_candidates(x: float, y: float, top: float, bottom: float, yaw: float, extents: tuple[float, float],
                    shoulder: tuple[float, float], max_width: float = MAX_OPENING) -> list[GraspCandidate]:
    """Level grasps from the side of an upright object (footprint centred at (x, y), `extents[0]` along the
    horizontal axis at `yaw`, `extents[1]` across it), for what a hand pointing down cannot reach: tops above
    the shoulder, the far edge of a table. The fingers come in along one of the footprint's axes within
    SIDE_ANGLE of the direction from the shoulder, close across it at mid-height (no lower than SIDE_Z above
    the support: the housing behind the fingers reaches 0.04 m below them), the palm just short of the near
    face. None for objects lower than SIDE_MIN_HEIGHT. Most direct first."""
    if top - bottom < SIDE_MIN_HEIGHT:
        return []
    z = max(bottom + SIDE_Z, min((top + bottom) / 2, top - 0.03))
    reach = math.atan2(y - shoulder[1], x - shoulder[0])
    out = []
    for k in range(4):
        a = yaw + k * math.pi / 2
        off = abs(wrap_angle(a - reach))
        depth, width = extents[k % 2], extents[(k + 1) % 2]
        if off > SIDE_ANGLE or width > max_width:
            continue
        back = depth / 2 - min(depth / 2, PALM + 0.005)  # origin this far short of the centre
        px, py = x - back * math.cos(a), y - back * math.sin(a)
        for up, extra in ((True, 0.0), (False, 0.3)):
            pose = level(px, py, z, a, up)
            closing = math.atan2(*(pose.to_transformation_matrix()[1::-1, 1]))
            out.append((off + extra, GraspCandidate(pose, width, closing, (math.cos(a), math.sin(a), 0.0))))
    out.sort(key=lambda t: t[0])
    return [c for _, c in out]


def hand_is_level(pose: sapien.Pose) -> bool:
    """Whether gripper_link at `pose` points sideways (a side grasp) rather than down."""
    return abs(float(pose.to_transformation_matrix()[2, 0])) < 0.5


def grasp_candidates(actor, reach_yaw: float, surface_top: float,
                     max_width: float = MAX_OPENING) -> tuple[list[GraspCandidate], float]:
    """Top-down grasps of `actor` where it stands now (its true pose: the oracle graspers), most natural for
    an arm reaching along `reach_yaw` first; and the object's narrowest horizontal width (to explain an empty
    list: too wide to grasp)."""
    lo, hi = local_extents(actor)
    pose = actor.pose.sp
    rot = pose.to_transformation_matrix()[:3, :3]
    yaw = math.atan2(rot[1, 0], rot[0, 0])
    centre = rot @ ((lo + hi) / 2) + pose.p
    top = float(pose.p[2] + hi[2])
    bottom = max(float(pose.p[2] + lo[2]), surface_top)
    widths = (float(hi[0] - lo[0]), float(hi[1] - lo[1]))
    return top_down_candidates(float(centre[0]), float(centre[1]), grasp_height(top, bottom), yaw, widths,
                               reach_yaw, max_width, span=(bottom, top)), min(widths)


def grasp_height(top: float, bottom: float, tip_clear: float = TIP_CLEAR) -> float:
    """gripper_link height for a top-down grasp of an object from `bottom` to `top`: the palm at its top,
    the finger tips `tip_clear` over the surface below."""
    return max(bottom + FINGER_TIP + tip_clear, top - PALM)


def top_down_candidates(x: float, y: float, z: float, yaw: float, widths: tuple[float, float], reach_yaw: float,
                        max_width: float = MAX_OPENING, rolls: tuple[float, ...] = ROLLS,
                        span: tuple[float, float] | None = None) -> list[GraspCandidate]:
    """Top-down grasps at (x, y, z) of an object whose extent along the horizontal axis at `yaw` is
    `widths[0]` and across it `widths[1]`: fingers closing along an axis the gripper spans, most natural
    first for an arm reaching along `reach_yaw` (closing across the reach), then leaning variants (for
    fingers closing along the reach, `rolls`: leaning forward about the other axis, the wrist turned, for
    an object whose `span` (bottom, top) is tall enough; raised so that the lower finger's tip clears the
    bottom); across the long side of an elongated footprint after the natural ones across its short side (a
    kettle's knob, 2 x 8 cm, held at its small ends slipped out)."""
    out = []
    for axis, width in enumerate(widths):
        if width > max_width:
            continue
        base_yaw = yaw + axis * math.pi / 2
        lengthwise = math.pi if width > ELONGATED * widths[1 - axis] else 0.0
        for flip in (0.0, math.pi):
            cy = base_yaw + flip
            # natural: closing axis across the reach direction, fingers' y to the robot's left
            badness = abs(wrap_angle(cy - reach_yaw - math.pi / 2))
            out.append((lengthwise + badness, GraspCandidate(top_down(x, y, z, cy), width, cy)))
            if badness < math.pi / 4:  # leaning grasps reach further; only where the wrist is natural
                for k, tilt in enumerate(TILTS):
                    out.append((lengthwise + badness + 1.0 + k, GraspCandidate(top_down(x, y, z, cy, tilt), width, cy)))
            elif span is not None and math.cos(cy - reach_yaw) > math.cos(math.pi / 4):  # along the reach, away
                bottom, top = span
                for k, roll in enumerate(rolls):
                    if top - bottom < width * math.sin(roll) + ROLL_HEADROOM:
                        continue
                    zr = max(z, bottom + FINGER_TIP * math.cos(roll) + FULLY_OPEN / 2 * math.sin(roll) + TIP_CLEAR)
                    out.append((lengthwise + badness + 0.5 + k, GraspCandidate(top_down(x, y, zr, cy, roll=roll), width,
                                                                              cy)))
    out.sort(key=lambda t: t[0])
    return [c for _, c in out]


def reachable_on_top(furniture, receptacle_id: str, point: tuple[float, float], plan: FloorGrid,
                     lead_plan: FloorGrid | None = None, standoff: float = STANDOFF,
                     reach: float = PLACE_REACH) -> tuple[float, float]:
    """Where to aim a put-down on `receptacle_id`: `point` (what the user pointed at) where some stand-off
    reaches it, else the point `reach` from the shoulder at the best stand-off on the line towards `point`,
    kept INSIDE the footprint. Why: any spot of the receptacle's top serves the task, and the point a person
    picks in an image may lie where no arm gets (the far half of a bed standing in a corner, seen from the
    door; the middle of a long table whose near sides are blocked). A grasp has no such freedom: the object
    is where it is."""
    options = stand_offs(furniture, receptacle_id, point, plan, lead_plan, standoff)
    if not options or options[0].reach <= OUT_OF_REACH:
        return point
    best = options[0]
    sx, sy = shoulder_xy_at(best.pose)
    t = reach / max(best.reach, 1e-9)
    x0, y0, x1, y1 = furniture.receptacle(receptacle_id).footprint
    x, y = sx + (point[0] - sx) * t, sy + (point[1] - sy) * t
    return (float(np.clip(x, x0 + INSIDE, x1 - INSIDE)), float(np.clip(y, y0 + INSIDE, y1 - INSIDE)))


def furniture_under(furniture, point, margin: float = 0.05) -> str | None:
    """The surface of the map (`furniture.receptacles`: footprint and top height) whose footprint holds
    `point` and whose top is the highest at or below it; else the one with a top nearest below it within
    0.3 m horizontally. None when no furniture is there."""
    px, py, pz = (float(v) for v in point[:3])
    best, best_key = None, None
    for rec in furniture.receptacles:
        if rec.top_height > pz + margin:
            continue
        x0, y0, x1, y1 = rec.footprint
        gap = math.hypot(max(x0 - px, 0.0, px - x1), max(y0 - py, 0.0, py - y1))
        if gap > 0.3:
            continue
        key = (gap > margin, gap, -rec.top_height)
        if best_key is None or key < best_key:
            best, best_key = rec.id, key
    return best


def surface_over(furniture, point, margin: float = 0.05):
    """The map surface whose footprint holds `point` (within `margin`) and whose top is above it, the lowest
    such: the furniture a seen point lies inside of (a shelf's inner board seen through its open front,
    where the map's surfaces are the tops reached from above). None when there is none."""
    px, py, pz = (float(v) for v in point[:3])
    over = [rec for rec in furniture.receptacles if rec.top_height > pz + margin
            and rec.footprint[0] - margin <= px <= rec.footprint[2] + margin
            and rec.footprint[1] - margin <= py <= rec.footprint[3] + margin]
    return min(over, key=lambda rec: rec.top_height, default=None)

