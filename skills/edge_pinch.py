"""A flat object too wide for the fingers (a book lying on a table): slid out over its support's edge, pinched
across its thickness, carried hanging from the hand, put down with the held edge over the receptacle's edge.

Why: Fetch's fingers open 10 cm; a book is 13-20 cm across its narrowest side but 3-4 cm thick, and its
thickness is only within the fingers' reach where nothing is under it: past the edge of what it lies on. So
the closed fingers press on its top and drag it towards the robot until its near part overhangs the edge
(its centre stays well on the top), and the hand, level and turned so that the fingers close vertically,
comes in from the robot's side and pinches the overhang. It is carried hanging from the hand pointing down
(held level, its weight levers on the pinch). For the put-down the lower finger is again under it: the hand
turns it level above the receptacle, lowers it with the held part over the receptacle's edge, lets go, and
withdraws level.

All geometry here is from what the robot sees (the object's cloud) and the map (the furniture's footprint and
its parts). The motions are in skills/perception_grasping.py (`drag`, `EdgeHold`) and
skills/perception_placing.py (`_edge_put_down`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import sapien

from plugins.rotations import matrix_to_quat, wrap_angle
from skills.approach import GraspCandidate, top_down
from worlds.fetch import FINGER_TIP

PRESS = 0.01  # metres the closed finger tips are aimed below the object's top while they drag it
OVERHANG = 0.06  # metres of the object slid out past the edge, at most
COM_MARGIN = 0.035  # metres its centre stays inside the edge
PINCH_DEPTH = 0.025  # metres of the object between the finger pads, in from its near edge, at least
PINCH_DEEP = 0.045  # ... and at most: as much of the overhang as there is (a book pinched 2.5 cm deep pivoted
# between the fingers and slid out when the hand turned it back from hanging to level)
EDGE_CLEAR = 0.012  # metres between the lower finger's tip and the support's edge
DRAGS = 3  # drags at most: where the arm got only part of the way, or the object lagged behind the fingers,
# the rest of the way once more
DRAGGED_ASIDE = 0.3  # metres beyond the drag's length a dragged object is looked for, if it looks alike
DRAG_PART = 0.06  # metres a drag that does not get all the way gets at least (else it is not made)
DRAG_MIN = 0.015  # metres: a drag this short is not worth it
DRAG_STEP = 0.03  # metres between the arm configurations the drag goes through
DRAG_SPEED = 0.3  # rad/s of the joint that moves most while dragging
CHAIN_JUMP = 0.3  # radians a joint may turn between two of them (more: another branch of the arm)
CHAIN_HALVINGS = 2  # times a step is halved where the next configuration is further than that
BACK_STEPS = (0.0, 0.1, 0.1, 0.1)  # metres the base backs off, in turn, until the arm reaches a pinch
# ... on a top above LOW_TOP (where no pinch with the torso down follows): a level hand at 1.05 m (a book dragged
# to a 1.03 m shelf's edge) has IK solutions from random starts only 0.65 m or more from the shoulder (none in
# 300 at 0.6 m, 11 % of them at 0.65 m, over half at 0.7-0.8 m), and its pre-grasp is 10 cm nearer
HIGH_BACK_STEPS = (*BACK_STEPS, 0.1, 0.1)
SLIDE_ABOVE = 0.06  # metres above the press point the hand comes down from and goes back up to
# (metres up, metres on along the drag) the hand is lifted by after a drag, the first that is reachable
DRAG_LIFTS = ((SLIDE_ABOVE, 0.0), (0.03, 0.0), (SLIDE_ABOVE, 0.03), (0.03, 0.03))
SHOULDER_RAISE = 0.12  # radians the shoulder is raised by where no straight lift is found
APPROACH_TURNS = (0.0, 0.35, -0.35, 0.7, -0.7)  # radians from square to the edge that the hand may come in at
EDGE_BAND = 0.012  # metres in from the object's near edge whose points say where that edge runs
LEVEL_RISES = (0.15, 0.1, 0.06)  # metres above the release pose the hand is brought level at (the highest found)
LEVEL_CLEAR = 0.03  # metres the hanging object's bottom stays over the top where the hand turns it level
PUT_OVER = 0.05  # metres of the held object's near edge left past the receptacle's edge when it is put down
PUT_OVER_MORE = 0.075  # ... or this much, where nothing is free with less
PUT_ALONG = (0.0, 0.05, -0.05, 0.1, -0.1, 0.15, -0.15, 0.2, -0.2, 0.3, -0.3)  # metres along the edge from in
# front of the shoulder
ON_TOP = 0.02  # metres inside the furniture's footprint the put-down object's sides stay
WITHDRAW = 0.03  # metres past the object's edge the finger tips withdraw to before the hand rises
LOW_TOP = 0.55  # metres: an object lying lower whose edge the level hand does not reach is pinched with ...
TORSO_LOW = 0.1  # ... the torso this high (robot.TORSO_UP: 0.37)
CLEAR_STEP = 0.03  # metres the base drives ahead at a time where it stands touching the scene behind it
CLEAR_MOST = 0.15  # ... at most
CARRY_BACK = 0.25  # metres the base backs off where no way to the hanging carry was found, before trying again
SLIDE_CLEAR = 0.03  # metres past its support's edge a pinched object is slid off where it was not lifted
PUT_CLEAR = 0.02  # metres around the put-down footprint where nothing may stand on the surface
PUT_CLEAR_TIGHT = 0.005  # ... where no stretch is that free (the hand lowers it until it feels the top)
HANG_DROP = 0.01  # metres the hanging object's lowest point is over the surface at the hanging release pose
HANG_TILT = 0.7  # radians the hanging carry's hand may turn about the pinch so the object hangs in line under it
HANG_LEAN = 0.35  # radians the hand leans there, so that the object let go falls the chosen way (a 23 cm book
# standing on a 3.5 cm edge tips past 9 degrees)


def facing_edge(footprint, toward) -> tuple[np.ndarray, float]:
    """The side of a furniture's footprint (x0, y0, x1, y1; the map's) that faces the point `toward` (the
    robot): its outward normal (a horizontal unit vector) and the edge's offset along it."""
    x0, y0, x1, y1 = footprint
    sides = ((np.array([-1.0, 0.0]), -x0), (np.array([1.0, 0.0]), x1),
             (np.array([0.0, -1.0]), -y0), (np.array([0.0, 1.0]), y1))
    t = np.asarray(toward[:2], dtype=np.float64)
    n, e = max(sides, key=lambda s: float(s[0] @ t) - s[1])
    return n, float(e)


