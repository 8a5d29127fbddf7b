"""Grasper `perception` (the default): grasp what the selected image shows, from what the robot sees.

Steps:
1. The selected image (skills/camera.py): segment it with the `rgbd` segmenter (RGB-D only), take the object
   segment the sighting points at (or the plausible object nearest the image centre), and its depth points'
   centroid in the world: the expected point.
2. At the image pose, raise the torso and unfold the arm, turned first to where the sweep misses the furniture
   and the space over its tops (skills/grasping.py `unfold_clear`, as the oracle grasper does); approach
   the stand-off in front of the furniture under the expected point (the map: skills/approach.py).
3. Re-observe: the arm to its look pose (out of the head camera's view), the head pointed at the expected
   point, a fresh RGB-D view, segmented the same way; the object segment whose 3D centroid is nearest the
   expected point is the one to grasp. When the segmenter cut out none there (a small object coloured like
   its support merges into it), what rises above the support plane near the expected point is the object.
4. Its cloud gives the grasp (skills/perception.py): top-down at the footprint's centre, fingers closing
   across its principal axis, the palm at its top; for an object too wide for that, its narrow top part
   (a neck, a knob), the finger tips stopping above the wider part; without one, a vessel's wall (a plate's
   rim, a bowl's, a tray's edge, a large mug's side: `perception.rim_grasp`), pinched on the near side with
   one finger inside, the tips above its inside, after its inside (cut off by the segmenter at the rim) was
   taken in from within the circle its side lies on; a flat one without a rim (a book lying flat) by its
   edge, dragged out over its support's edge first (skills/edge_pinch.py). The other seen objects become planner
   obstacles (the planner gets the furniture map and these boxes, never the objects' true poses). The motion
   is the one the oracle graspers share (skills/grasping.py `attempt_grasps`).
5. The hold is judged as a robot can: the fingers stopped short of closing (something is between them),
   after the lift and after the carry. When it failed (the object slipped out, or the fingers closed on
   nothing), steps 3-4 run once more: a dropped object usually lies on its support, near where it was.

Whether the right object was taken is scored afterwards from ground truth (worlds/scoring.py).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import NamedTuple

import numpy as np
import sapien

from plugins.roles.mapping import map_of
from plugins.roles.skills import Sighting
from plugins.rotations import yaw_quat
from plugins.types import SkillResult
from skills import edge_pinch, perception
from skills.approach import (
    TILTS,
    GraspCandidate,
    furniture_under,
    grasp_height,
    shoulder_xy,
    side_candidates,
    top_down,
    top_down_candidates,
)
from skills.camera import ViewError, load_view, look_at
from skills.grasping import (
    BACK_SPEED,
    CARRY_IKS,
    CARRY_REACH,
    CARRY_SPEED,
    MAX_CANDIDATES,
    PRE_GRASP,
    STANDOFF_TRIES,
    approach_entity,
    attempt_grasps,
    back_to_carry,
    down_carry_spots,
    hand_hold,
    move_arm_to,
    reach_yaw,
    unfold_clear,
)
from skills.motion import IK_MORE_STARTS, ArmPlanner
from skills.navigation import DriveParams, back_straight
from skills.robot import (
    GRIPPER_CLOSED,
    GRIPPER_FIRM,
    GRIPPER_OPEN,
    LOOK_ARM,
    TORSO_UP,
    Attachment,
    Robot,
    robot_for,
    unwrap_like,
)
from worlds.fetch import FINGER_TIP, FLAT_MAX, FULLY_OPEN, MAX_OPENING, TIP_CLEAR

HELD_OPENING = 0.004  # metres between the fingers: less means they closed on nothing
MATCH_DISTANCE = 0.15  # metres between the expected point and a seen object's centroid, horizontally
SETTLE_STEPS = 5  # control steps the fingers get to close on a slid-out object before the hold is judged
SLID = 0.008  # metres the fingers closed further since the lift: the object slid out of them
SEEN_MARGIN = 1.04  # a seen width up to this much over the opening is tried (the cloud's extent is widened so)
TURNED_FLAT = 0.012  # metres under the seen narrowest width: fingers closed on the object's flat sides
STUCK_OPEN = 0.002  # metres short of fully open: fingers this open did not close at all
RETRY_DISTANCE = 0.25  # metres from where it was grasped that a slipped object is looked for
THIN = 0.02  # metres high: an object this thin (a phone lying flat) is grasped with the tips THIN_TIP_CLEAR
THIN_TIP_CLEAR = 0.003  # metres over its support (worlds.fetch.TIP_CLEAR for the others)
IN_LINE_MIN = 0.05  # radians: an object hanging this nearly in line under the pinch is carried hand straight down
RETRIES = 1  # grasps tried again, from a fresh view, after the fingers closed on the object and it was not held


def looks_alike(size: tuple[float, ...], first) -> bool:
    """Whether an object seen now (its height and horizontal extents) could be the one first seen as `first`,
    allowing for what different views see of it: its extents, largest first, each not larger than first
    seen; a dropped object lies on its side (a spray bottle 24 cm high lies 24 cm long). It may look
    smaller: the first look can merge an object with what stands behind it (a 9 cm toy seen 33 cm high),
    never the other way round."""
    return all(a - b <= max(0.03, 0.35 * b)
               for a, b in zip(sorted(size, reverse=True), sorted(first, reverse=True), strict=True))


def flat_like(seg: perception.Segment, first) -> bool:
    """Whether a seen segment could be the flat object first seen as `first` (height, length, width) after
    it was dragged: no higher than it was plus a margin, its widest span (a rectangle's diagonal) within
    a quarter of the first one's, its narrowest at least half the first one's width (a strip along a top's
    edge, 0.5 m long and no width, was taken for a dragged book)."""
    diagonal = math.hypot(first[1], first[2])
    return (seg.height <= first[0] + 0.015 and abs(seg.extent - diagonal) <= diagonal / 4
            and perception.xy_narrowest(seg.points) >= first[2] / 2)


def grown_or_seed(found: perception.Segment, grown: np.ndarray, support_z: float | None, expected,
                  match: float) -> tuple[np.ndarray, perception.CloudGrasp, float]:
    """The grown cloud and its grasp, unless the grasp lies farther than `match` from `expected` while the
    segment it grew from lies within: then it grew into a neighbour lying against it (a glasses case against
    a book: the grasp went to the case, 24 cm from where the book was seen), and the segment alone is taken.
    Returns (cloud, grasp, how far off the grown one's grasp was, or 0)."""
    g = perception.cloud_grasp(grown, support_z)
    off = math.dist((g.x, g.y), np.asarray(expected)[:2])
    if off > match >= float(np.linalg.norm(found.centroid[:2] - np.asarray(expected)[:2])):
        return found.points, perception.cloud_grasp(found.points, support_z), off
    return grown, g, 0.0


def tip_clearance(height: float, whole: bool) -> float:
    """How far over the support the finger tips stop in a top-down grasp of a `whole` object `height` high
    (not a neck's, not a rim's: their bottoms are what the tips must stay above): THIN_TIP_CLEAR for a thin
    one, whose sides are short (a phone 1 cm thick, closed on with 4 mm of it between the tips, was missed
    whenever the hand stopped a few millimetres short: 2 of 5 in each protocol run), else TIP_CLEAR."""
    return THIN_TIP_CLEAR if whole and height < THIN else TIP_CLEAR


HIGH_HAND = 1.3  # metres: a hand pointing down at a grasp this high is at the edge of Fetch's workspace


def merge_candidates(top: list[GraspCandidate], side: list[GraspCandidate], z: float) -> list[GraspCandidate]:
    """The order grasps are tried in (the first MAX_CANDIDATES): the two most natural top-down grasps, then
    the side grasps, then the leaning top-down ones; side grasps first where the hand pointing down would be
    above HIGH_HAND (an object on a 1.2 m shelf)."""
    if z > HIGH_HAND:
        return side[:2] + top
    return top[:2] + side[:2] + top[2:]


def seen_boxes(segments: list[perception.Segment], skip: int | None) -> list[tuple[str, list[float], sapien.Pose]]:
    """Axis-aligned planner boxes around seen object clouds (down to their support), but label `skip`."""
    out = []
    for s in segments:
        if s.label == skip:
            continue
        lo, hi = s.points.min(0), s.points.max(0)
        lo[2] -= 0.02
        size = list(np.maximum(hi - lo + 0.01, 0.02))
        out.append((f"seen{s.label}", size, sapien.Pose((lo + hi) / 2)))
    return out


class SeenHold:
    """The perception grasper's hold check: the fingers' opening (proprioception) only. `whole` is the seen
    object's extent (the grasp may be of its neck only): what the planner carries and the placer puts down."""

    swings = False  # carried hanging far below the hand: the planner keeps it clear (ArmPlanner.attach_box)

    def __init__(self, whole: perception.CloudGrasp, round_: bool = False, by_rim: bool = False):
        self.whole = whole
        self.round = round_  # its footprint is a disk (`perception.looks_round`)
        self.by_rim = by_rim  # pinched by one wall, off its centre of mass: friction alone keeps it from pivoting
        self.offset: sapien.Pose | None = None
        self.below_tcp = 0.0
        self.opening = 0.0
        self.hand: dict = {}

    def closed(self, robot: Robot) -> None:
        tcp = robot.tcp_pose()
        w = self.whole
        # the object's frame: its box centre, x along its principal axis, z up
        centre = sapien.Pose([w.x, w.y, (w.top + w.bottom) / 2],
                             yaw_quat(w.major_yaw))
        self.offset = tcp.inv() * centre
        self.below_tcp = float(tcp.p[2]) - w.bottom
        self.hand = hand_hold(tcp, centre)

    def check(self, robot: Robot) -> tuple[bool, dict]:
        """The fingers stopped between closed and open: something is between them (fingers left wide open by
        the closing command did not close on anything, however wide they stand)."""
        self.opening = robot.gripper_opening()
        return HELD_OPENING < self.opening < FULLY_OPEN - STUCK_OPEN, {"finger_opening_m": round(self.opening, 4)}

    def still(self, robot: Robot) -> bool:
        """After the carry move: the fingers, given a few steps to follow their closing command, still stand
        apart at least about as far as when they closed on it (an object that slid out lets them close further;
        one knocked out of the hand on the way can leave them forced wide open; one turned between them spans
        them wider and is still held, as is one closed on across a corner that turned to lie flat between
        them: they stand about the object's narrowest seen width apart)."""
        robot.step(n=SETTLE_STEPS)
        opening = robot.gripper_opening()
        flat = min(self.whole.width, self.whole.length) - TURNED_FLAT
        return HELD_OPENING < opening < FULLY_OPEN - STUCK_OPEN and (opening > self.opening - SLID or opening > flat)

    def slide_off(self, robot: Robot) -> float:
        """Where no straight lift was found after closing: nothing (see `attempt_grasps`)."""
        return 0.0

    def attach(self, robot: Robot) -> None:
        # what is held is known by what the camera saw, not by a body: a teleport finds the body itself
        robot.held = Attachment("", None, sapien.Pose(), kinematic=False)
        g = self.whole
        robot.cache["held_geometry"] = {"below_tcp": self.below_tcp, "radius": 0.5 * math.hypot(g.width, g.length),
                                        "height": g.top - g.bottom, "length": g.length, "width": g.width,
                                        **self.hand}
        if self.round:
            robot.cache["held_geometry"]["round_radius"] = 0.5 * max(g.width, g.length)
        if self.by_rim:
            robot.cache["held_geometry"]["off_centre"] = True

    def carry_box(self, robot: Robot) -> tuple[list[float], sapien.Pose]:
        g = self.whole
        """The seen object's box in the hand: along its principal axis, across it, up (in the object's frame,
        `offset` from gripper_link; not in the hand's axes, which point down or sideways)."""
        return [max(g.length, 0.03), max(g.width, 0.03), max(g.top - g.bottom, 0.03)], self.offset


class Observed(NamedTuple):
    """The object found in a fresh head-camera view, and what else that view showed."""

    found: perception.Segment
    objects: list[perception.Segment]
    pieces: list[perception.Segment]
    labels: np.ndarray
    cloud: np.ndarray  # its points (the segment grown by the pieces and loose points of the same object)
    support_z: float | None
    g: perception.CloudGrasp  # its box


LOOK_SPOTS = ((0.0, 0.5, 1.0), (-0.1, 0.45, 1.2), (0.1, -0.45, 1.1), (-0.15, 0.0, 1.35))  # base frame, metres


def arm_out_of_view(robot: Robot, planner: ArmPlanner, planning_time: float, use_attach: bool = False,
                    speed: float = 0.9, planned: bool = True) -> str:
    """Move the arm out of the head camera's view: LOOK_ARM when a straight move gets there, else (`planned`)
    an IK pose with the hand pointing down at one of LOOK_SPOTS (beside or behind the head), planned. Returns
    "" or why it stayed (then `camera.drop_self` still removes the arm from the view)."""
    if move_arm_to(robot, planner, LOOK_ARM, planning_time, use_attach, rrt=False, speed=speed):
        return ""
    if not planned:
        return planner.last_status or "no straight move to the look pose"
    b = robot.base_pose()
    c, s = math.cos(b.yaw), math.sin(b.yaw)
    for fwd, left, z in LOOK_SPOTS:
        q = planner.ik(top_down(b.x + fwd * c - left * s, b.y + fwd * s + left * c, z, b.yaw))
        # one RRT try per spot: staying in view costs nothing (`camera.drop_self`), the next spot is as good
        if q is not None and move_arm_to(robot, planner, q, planning_time, use_attach, retry=False):
            return ""
    return planner.last_status or "no look pose"


class PerceptionGrasper:
    """`perception`: see the module docstring. Config: `cache_dir`, `planning_time`, `drive` (as
    `oracle-mplib`), `match_distance` (metres)."""

    name = "perception"

    def __init__(self, config: dict | None = None):
        config = config or {}
        self.cache_dir = config.get("cache_dir")
        self.planning_time = float(config.get("planning_time", 1.0))
        self.drive = DriveParams.from_dict(config.get("drive", {}))
        self.match_distance = float(config.get("match_distance", MATCH_DISTANCE))

    def expected_point(self, world, target: Sighting, detail: dict) -> np.ndarray | None:
        """Where the selected image shows the object (`perception.pointed_point`; None: nothing there)."""
        view = load_view(target, world)
        labels = view.labels()
        point, seg = perception.pointed_point(labels, view.points, target.pixel, view.object_segments(labels))
        if seg is not None:
            detail["image_segment"] = {"pixels": seg.pixels, "pixel_centre": [round(v, 1) for v in seg.pixel_centre]}
        elif point is not None:
            detail["image_segment"] = "none cut out: the pointed surface point"
            detail["expected_on"] = "surface"
        return point

    def _raised(self, view, labels: np.ndarray, expected: np.ndarray, match: float):
        """(segment, labels) of what rises above the support plane near `expected`, or (None, labels)."""
        plane = perception.support_plane(view.points, view.normals, expected, radius=0.5, min_area=0.03,
                                         max_z=float(expected[2]) + 0.05)
        if plane is None:
            return None, labels
        got = perception.raised_segment(view.points, labels, plane.z, expected, match)
        return got if got is not None else (None, labels)

    def grasp(self, world, target: Sighting) -> SkillResult:
        t0 = time.perf_counter()
        robot = robot_for(world)
        steps0 = robot.steps
        detail: dict = {"grasper": self.name, "image": target.image.image_id}
        try:
            expected = self.expected_point(world, target, detail)
        except ViewError as exc:
            return SkillResult(False, f"selected image unreadable: {exc}", detail)
        if expected is None:
            return SkillResult(False, "no object segment in the selected image", detail)
        detail["expected"] = [round(float(v), 3) for v in expected]
        support = furniture_under(map_of(world), expected)
        if support is None:
            return SkillResult(False, "no furniture under the object seen in the selected image", detail)
        detail["support"] = support
        torso_err = robot.raise_torso()
        if torso_err > 0.01:
            return SkillResult(False, f"torso stopped {torso_err:.3f} m short of its manipulation height", detail)
        planner = ArmPlanner(robot, self.cache_dir)
        unfold_clear(world, robot, planner, detail, self.drive)
        xy = (float(expected[0]), float(expected[1]))
        result = None
        for choice in range(STANDOFF_TRIES):
            dragged = bool(choice and detail.get("edge_pinch", {}).get("drags_m"))
            if dragged and "seen" in detail:
                # the first stand-off dragged it (a book): it is looked for where it was seen last, not where
                # the image shows it (4 of 25 books on the benchmark were not seen there again)
                cx, cy = detail["seen"]["centre"]
                xy, expected = (cx, cy), np.array([cx, cy, float(expected[2])])
                detail["looked_where_dragged"] = [cx, cy]
            fail = approach_entity(world, robot, support, xy, detail, self.drive, choice)
            if fail is not None:
                result = fail if choice == 0 else None
                break
            # a book the first stand-off dragged: only what looks just like it (a remote control lay beside one)
            result = self._at_standoff(world, robot, planner, expected, detail, flat_alike=dragged)
            for _ in range(RETRIES):
                if result is not None or "candidate" not in detail:
                    break
                # The fingers closed but the object was not held, or it slipped: where it lies now is seen
                # anew (it may have fallen back on its support) and grasped again.
                detail.setdefault("retried", []).append(detail.pop("reason", ""))
                detail.pop("candidate")
                # around where it was grasped (where it was seen, not where the image showed it), farther out:
                # a dropped object topples or rolls; `looks_alike` keeps a neighbour from being taken instead
                cx, cy = detail["seen"]["centre"]
                there = np.array([cx, cy, float(expected[2])])
                result = self._at_standoff(world, robot, planner, there, detail, RETRY_DISTANCE)
            detail.setdefault("standoffs_tried", []).append(
                {"side": detail["standoff"]["side"], "reach": detail["standoff"]["reach"],
                 "reason": detail.get("reason", "") if result is None or not result.success else ""})
            if isinstance(result, SkillResult) and not result.success and "candidate" not in detail:
                result = None if choice + 1 < STANDOFF_TRIES else result
            if result is not None or "candidate" in detail:
                break
            back_to_carry(robot, planner, self.planning_time)
        detail.update(planner.stats(), env_steps=robot.steps - steps0, wall_s=round(time.perf_counter() - t0, 3))
        if result is None:
            return SkillResult(False, detail.get("reason", "no grasp"), detail)
        return SkillResult(result.success, result.reason, detail)

    def _scene_around(self, world, planner: ArmPlanner, seen: Observed, at, detail: dict) -> None:
        """The planner's obstacles for a grasp at `at`: the map, and boxes around the other objects seen, not
        around the pieces of this one (a kettle's body under its lid, kept as an obstacle, left the fingers no
        way down to the lid)."""
        centre = np.asarray(at[:2], dtype=np.float64)
        near = [o for o in seen.objects if 0.03 < float(np.linalg.norm(o.centroid[:2] - centre)) < 0.4
                and (seen.support_z is None or float(o.points[:, 2].min()) > seen.support_z - 0.02)
                and not perception.part_of(o, seen.cloud)]
        boxes = seen_boxes(near, seen.found.label)
        planner.set_scene(world, (float(centre[0]), float(centre[1])), objects=False, seen=boxes)
        detail["seen_self"] = planner.forget_touching([name for name, _, _ in boxes])

    def _observe(self, world, robot: Robot, planner: ArmPlanner, expected: np.ndarray, detail: dict,
                 match_distance: float | None = None, moved: str = "the object that slipped",
                 flat_alike: bool = False) -> Observed | SkillResult:
        """Look at `expected` with the head camera and find the object there (steps 3-4 of the module
        docstring): its cloud, support and box; a failed SkillResult when none is seen (`moved` names it in
        the reason where it is looked for within `match_distance` of where it was; `flat_alike`: only objects
        as flat and about as long across as it was first seen are taken, `flat_like`)."""
        match = match_distance or self.match_distance
        xy = (float(expected[0]), float(expected[1]))
        planner.set_scene(world, xy, objects=False)
        why = arm_out_of_view(robot, planner, self.planning_time)
        if why:
            detail["look_arm"] = why  # observe anyway: the arm may hide part of the view
        view = look_at(robot, expected)
        labels = view.labels()
        objects = view.object_segments(labels)
        if flat_alike:
            objects = [o for o in objects if flat_like(o, detail["first_seen"])]
        if match_distance is None and detail.get("expected_on") == "surface":
            found = perception.touched_segment(objects, expected, match)
        else:
            found = perception.nearest_segment(objects, expected, match)
        detail["seen_objects"] = len(objects)
        if found is None:
            found, labels = self._raised(view, labels, expected, match)
            detail["seen_by_height"] = found is not None
        if found is None:
            detail["reason"] = f"no object seen within {match} m of where the image shows it" if match_distance \
                is None else f"{moved} is not seen within {match:.2f} m of where it was"
            return SkillResult(False, detail["reason"], detail)
        pieces = perception.segments(labels, view.points, 3)
        merged, labels = perception.with_its_body(found, view.points, view.normals, labels, pieces)
        if merged is not found:
            found, pieces = merged, perception.segments(labels, view.points, 3)
        support_z = perception.support_below(found, view.points, view.normals, labels)
        loose = None if support_z is None else perception.unlabelled_points(labels, view.points, support_z,
                                                                             found.centroid)
        cloud, g, off = grown_or_seed(found, perception.grow_cloud(found, pieces, support_z, loose=loose),
                                      support_z, expected, match)
        if off:
            detail["grown_off_m"] = round(off, 3)
        detail["seen"] = {"pixels": found.pixels, "points": len(cloud), "centre": [round(g.x, 3), round(g.y, 3)],
                          "width": round(g.width, 3), "length": round(g.length, 3), "top": round(g.top, 3),
                          "bottom": round(g.bottom, 3), "offset_m": round(float(np.linalg.norm(
                              found.centroid[:2] - expected[:2])), 3)}
        detail["width"] = round(min(g.width, g.length), 3)
        size = (g.top - g.bottom, g.length, g.width)
        first = detail.setdefault("first_seen", [round(v, 3) for v in size])
        if flat_alike and not all(abs(a - b) <= max(0.02, 0.25 * b) for a, b in zip(size, first, strict=True)):
            # taken farther out only if it is the same size every way (a 14 cm remote control beside it is not)
            detail["reason"] = (f"what is seen there ({size[1]:.2f} x {size[2]:.2f} m) is not the object dragged "
                                f"({first[1]:.2f} x {first[2]:.2f})")
            return SkillResult(False, detail["reason"], detail)
        if not looks_alike(size, first):
            # a retry after a slip: the object fell off (to the floor), and what is there now is another one
            detail["reason"] = (f"what is seen there now ({size[0]:.2f} m high, {size[1]:.2f} x {size[2]:.2f} m) is "
                                f"not what slipped ({first[0]:.2f}, {first[1]:.2f} x {first[2]:.2f})")
            return SkillResult(False, detail["reason"], detail)
        return Observed(found, objects, pieces, labels, cloud, support_z, g)

    def _at_standoff(self, world, robot: Robot, planner: ArmPlanner, expected: np.ndarray, detail: dict,
                     match_distance: float | None = None, flat_alike: bool = False):
        seen = self._observe(world, robot, planner, expected, detail, match_distance, flat_alike=flat_alike)
        if isinstance(seen, SkillResult):
            return seen
        found, objects, pieces, labels, cloud, support_z, g = seen
        whole = g
        # a round object's hidden half is as deep as the seen one is wide: too wide, if only a neck is not
        circle = perception.round_fit(cloud, support_z)
        roundw = None if circle is None else 2 * circle[2]
        if circle is not None:
            detail["round_width"] = round(roundw, 3)
            inside = perception.with_inside(cloud, pieces, circle, support_z)
            if len(inside) > len(cloud):  # a vessel's inside the segmenter cut off at its rim
                detail["inside_points"] = len(inside) - len(cloud)
                cloud = inside
                whole = g = perception.cloud_grasp(cloud, support_z)
                detail["width"] = round(min(g.width, g.length), 3)
        too_wide = min(g.width, g.length) > MAX_OPENING * SEEN_MARGIN
        squeeze, rims = GRIPPER_CLOSED, []
        if too_wide or (roundw or 0.0) > MAX_OPENING * SEEN_MARGIN:
            neck = perception.neck_grasp(cloud, support_z, MAX_OPENING)
            # no narrow top part: a vessel is pinched by its wall (a plate's rim, a bowl's side)
            rims = [] if neck is not None else perception.rim_grasps(cloud, support_z, shoulder_xy(robot),
                                                                      FULLY_OPEN)
            rim = rims[0] if rims else None
            if neck is None and rim is None and too_wide:
                if g.top - g.bottom <= FLAT_MAX:  # a book lying flat: by its edge, slid out over the top's edge
                    return self._edge_pinch(world, robot, planner, seen, detail)
                detail["reason"] = f"object too wide for the gripper ({detail['width']:.3f} m, as seen)"
                return SkillResult(False, detail["reason"], detail)
            if neck is not None:
                g = neck
                detail["neck"] = {"width": round(min(g.width, g.length), 3), "depth": round(g.top - g.bottom, 3)}
            elif rim is not None:
                g, squeeze = rim, GRIPPER_FIRM
                detail["rim"] = {"wall": round(g.width, 4), "pad": round(g.top - g.bottom, 3),
                                 "at": [round(g.x, 3), round(g.y, 3)]}
        self._scene_around(world, planner, seen, (g.x, g.y), detail)
        z = grasp_height(g.top, g.bottom, tip_clearance(g.top - g.bottom, g is whole and squeeze == GRIPPER_CLOSED))
        cands = top_down_candidates(g.x, g.y, z, g.major_yaw, (g.length, g.width), reach_yaw(robot, (g.x, g.y)),
                                    MAX_OPENING * SEEN_MARGIN, span=(g.bottom, g.top))
        if squeeze == GRIPPER_FIRM:  # a rim: the natural grasps at each pinch first, then the leaning ones
            each = [top_down_candidates(r.x, r.y, grasp_height(r.top, r.bottom), r.major_yaw, (r.length, r.width),
                                        reach_yaw(robot, (r.x, r.y)), MAX_OPENING * SEEN_MARGIN) for r in rims]
            cands = [c for cs in each for c in cs[:2]] + [c for cs in each for c in cs[2:]]
        side = side_candidates(g.x, g.y, g.top, g.bottom, g.major_yaw, (g.length, g.width), shoulder_xy(robot),
                               MAX_OPENING * SEEN_MARGIN) if g is whole else []
        detail["candidates"] = {"top_down": len(cands), "side": len(side)}
        cands = merge_candidates(cands, side, z)
        round_ = perception.looks_round(cloud, whole)
        if round_:
            detail["seen"]["round"] = True
        return attempt_grasps(robot, planner, cands, detail, SeenHold(whole, round_, squeeze == GRIPPER_FIRM),
                              self.planning_time, squeeze)

    def _clear_side(self, world, seen: Observed, support: str, facing: np.ndarray):
        """The side of the support's footprint (`edge_pinch.facing_edge`'s normal and offset) to drag the seen
        object out over: the one the robot faces (`facing`) where it is open (`edge_pinch.open_edges`) and
        nothing seen lies in the drag's way, else the nearest other such side; why none is, as a string."""
        g = seen.g
        open_ = edge_pinch.open_edges(map_of(world), support, g.bottom, (g.x, g.y))
        if not open_:
            return "no side of the furniture is open for the object to overhang"
        others = [o.points for o in seen.objects
                  if o.label != seen.found.label and not perception.part_of(o, seen.cloud)]
        why = ""
        for n, e in sorted(open_, key=lambda side: not np.allclose(side[0], facing)):
            slide = edge_pinch.plan_slide(seen.cloud, g.top, n, e)
            if isinstance(slide, str):
                why = why or slide
                continue
            blocking = edge_pinch.in_the_way(seen.cloud, slide, others)
            if blocking:
                why = why or f"{blocking} other object(s) in the way of dragging it out over the edge"
                continue
            return n, e
        return why

    def _edge_pinch(self, world, robot: Robot, planner: ArmPlanner, seen: Observed, detail: dict):
        """A flat object too wide for the fingers (skills/edge_pinch.py): dragged out over the edge of its
        support facing the robot (the map's footprint) and seen again, once more where it lagged behind the
        fingers, pinched by the overhang, carried hanging."""
        support = detail["support"]
        n, e = edge_pinch.facing_edge(map_of(world).receptacle(support).footprint, shoulder_xy(robot))
        info = detail["edge_pinch"] = {"drags_m": []}
        g = seen.g
        side = self._clear_side(world, seen, support, n)
        if isinstance(side, str):
            detail["reason"] = side
            return SkillResult(False, side, detail)
        if not np.allclose(side[0], n):
            # the side the robot stands at is walled (a sofa's back), or something lies in the way there: to
            # the nearest side with neither, and look again
            n, e = side
            back_to_carry(robot, planner, self.planning_time)
            inside = np.array([g.x, g.y]) + n * (e - edge_pinch.WALL_PROBE - float(n @ np.array([g.x, g.y])))
            fail = approach_entity(world, robot, support, (float(inside[0]), float(inside[1])), detail, self.drive)
            info["to_open_side"] = detail["standoff"]["side"]
            if fail is not None:
                return fail
            seen = self._observe(world, robot, planner, np.array([g.x, g.y, (g.top + g.bottom) / 2]), detail)
            if isinstance(seen, SkillResult):
                return seen
        for k in range(edge_pinch.DRAGS + 1):
            g = seen.g
            slide = edge_pinch.plan_slide(seen.cloud, g.top, n, e)
            if isinstance(slide, str):
                detail["reason"] = slide
                return SkillResult(False, slide, detail)
            if k == 0:
                others = [o.points for o in seen.objects
                          if o.label != seen.found.label and not perception.part_of(o, seen.cloud)]
                blocking = edge_pinch.in_the_way(seen.cloud, slide, others)
                if blocking:
                    detail["reason"] = f"{blocking} other object(s) in the way of dragging it out over the edge"
                    return SkillResult(False, detail["reason"], detail)
            self._scene_around(world, planner, seen, (g.x, g.y), detail)
            if slide.distance < edge_pinch.DRAG_MIN or k == edge_pinch.DRAGS:
                break
            why, dragged = drag(robot, planner, slide, self.planning_time, edge_pinch.PRESS * min(k + 1, 2))
            if why:
                info["drag"] = why
                detail["reason"] = f"could not drag it out over the edge ({why})"
                return SkillResult(False, detail["reason"], detail)
            info["drags_m"].append(round(dragged, 3))
            if dragged < slide.distance - 1e-3:
                # the arm got part of the way: the base backs off by the rest, so the next drag ends as far
                # from it as this one did
                info.setdefault("backed_for_rest_m", []).append(round(back_straight(robot, slide.distance
                                                                                    - dragged), 3))
            # looked for where it was dragged to (the robot stands close: a look between there and where it
            # was had a book dragged 17 cm half out of the view), then between the two: it may have lagged
            # behind the fingers
            for part in (1.0, 0.5):
                moved = np.array([g.x + n[0] * dragged * part, g.y + n[1] * dragged * part, (g.top + g.bottom) / 2])
                seen = self._observe(world, robot, planner, moved, detail, dragged * (1 - part) + self.match_distance,
                                     "the object dragged")
                if not isinstance(seen, SkillResult):
                    break
            if isinstance(seen, SkillResult):
                # pushed sideways too (a book dragged 24 cm came to rest 25 cm aside): anything that looks like
                # it, farther out
                seen = self._observe(world, robot, planner, moved, detail, dragged + edge_pinch.DRAGGED_ASIDE,
                                     "the object dragged", flat_alike=True)
                info["looked_aside"] = not isinstance(seen, SkillResult)
            if isinstance(seen, SkillResult):
                return seen
            info["overhang_seen_m"] = round(edge_pinch.extent_along(seen.cloud, n)[1] - e, 3)
        g = seen.g
        cands = edge_pinch.pinch_candidates(seen.cloud, g.top, g.bottom, n, e)
        detail["candidates"] = {"edge": len(cands)}
        if not cands:
            detail["reason"] = "the object does not overhang the edge far enough to be pinched"
            return SkillResult(False, detail["reason"], detail)
        backed, reached, cands = back_into_reach(robot, planner, cands, edge_pinch.HIGH_BACK_STEPS
                                                 if g.bottom > edge_pinch.LOW_TOP else edge_pinch.BACK_STEPS)
        info["backed_m"] = round(backed, 3)
        hold = EdgeHold(g, seen.cloud)
        lo, hi = seen.cloud.min(0), seen.cloud.max(0)
        lo[2] = g.bottom
        guard = ("pinched", list(hi - lo + 0.02), sapien.Pose((lo + hi) / 2))
        if reached or g.bottom > edge_pinch.LOW_TOP:
            return attempt_grasps(robot, planner, cands, detail, hold, self.planning_time, GRIPPER_FIRM,
                                  hold.carry, guard)
        # a low top's edge (a 0.45 m coffee table) is out of the level hand's reach with the torso up
        back_to_carry(robot, planner, self.planning_time)
        robot.raise_torso(edge_pinch.TORSO_LOW)
        low = ArmPlanner(robot, self.cache_dir, torso=edge_pinch.TORSO_LOW)
        self._scene_around(world, low, seen, (g.x, g.y), detail)
        backed, _, cands = back_into_reach(robot, low, cands)
        info["torso_low"] = {"backed_m": round(backed, 3)}
        got = attempt_grasps(robot, low, cands, detail, hold, self.planning_time, GRIPPER_FIRM,
                             raised_first(hold.carry, planner, hold), guard)
        if got is None or not got.success:
            if abs(robot.qpos()[robot.torso_idx] - TORSO_UP) > 0.01:
                back_to_carry(robot, low, self.planning_time)
                robot.raise_torso()
        return got


def drag(robot: Robot, planner: ArmPlanner, slide: edge_pinch.Slide, planning_time: float,
         press_by: float = edge_pinch.PRESS) -> str:
    """Close the fingers, bring their tips down `press_by` into the object's top at `slide.press`, drag it
    along the straight line, lift the hand. The hand points down, or leans away from the robot
    (approach.TILTS) where it does not get along the whole line so (a coffee table's top is low, a deep
    table's middle far). The line is followed through arm configurations every edge_pinch.DRAG_STEP, each
    found from the one before (a screw motion over the whole drag, or straight moves to the nearest IK
    solutions, often left the line); where no tilt gets along the whole line, as far along it as one gets,
    if that is edge_pinch.DRAG_PART at least (near the body the arm must change its elbow's branch to keep
    the hand pointing down: the caller backs off and drags the rest). Returns ("" or why the hand did not
    get through, metres dragged)."""
    d = np.array([slide.direction[0], slide.direction[1], 0.0])
    closing = math.atan2(d[1], d[0]) - math.pi / 2  # across the drag: the fingers' flat sides lead
    tip = slide.press + np.array([0.0, 0.0, edge_pinch.PRESS - press_by])
    steps = max(1, math.ceil(slide.distance / edge_pinch.DRAG_STEP))
    # straight down onto it from SLIDE_ABOVE, then along: a joint-space move down slid it 6 cm on the way
    downs = np.linspace(edge_pinch.SLIDE_ABOVE, 0.0, 4)[:-1]
    chain, reached = [], 0
    for tilt in (0.0, *TILTS):
        hand = top_down(0.0, 0.0, 0.0, closing, tilt)
        origin = tip - hand.to_transformation_matrix()[:3, 0] * FINGER_TIP
        poses = [sapien.Pose(origin + np.array([0.0, 0.0, dz]), hand.q) for dz in downs] \
            + [sapien.Pose(origin + slide.distance * k / steps * d, hand.q) for k in range(steps + 1)]
        got, n = drag_chain(planner, poses)
        if n > reached:
            chain, reached = got, n
        if n == len(poses):
            break
    along = max(0, reached - len(downs) - 1)  # steps along the line the chain got
    dragged = slide.distance * along / steps
    if dragged < min(slide.distance, edge_pinch.DRAG_PART) - 1e-6:
        return f"no arm configurations along the whole drag ({planner.last_status})", 0.0
    robot.set_gripper(GRIPPER_CLOSED, steps=10)
    traj = planner.plan_qpos(chain[0], planning_time=planning_time)
    if traj is None:
        return f"no path above it: {planner.last_status}", 0.0
    robot.follow(traj, settle=15, tol=0.01)
    robot.follow(np.concatenate([planner.segment(a, b, edge_pinch.DRAG_SPEED)
                                 for a, b in zip(chain, chain[1:], strict=False)]), settle=10, tol=0.01)
    lifted = lift_off(robot, planner, d)
    robot.set_gripper(GRIPPER_OPEN, steps=5)
    if not lifted:
        return f"the hand did not rise off it after the drag ({planner.last_status})", dragged
    return "", dragged


def lift_off(robot: Robot, planner: ArmPlanner, d: np.ndarray) -> bool:
    """Raise the hand off the object it dragged along `d`: straight up, less high, up and on along the drag
    (edge_pinch.DRAG_LIFTS), else the shoulder raised (edge_pinch.SHOULDER_RAISE). At the end of a drag near the
    reach's edge the straight lift's screw motion failed: the hand stayed pressed on the book and the base,
    backing off for the rest of the drag, shoved it 6 cm on and 4 cm aside, out of the next look."""
    here = robot.tcp_pose()
    for dz, along in edge_pinch.DRAG_LIFTS:
        up = planner.plan_pose(sapien.Pose(here.p + np.array([0.0, 0.0, dz]) + along * d, here.q), rrt=False)
        if up is not None:
            robot.follow(up)
            return True
    q = robot.arm_qpos()
    q[1] -= edge_pinch.SHOULDER_RAISE  # shoulder_lift_joint: negative raises the arm
    up = planner.straight(q)
    if up is None:
        return False
    robot.follow(up)
    return True


def drag_chain(planner: ArmPlanner, poses: list[sapien.Pose]) -> tuple[list[np.ndarray], int]:
    """Arm configurations for `poses` in turn, each the IK solution nearest the one before (roll joints
    unwrapped next to it: the planner's solver gives them within +-pi, and a roll near pi came back a full
    turn away), no joint more than edge_pinch.CHAIN_JUMP from it; where none is that near, the step is halved
    (up to CHAIN_HALVINGS times: near a singularity the joints move fast for a short way). Returns the
    configurations and how many of `poses` they reach (all of them, or up to the first one missing)."""
    first = planner.ik(poses[0])
    if first is None:
        return [], 0
    chain = [first]
    for k, (before, pose) in enumerate(zip(poses, poses[1:], strict=False)):
        if not _chain_to(planner, chain, before, pose, edge_pinch.CHAIN_HALVINGS):
            return chain, k + 1
    return chain, len(poses)


def _chain_to(planner: ArmPlanner, chain: list[np.ndarray], before: sapien.Pose, pose: sapien.Pose,
              halvings: int) -> bool:
    """Append to `chain` (its last configuration at `before`) configurations reaching `pose`; False if none."""
    found = [unwrap_like(q, chain[-1]) for q in planner.iks(pose, n_init=4, seed=chain[-1])]
    best = min(found, key=lambda q: float(np.abs(q - chain[-1]).max()), default=None)
    if best is not None and float(np.abs(best - chain[-1]).max()) <= edge_pinch.CHAIN_JUMP:
        chain.append(best)
        return True
    if not halvings:
        return False
    q = np.asarray(before.q) + np.asarray(pose.q) * (1.0 if float(np.dot(before.q, pose.q)) >= 0 else -1.0)
    mid = sapien.Pose((np.asarray(before.p) + np.asarray(pose.p)) / 2, q / np.linalg.norm(q))
    return _chain_to(planner, chain, before, mid, halvings - 1) and _chain_to(planner, chain, mid, pose,
                                                                              halvings - 1)


def back_into_reach(robot: Robot, planner: ArmPlanner, cands: list[GraspCandidate],
                    steps: tuple[float, ...] = edge_pinch.BACK_STEPS) -> tuple[float, bool, list[GraspCandidate]]:
    """Back the base off, a step at a time (`steps`), until the arm reaches some pinch and its pre-grasp: a
    level hand just in front of the stand-off is too close to the shoulder. Returns metres backed,
    whether one was reached, and the candidates with that one first (near the edge of the reach IK from random
    starts finds a pose one time and not the next: the first candidate tried after it was not the one reached,
    and every one failed)."""
    backed = 0.0
    for step in steps:
        blocked = False
        if step:
            backed += back_straight(robot, step)
            blocked = bool(planner.base_touches())
            if blocked:  # backed into the furniture behind: no further
                backed -= ahead_until_clear(robot, planner)
        for k, c in enumerate(cands[:MAX_CANDIDATES]):
            pre = sapien.Pose(c.pose.p - PRE_GRASP * np.asarray(c.approach), c.pose.q)
            if planner.ik(c.pose) is not None and (q := planner.ik(pre, more=IK_MORE_STARTS)) is not None:
                return backed, True, [replace(c, pre_q=tuple(float(v) for v in q)), *cands[:k], *cands[k + 1:]]
        if blocked:
            break
    return backed, False, cands


def ahead_until_clear(robot: Robot, planner: ArmPlanner) -> float:
    """Drive the base straight ahead, edge_pinch.CLEAR_STEP at a time, while the planner sees it touching the
    scene (edge_pinch.CLEAR_MOST at most): backed into a cabinet behind it, every arm configuration collides
    there (a book pinched found no way to its carry, and was held out over the table's edge all episode).
    Returns metres driven."""
    moved = 0.0
    while moved < edge_pinch.CLEAR_MOST and planner.base_touches():
        step = back_straight(robot, edge_pinch.CLEAR_STEP, -BACK_SPEED)
        if step < 1e-3:
            break
        moved += step
    return moved


def raised_first(carry, up: ArmPlanner, hold):
    """`carry` (attempt_grasps's) for an object pinched with the torso down: the torso up first, the object
    lifted off its support rising with the hand, then `carry` with the torso-up planner `up`, which carries
    the held box too."""
    def run(robot: Robot, _low: ArmPlanner, planning_time: float) -> str:
        robot.raise_torso()
        up.attach_box(*hold.carry_box(robot), checked=hold.swings)
        return carry(robot, up, planning_time)
    return run


class EdgeHold(SeenHold):
    """The hold of a flat object pinched by its edge: the fingers' opening as `SeenHold`'s; the geometry the
    placer needs (`edge_pinch.held_edge`); carried hanging from the hand."""

    swings = True

    def __init__(self, whole: perception.CloudGrasp, cloud: np.ndarray):
        super().__init__(whole)
        self.cloud = cloud

    def closed(self, robot: Robot) -> None:
        super().closed(robot)
        w = self.whole
        self.hand = {**edge_pinch.held_edge(robot.tcp_pose(), self.cloud, w.top, w.bottom),
                     "in_hand": self.hand["in_hand"], "in_hand_q": self.hand["in_hand_q"]}

    def slide_off(self, robot: Robot) -> float:
        """No straight lift after the pinch (a level hand lifted off a top has its elbow near its limit): the
        base backs straight away until the object is off its support, held level as a lift would have held it
        (sliding a book over its top is how it got to the edge). Returns metres backed."""
        return back_straight(robot, self.hand["depth"] + edge_pinch.SLIDE_CLEAR, BACK_SPEED)

    def carry(self, robot: Robot, planner: ArmPlanner, planning_time: float) -> str:
        """Turned to hang from the hand pointing down (`edge_pinch.hang_yaws`), at one of the hand-down carry
        spots: a level hand near the body is out of Fetch's reach, and one held far out would sweep the
        furniture on the way; hanging, the fingers hold its weight by friction alone, with no lever. Where no
        way there is found, the base backs off (edge_pinch.CARRY_BACK) and it is tried once more: a 29 cm book
        pinched at a table's edge, checked hanging against the table, found none, and was held out over the
        edge for the whole episode."""
        held = robot.cache["held_geometry"]
        for back in (0.0, edge_pinch.CARRY_BACK):
            if back:
                held["carry_backed_m"] = round(back_straight(robot, back, BACK_SPEED), 3)
            if planner.base_touches():
                held.setdefault("carry_ahead_m", []).append(round(ahead_until_clear(robot, planner), 3))
            goals = self._hang_goals(robot, planner)
            # straight joint-space moves first: a planned path's detours swing the object round on its pinch
            for rrt in (False, True):
                for q in goals:
                    if move_arm_to(robot, planner, q, planning_time, use_attach=True, rrt=rrt, speed=CARRY_SPEED):
                        held["carry_arm"] = [float(v) for v in robot.arm_target]
                        return "hanging" if not rrt else "hanging, planned"
        return "held where it was lifted"

    def _hang_goals(self, robot: Robot, planner: ArmPlanner) -> list[np.ndarray]:
        """Arm configurations at the hand-down carry spots from where the base stands, the hand pointing down
        or turned about the pinch so that the object hangs in line under it (`edge_pinch.in_line_tilt`),
        those on whose straight way there the hand's twist levers the object least about the pinch first
        (`held_geometry`'s `pivot_load`: the least of them)."""
        b = robot.base_pose()
        c, s = math.cos(b.yaw), math.sin(b.yaw)
        yaws = edge_pinch.hang_yaws(robot.tcp_pose(), b.yaw)
        in_line = edge_pinch.in_line_tilt(self.offset.p)
        tilts = (in_line, 0.0) if abs(in_line) > IN_LINE_MIN else (0.0,)
        goals = [q for fwd, left, z in down_carry_spots(float(robot.tcp_pose().p[2])) for cy in yaws for t in tilts
                 for q in [q for q in planner.iks(top_down(b.x + fwd * c - left * s, b.y + fwd * s + left * c, z, cy,
                                                           tilt=t))
                           if planner.reach(q) <= CARRY_REACH][:CARRY_IKS]]
        here = robot.arm_qpos()
        loads = [edge_pinch.worst_pivot_load(planner.fk, here, q, self.offset.p) for q in goals]
        robot.cache["held_geometry"]["pivot_load"] = round(min(loads), 2) if loads else None
        return [goals[k] for _, k in sorted(zip(loads, range(len(goals)), strict=True))]