WALL_PROBE = 0.08  # metres in from an edge where a part of the furniture rising over its top walls it off


def open_edges(robot_map, rec_id: str, top: float, near_xy, reach: float = 0.15) -> list[tuple[np.ndarray, float]]:
    """The sides of the furniture's footprint (as `facing_edge`'s) with nothing of it rising over its top
    inside them across from `near_xy` (`reach` either way along the side; the map's boxes of it: a sofa's
    back and arms, a bed's headboard wall a side off), the one nearest `near_xy` first: an object dragged to
    a walled side has nowhere to overhang."""
    from skills.motion import map_boxes

    x0, y0, x1, y1 = robot_map.receptacle(rec_id).footprint
    risers = []
    for name, size, pose in map_boxes(robot_map):
        if name.startswith(f"{rec_id}_"):
            half = np.abs(pose.to_transformation_matrix()[:3, :3]) @ (np.asarray(size) / 2)
            if float(pose.p[2] + half[2]) > top + 0.01:
                risers.append((pose.p[:2] - half[:2], pose.p[:2] + half[:2]))
    p = np.asarray(near_xy[:2], dtype=np.float64)
    out = []
    for n, e in ((np.array([-1.0, 0.0]), -x0), (np.array([1.0, 0.0]), x1),
                 (np.array([0.0, -1.0]), -y0), (np.array([0.0, 1.0]), y1)):
        axis = int(np.argmax(np.abs(n)))
        lo, hi = p - reach, p + reach  # the strip WALL_PROBE deep inside this edge, across from the object
        lo[axis], hi[axis] = (e - WALL_PROBE, e) if n[axis] > 0 else (-e, -e + WALL_PROBE)
        if not any(bool(np.all(a < hi) and np.all(b > lo)) for a, b in risers):
            out.append((n, float(e)))
    return sorted(out, key=lambda s: s[1] - float(s[0] @ p))


@dataclass(frozen=True)
class Slide:
    press: np.ndarray  # where the finger tips press on the object's top (xyz)
    direction: np.ndarray  # horizontal unit vector: the way it is dragged (out over the edge)
    distance: float  # metres it is dragged
    overhang: float  # metres of it past the edge afterwards


def extent_along(cloud: np.ndarray, d: np.ndarray) -> tuple[float, float]:
    along = cloud[:, :2] @ d
    return float(along.min()), float(along.max())


def plan_slide(cloud: np.ndarray, top: float, direction: np.ndarray, edge: float) -> Slide | str:
    """How far to drag the object seen as `cloud` along `direction` for its near part to overhang the edge at
    `edge` (offset along `direction`) as far as a pinch needs; a reason (str) when it is too short that way
    for its centre to stay on the top."""
    far, near = extent_along(cloud, direction)
    most = (near - far) / 2 - COM_MARGIN
    need = PINCH_DEPTH + EDGE_CLEAR
    if most < need:
        return (f"too short across the edge to overhang it ({near - far:.3f} m): its centre would not stay on "
                "the top")
    over = min(OVERHANG, most)
    across = np.array([-direction[1], direction[0]])
    a = cloud[:, :2] @ across
    centre = direction * (near + far) / 2 + across * (float(a.min()) + float(a.max())) / 2
    return Slide(np.array([centre[0], centre[1], top - PRESS]), direction, max(0.0, over - (near - edge)), over)


SWEEP_CLEAR = 0.02  # metres beside the dragged object's path where another object is in its way


def in_the_way(cloud: np.ndarray, slide: Slide, others: list[np.ndarray]) -> int:
    """How many of the `others` (seen objects' clouds) stand where the object seen as `cloud` would be pushed
    into on its way out: the drag would shove them off the edge too."""
    d = slide.direction
    across = np.array([-d[1], d[0]])
    far, near = extent_along(cloud, d)
    a = cloud[:, :2] @ across
    lo, hi = float(a.min()) - SWEEP_CLEAR, float(a.max()) + SWEEP_CLEAR
    count = 0
    for pts in others:
        u, v = pts[:, :2] @ d, pts[:, :2] @ across
        if np.any((u > near) & (u < near + slide.distance + SWEEP_CLEAR) & (v > lo) & (v < hi)):
            count += 1
    return count


def level_pinch(x: float, y: float, z: float, approach_yaw: float, up: bool = True) -> sapien.Pose:
    """gripper_link at (x, y, z) pointing level along `approach_yaw`, the fingers closing vertically (`up`:
    gripper y up; False: the hand turned half a turn)."""
    gx = np.array([math.cos(approach_yaw), math.sin(approach_yaw), 0.0])
    gy = np.array([0.0, 0.0, 1.0 if up else -1.0])
    return sapien.Pose([x, y, z], matrix_to_quat(np.stack([gx, gy, np.cross(gx, gy)], axis=1)))


def pinch_candidates(cloud: np.ndarray, top: float, bottom: float, direction: np.ndarray,
                     edge: float) -> list[GraspCandidate]:
    """Level pinches of the overhanging part of an object seen as `cloud` (its near edge along `direction`,
    past the support's edge at `edge`): the finger tips as deep in from its near edge as the overhang allows
    (PINCH_DEPTH to PINCH_DEEP), in the middle of that edge, at mid-thickness; square to the edge first, then
    turned (APPROACH_TURNS), each both ways up. Only those whose lower finger tip stays EDGE_CLEAR off the
    support's edge."""
    far, near = extent_along(cloud, direction)
    depth = min(max(near - edge - EDGE_CLEAR, PINCH_DEPTH), PINCH_DEEP)
    across = np.array([-direction[1], direction[0]])
    band = cloud[cloud[:, :2] @ direction > near - EDGE_BAND]
    a = band[:, :2] @ across
    mid = direction * near + across * (float(a.min()) + float(a.max())) / 2
    z = (top + bottom) / 2
    thickness = top - bottom
    out = []
    for turn in APPROACH_TURNS:
        yaw = math.atan2(-direction[1], -direction[0]) + turn
        gx = np.array([math.cos(yaw), math.sin(yaw)])
        # along the approach the tips go `depth` past the edge's middle; sideways they cover less of it
        tip = mid + gx * depth / max(math.cos(turn), 0.5)
        if float(tip @ direction) < edge + EDGE_CLEAR:
            continue
        o = tip - gx * FINGER_TIP
        for up in (True, False):
            out.append(GraspCandidate(level_pinch(float(o[0]), float(o[1]), z, yaw, up), thickness, yaw,
                                      (float(gx[0]), float(gx[1]), 0.0)))
    return out


def held_edge(tcp: sapien.Pose, cloud: np.ndarray, top: float, bottom: float) -> dict:
    """What the placer needs of an object pinched by its edge: how far its near edge is from gripper_link
    along the hand's pointing direction (`edge_in`, metres, positive: past the origin), its extent that way
    (`depth`) and across it (`span`), and its bottom below the hand (`below_tcp`)."""
    m = tcp.to_transformation_matrix()
    gx = m[:2, 0] / max(float(np.linalg.norm(m[:2, 0])), 1e-9)
    rel = cloud[:, :2] - tcp.p[:2]
    along = rel @ gx
    across = rel @ np.array([-gx[1], gx[0]])
    return {"edge": True, "edge_in": float(np.percentile(along, 2)), "depth": float(np.percentile(along, 98)
                                                                                      - np.percentile(along, 2)),
            "span": float(np.percentile(across, 98) - np.percentile(across, 2)),
            "across_mid": float((np.percentile(across, 98) + np.percentile(across, 2)) / 2),
            "below_tcp": float(tcp.p[2]) - bottom, "height": top - bottom, "up": bool(m[2, 1] > 0.0)}


def pivot_load(hand: sapien.Pose, centre_in_hand: np.ndarray) -> float:
    """How much of the held object's weight turns it about the pinch's normal (the hand's y axis, the way
    the fingers close) with the hand at `hand`, as the sine of the angle between the vertical and the plane
    the normal and the object's centre span (0: it hangs in line, or its weight presses across the pads; 1:
    its whole weight levers it round between the pads). Why: the pads hold that turn by friction alone, and
    a book carried from the level pinch to hanging on a path whose hand twisted on the way pivoted out."""
    r = hand.to_transformation_matrix()[:3, :3]
    c = r @ np.asarray(centre_in_hand, dtype=np.float64)
    n = float(np.linalg.norm(c))
    if n < 1e-6:
        return 0.0
    return abs(float(np.cross(c / n, [0.0, 0.0, -1.0]) @ r[:, 1]))


def in_line_tilt(centre_in_hand) -> float:
    """The `approach.top_down` tilt (the hand turned about the pinch's normal, the way the fingers close)
    at which an object pinched by its edge hangs with its centre straight below the pinch (`pivot_load`
    least, within HANG_TILT). Why: a book pinched 9 cm off the middle of its edge, carried with the hand
    pointing straight down, swung 43 degrees between the pads on the drive until its centre hung below them,
    and fell off the 1.18 m top it was put down on, where the placer took it to lie."""
    tilts = np.linspace(-HANG_TILT, HANG_TILT, 57)
    loads = [pivot_load(top_down(0.0, 0.0, 0.0, 0.0, tilt=float(t)), centre_in_hand) for t in tilts]
    return float(tilts[int(np.argmin(loads))])


def worst_pivot_load(fk, start: np.ndarray, goal: np.ndarray, centre_in_hand, samples: int = 12) -> float:
    """The largest `pivot_load` along the straight joint-space move from arm configuration `start` to `goal`
    (`fk`: configuration -> gripper_link pose; `goal` unwrapped next to `start` as the move goes)."""
    from skills.robot import unwrap_like

    goal = unwrap_like(np.asarray(goal, dtype=np.float64), start)
    return max(pivot_load(fk(start + (goal - start) * t), centre_in_hand) for t in np.linspace(0.0, 1.0, samples))


def hang_yaws(tcp: sapien.Pose, base_yaw: float) -> list[float]:
    """Closing directions (`approach.top_down`'s) for carrying an object pinched by the level hand at `tcp`
    hanging from the hand pointing down: the hand pitched down about its own side axis first (the object
    turns in the plane it was lifted in, away from the robot's body), then turned about the vertical in
    quarter turns, those facing along the base's heading first."""
    m = tcp.to_transformation_matrix()
    gx, gy = m[:3, 0], m[:3, 1]
    pitched = gx if gy[2] > 0.0 else -gx  # gripper y after the hand's x turns to point down
    first = math.atan2(pitched[1], pitched[0])
    turns = sorted((first + k * math.pi / 2 for k in range(4)),
                   key=lambda a: abs(wrap_angle(a - first)) + 0.1 * abs(math.sin(a - base_yaw)))
    return turns


def level_rises(held: dict) -> tuple[float, ...]:
    """How high above the release pose the hand turning the object from hanging to level may end, in the
    order tried: first so high that the hanging object clears the top all the way (its depth hangs below
    the hand: turned level lower down, it swept the top it was to go on), then the lower LEVEL_RISES where
    the arm gets no higher (a swing that meets nothing on the way there is still free)."""
    return (round(held["depth"] + LEVEL_CLEAR, 3), *LEVEL_RISES)


def put_down_poses(held: dict, direction: np.ndarray, edge: float, along_from: np.ndarray, surface_z: float,
                   free, footprint) -> list[tuple[sapien.Pose, np.ndarray]]:
    """Release poses for an object held by its edge (`held_edge`'s geometry) on a surface at `surface_z` whose
    edge facing the robot lies at `edge` along `direction`: the hand square to that edge, the object's near
    edge PUT_OVER past it (or PUT_OVER_MORE, its centre still COM_MARGIN inside: a thin object near the edge
    then keeps clear), at PUT_ALONG offsets along it from `along_from` (the shoulder), each brought within the
    furniture's footprint (`footprint`, the map's, ON_TOP inside; one that was already tried is not repeated:
    a small nightstand's side holds only one or two); only those where `free(centre_xy, depth, span, yaw)`
    says nothing stands there. Each with the object's centre."""
    yaw = math.atan2(-direction[1], -direction[0])
    gx = -direction
    across = np.array([-gx[1], gx[0]])
    z = surface_z + held["below_tcp"] + 0.01
    a0 = float(np.asarray(along_from[:2]) @ across)
    x0, y0, x1, y1 = footprint
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    lo = float((corners @ across).min()) + ON_TOP + held["span"] / 2
    hi = float((corners @ across).max()) - ON_TOP - held["span"] / 2
    back = float((corners @ gx).max())  # the far side, along the way the hand points
    overs = [PUT_OVER] + ([PUT_OVER_MORE] if held["depth"] / 2 - PUT_OVER_MORE >= COM_MARGIN else [])
    out: list[tuple[sapien.Pose, np.ndarray]] = []
    if lo > hi:  # the top is narrower than the object's span
        return out
    tried: list[float] = []
    for a in (min(max(a0 + off, lo), hi) for off in PUT_ALONG):
        if any(abs(a - b) < 0.02 for b in tried):
            continue
        tried.append(a)
        for over in overs:
            near_edge = direction * (edge + over) + across * a
            centre = near_edge + gx * held["depth"] / 2
            if float(centre @ gx) + held["depth"] / 2 > back - ON_TOP:
                continue
            origin = near_edge - gx * held["edge_in"] - across * held["across_mid"]
            pose = level_pinch(float(origin[0]), float(origin[1]), z, yaw, held.get("up", True))
            if not free(*lying_at(held, pose, centre, yaw)):
                continue
            out.append((pose, centre))
            break
    return out


def lying_at(held: dict, hand: sapien.Pose, centre, yaw: float) -> tuple[np.ndarray, float, float, float]:
    """The rectangle (centre, its size along `yaw` and across, yaw) the object held by its edge covers put down
    level with the hand at `hand`: its own box as it lay in the hand at the pinch (`in_hand`, its length and
    width), or where that is not known the box along the hand around `centre` (`held_edge`'s depth and span).
    Why its own: a book lying skewed to the support's edge is pinched skewed, and the box along the hand of
    a 28 x 20 cm book so held was 27 x 28 cm: no stretch of a shelf holding a box and a teddy bear was free."""
    if not all(k in held for k in ("in_hand", "in_hand_q", "length", "width")):
        return np.asarray(centre), held["depth"], held["span"], yaw
    box = hand * sapien.Pose(held["in_hand"], held["in_hand_q"])
    bx = box.to_transformation_matrix()[:2, 0]
    return np.asarray(box.p[:2]), held["length"], held["width"], math.atan2(float(bx[1]), float(bx[0]))


def hanging_release(size, box_offset: sapien.Pose, spot_xy, surface_z: float, closing_yaw: float,
                    roll: float = 0.0) -> sapien.Pose:
    """gripper_link pointing down, the fingers closing along `closing_yaw` (and leaning `roll` towards it:
    `approach.top_down`'s), that puts the middle of the lower edge of the object hanging from it (the box of
    `size` at `box_offset` from the hand) over `spot_xy`, HANG_DROP above `surface_z`: where no level put-down
    over the surface's edge is found, the hanging object is set down on its lower edge and let go. Leaning so,
    its top is on the far side of that edge from `closing_yaw`, and it falls flat that way (its faces' normal
    is the way the fingers close)."""
    box = top_down(0.0, 0.0, 0.0, closing_yaw, roll=roll) * box_offset
    m = box.to_transformation_matrix()
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    corners = (signs * np.asarray(size) / 2) @ m[:3, :3].T + m[:3, 3]
    low = float(corners[:, 2].min())
    edge = corners[corners[:, 2] < low + 0.01, :2].mean(0)
    return top_down(float(spot_xy[0] - edge[0]), float(spot_xy[1] - edge[1]), surface_z - low + HANG_DROP,
                    closing_yaw, roll=roll)


def free_put_down_poses(held: dict, direction: np.ndarray, edge: float, along_from: np.ndarray, surface_z: float,
                        points: np.ndarray, footprint) -> tuple[list[tuple[sapien.Pose, np.ndarray]], float]:
    """`put_down_poses` where no seen point stands within PUT_CLEAR of the object's rectangle, or, where no
    stretch is that free, within PUT_CLEAR_TIGHT: a 29 x 20 cm book on a 48 x 54 cm washing machine top had
    23 cm of it free beside a banana, 1 cm less than the book's width and its clearance, and was not put down
    at all. Returns the poses and the clearance they keep."""
    for clear in (PUT_CLEAR, PUT_CLEAR_TIGHT):
        def free(centre, depth: float, span: float, yaw: float, clear: float = clear) -> bool:
            return footprint_free(points, surface_z, centre, depth, span, yaw, clear=clear)

        poses = put_down_poses(held, direction, edge, along_from, surface_z, free, footprint)
        if poses:
            return poses, clear
    return [], PUT_CLEAR_TIGHT


def footprint_free(points: np.ndarray, plane_z: float, centre, depth: float, span: float, yaw: float,
                   max_height: float = 0.4, clear: float = PUT_CLEAR) -> bool:
    """Whether no seen point stands on the surface (plane_z) inside the rectangle `depth` along `yaw` by
    `span` across it around `centre`, grown by `clear`."""
    p = points.reshape(-1, 3)
    p = p[np.isfinite(p).all(1)]
    p = p[(p[:, 2] > plane_z + 0.012) & (p[:, 2] < plane_z + max_height)]
    d = p[:, :2] - np.asarray(centre[:2])
    u = d @ np.array([math.cos(yaw), math.sin(yaw)])
    v = d @ np.array([-math.sin(yaw), math.cos(yaw)])
    inside = (np.abs(u) < depth / 2 + clear) & (np.abs(v) < span / 2 + clear)
    return int(inside.sum()) < 5
