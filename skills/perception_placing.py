"""Placer `perception` (the default): put the held object on the surface the selected receptacle image
shows, found in a fresh head-camera view.

Steps:
1. The selected image (skills/camera.py): depth -> points; the upward-facing points of the segment the
   sighting points at (else of the image centre's surroundings) give the expected receptacle point.
2. Approach the stand-off in front of the furniture under it (the map: skills/approach.py).
3. Re-observe: the arm stays in the carry pose (its points filtered out), the head looks at the expected
   point and 0.3 m to either side of it (the hand hides the middle of a view); the large horizontal plane
   near it, over the map's footprint of that furniture, nearest the height the image shows it at, is the
   surface (a plate lying on it is a large plane too); a free spot on it (seen plane all around the held
   object's footprint, its rectangle or, for a round object, its disk; no point above the plane there; within
   the arm's reach; skills/perception.py).
4. Lower the object straight down above the spot until its bottom (known from the grasp: how far below the
   hand the object's bottom hung) is just above the plane, open, lift the hand, back to the carry pose. An
   object pinched by its edge (a book, skills/edge_pinch.py) is turned level above the receptacle's edge
   facing the robot and put down with the held part over that edge; the hand withdraws level before it rises.
5. The placer's own check: a look at the spot shows something standing there on the plane.

Whether the right object rests on the right receptacle is scored afterwards (worlds/scoring.py).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
import sapien

from plugins.roles.mapping import map_of
from plugins.roles.skills import Sighting
from plugins.types import SkillResult
from skills import edge_pinch, perception
from skills.approach import furniture_under, reachable_on_top, shoulder_xy, standoff_plan, surface_over, top_down
from skills.camera import ViewError, load_view, look_at
from skills.grasping import (
    BESIDE_HAND,
    CARRY_SPEED,
    ROLLED,
    approach_entity,
    beside_hand,
    carry_goal,
    closing_yaw,
    move_arm_to,
)
from skills.motion import ArmPlanner
from skills.navigation import DriveParams, back_straight, back_while, floor_plan
from skills.perception_grasping import HELD_OPENING, arm_out_of_view
from skills.robot import CARRY_ARM, GRIPPER_OPEN, Robot, robot_for, unwrap_like
from worlds.fetch import FINGER_TIP, STANDOFF

DROP = 0.01  # object bottom this far above the plane at the release pose (the hand goes on down to contact)
GUARD = 0.03  # metres the hand may go on below the release pose until it meets the surface
LAG = 0.01  # metres the hand may trail its commanded height before that counts as contact
STALL = 0.3  # ... while it goes down less than this share of the commanded step: it stopped there
CONTACT_ABOVE = 0.03  # metres above the release pose where contact is felt for at the earliest
STEP_DOWN = 0.003  # metres per control step the hand is lowered at
ABOVE = 0.10  # the hand comes down from this far above the release pose
ABOVE_LOW = 0.04  # or from this far, where it cannot get as high
MAX_REACH = 0.85  # metres from the shoulder to a spot
FRONT_SHARE = 0.15  # a pointed segment with fewer of its points facing up is seen from the front
TOP_NEAR = 0.8  # metres: how far from the front's middle its top may reach (a deep counter's)
LEAN_ASIDE = 0.4  # radians: a leaning hand also puts down turned this far to either side of the reach
OBSTACLE_MARGIN = 0.05  # metres beyond the furniture's footprint where seen points still count as obstacles
OVERHANG = 0.3  # share of the held object's footprint that may reach past the surface, where nothing else fits
HANG_OVERHANG = 0.2  # ... for an object let fall flat from hanging (its landing is less sure than a put-down's;
# a 29 cm book on a 48 cm washing machine top beside a banana had 1 cm too little room with none)
LEAN_REACH = 0.75  # metres from the shoulder: where spots for an object held by a leaning hand are tried first
# spots tried, nearest the shoulder first, at least 6 cm apart: a large cereal box hanging 30 cm under a hand
# pointing down at 1.22 m had no IK over the first 4 of a washing machine's free spots, and over the 9th and
# 10th it had; a spot with no IK costs a few milliseconds
SPOTS = 10
LOOK_ASIDE = 0.3  # metres beside the expected point the head also looks at
HIGH_HAND = 1.30  # metres: a hand pointing down above this also tries leaned releases (leaned_high)
HIGH_TILT = 0.45  # radians of that lean
# metres the base backs after a put-down before the arm folds in: a cereal box 27 cm tall, seen standing on a
# washing machine, was flung off it by the move to the carry pose, whose hand is 0.28 m ahead at 1.2 m
BACK_AFTER_PLACING = 0.2
ARM_CLEAR_BACK = 0.2  # metres the base may back to take the carrying arm off the furniture before planning
SURFACE_ABOVE = 0.04  # metres above the height the selected image shows the surface at that it is looked for
# ... where that height is a front's top edge (front_top) or the map's top over what the image shows
# (top_over): the top may lie higher (a 1.10 m shelf's, seen from its side, 4.3 cm higher; the board under it
# was taken for the surface; a counter's slab seen end-on from 3 m, 10 cm over the edge of its front; a
# 1.17 m shelf top, above every exploration camera, which the map had 4.8 cm low: the head camera, raised,
# sees it now, and what it sees beats the map)
FRONT_TOP_ABOVE = 0.13
HELD_CLEAR = 0.04  # metres between the front of a held object hanging below the top and the furniture's edge
LIFT_SHARES = (1.0, 0.75, 0.5, 0.25)  # of the rise that clears the top: tried in turn
EDGE_SPARE_RISES = (0.01, 0.02)  # metres above the release pose an object held by its edge may be let go from
CENTRE_TOL = 0.003  # metres off the middle of a let-go edge-held object's thickness the open hand may stay
LEAVE_RISES = (0.05, 0.03)  # metres: the shorter straight rises tried after a release where ABOVE is out of reach
DEFAULT_HELD = {"below_tcp": 0.06, "radius": 0.05, "height": 0.08}  # when the grasper left no geometry
MIN_BOX = 0.03  # metres: the planner's box for an object held by its edge is no thinner (as the grasper's)


def on_footprint(points: np.ndarray, footprint, margin: float = 0.01) -> np.ndarray:
    """Which points (... x 3) lie over a map footprint (x0, y0, x1, y1), `margin` inside its edge."""
    x0, y0, x1, y1 = footprint
    with np.errstate(invalid="ignore"):
        return ((points[..., 0] > x0 + margin) & (points[..., 0] < x1 - margin)
                & (points[..., 1] > y0 + margin) & (points[..., 1] < y1 - margin))


def receptacle_plane(points: np.ndarray, normals: np.ndarray, footprint, expected, front: bool = False):
    """The receptacle's surface in a fresh view (`perception.support_plane`, or None): over the map's
    footprint of it, the large plane nearest the height the selected image shows (`expected`), at most
    SURFACE_ABOVE higher; FRONT_TOP_ABOVE where the image did not show the top itself (`front`: that height is
    a front's top edge, or the map's top over a board seen inside the furniture)."""
    on_it = on_footprint(points, footprint)
    return perception.support_plane(np.where(on_it[..., None], points, np.nan), normals, expected[:2],
                                    max_z=float(expected[2]) + (FRONT_TOP_ABOVE if front else SURFACE_ABOVE),
                                    prefer_z=float(expected[2]))


def expected_surface_point(view, labels: np.ndarray, pixel) -> np.ndarray | None:
    """The receptacle point a sighting shows: the upward-facing points (above the floor) of the pointed
    segment; for a segment seen mostly from the front (a washing machine's door, where a user points), the
    top just above it in the image; else the highest surface within the central fifth of the image; their
    median."""
    pts, nrm = view.points, view.normals
    with np.errstate(invalid="ignore"):
        up = np.isfinite(pts).all(-1) & (nrm[..., 2] > perception.UP) & (pts[..., 2] > 0.15)
    h, w = labels.shape
    vv, uu = np.mgrid[0:h, 0:w]
    if pixel is not None and 0 <= pixel[1] < h and 0 <= pixel[0] < w and labels[pixel[1], pixel[0]] > 0:
        seg = (labels == labels[pixel[1], pixel[0]]) & np.isfinite(pts).all(-1)
        mask = up & seg
        if mask.sum() >= max(20, FRONT_SHARE * seg.sum()):
            return np.median(pts[mask], axis=0)
        top = top_above(pts, up, seg, uu, vv)
        if top is not None:
            return top
        if mask.sum() >= 20:
            return np.median(pts[mask], axis=0)
        # what is around the pixel counts only near the pointed segment: a counter seen end-on from 3 m, its
        # top hidden, took a box on a washing machine 1.2 m beyond it (in the same part of the image) for it
        with np.errstate(invalid="ignore"):
            up &= np.linalg.norm(pts[..., :2] - np.median(pts[seg], axis=0)[:2], axis=-1) < TOP_NEAR
    cu, cv = (pixel if pixel is not None else ((w - 1) / 2, (h - 1) / 2))
    for frac in (0.1, 0.2, 0.35):
        mask = up & (np.abs(uu - cu) < frac * w) & (np.abs(vv - cv) < frac * h)
        if mask.sum() >= 50:
            sel = pts[mask]
            top = np.percentile(sel[:, 2], 90)  # the highest surface there: a top, not the floor around it
            return np.median(sel[np.abs(sel[:, 2] - top) < 0.03], axis=0)
    return None


FACE_DEPTH = 0.03  # metres off the pointed point's vertical plane that points still count as its face
FACE_IN = 0.05  # metres behind a front's top edge that the top's point is put (over the footprint)
FACE_NEAR = 0.5  # metres from the pointed point (horizontally) that the face's other points may be
FACE_FACING = 0.9  # cosine between their normals and the pointed point's: the same face


def front_top(view, pixel) -> np.ndarray | None:
    """Where a user pointed at the front of a piece of furniture whose top the image does not show (a shelf
    or cabinet as tall as the camera, seen from below its top: the pointed segment is its back panel, a door,
    or nothing): the top edge of the vertical face at the pixel, up the pixel's column and its neighbours as far
    as the points stay on that face's plane, or the highest points on that plane facing the same way within
    FACE_NEAR, put FACE_IN behind the edge. None when the pixel is not on a vertical face."""
    pts, nrm = view.points, view.normals
    h, w = pts.shape[:2]
    if pixel is None or not (0 <= pixel[1] < h and 0 <= pixel[0] < w):
        return None
    p0, n0 = pts[pixel[1], pixel[0]], nrm[pixel[1], pixel[0]]
    if not (np.isfinite(p0).all() and np.isfinite(n0).all()) or abs(float(n0[2])) > 1.0 - perception.UP:
        return None
    out = np.array([n0[0], n0[1], 0.0]) / max(float(np.hypot(n0[0], n0[1])), 1e-9)  # towards the camera
    cols = slice(max(pixel[0] - 3, 0), min(pixel[0] + 4, w))
    column = pts[: pixel[1] + 1, cols]  # rows above the pixel (and its own)
    with np.errstate(invalid="ignore"):
        on_face = np.isfinite(column).all(-1) & (np.abs((column - p0) @ out) < FACE_DEPTH)
    # from the pixel up, the rows whose points are on the face, until the first row with none
    rows = on_face.any(1)[::-1]
    run = int(np.argmin(rows)) if not rows.all() else len(rows)
    face = column[::-1][:run][on_face[::-1][:run]]
    if not len(face):
        return None
    top = face[np.argmax(face[:, 2])]
    # ... or elsewhere on that face, near the pixel: a shelf's side panel seen at a slant, pointed near its
    # front edge, whose column above runs into the open front (the view inside went on from 0.9 m)
    with np.errstate(invalid="ignore"):
        same = (np.isfinite(pts).all(-1) & (np.abs((pts - p0) @ out) < FACE_DEPTH) & (nrm @ out > FACE_FACING)
                & (np.linalg.norm(pts[..., :2] - p0[:2], axis=-1) < FACE_NEAR))
    if same.sum() >= 20:
        z = pts[same][:, 2]
        high = pts[same][z >= np.percentile(z, 99)]
        if float(np.median(high[:, 2])) > top[2]:
            top = np.median(high, axis=0)
    return np.array([top[0] - FACE_IN * out[0], top[1] - FACE_IN * out[1], top[2]])


def top_above(pts: np.ndarray, up: np.ndarray, seg: np.ndarray, uu: np.ndarray, vv: np.ndarray) -> np.ndarray | None:
    """The top of what segment `seg` is the front of: among the upward-facing points over the segment's
    columns, from as far above it in the image as it is tall down to its bottom, within TOP_NEAR of it
    horizontally and above its middle, the 2 cm height band holding most points (a top, not a ledge or an
    object standing on it); their median. None if too few."""
    vs, us = np.nonzero(seg)
    if not len(vs):
        return None
    centre = np.median(pts[seg], axis=0)
    region = up & (uu >= us.min()) & (uu <= us.max()) & (vv >= 2 * vs.min() - vs.max()) & (vv <= vs.max())
    with np.errstate(invalid="ignore"):
        region &= (np.linalg.norm(pts[..., :2] - centre[:2], axis=-1) < TOP_NEAR) & (pts[..., 2] > centre[2])
    cand = pts[region]
    if len(cand) < 50:
        return None
    bands = np.floor(cand[:, 2] / 0.02)
    values, counts = np.unique(bands, return_counts=True)
    best = values[np.argmax(counts)]
    return np.median(cand[np.abs(bands - best) <= 1], axis=0)


class PerceptionPlacer:
    """`perception`: see the module docstring. Config: `cache_dir`, `planning_time`, `slow_planning_time`
    (RRT's budget for one more try of the first pose it missed: `_at_standoff`), `drive`,
    `selected_view` (default true: the selected receptacle image's points join the live views')."""

    name = "perception"

    def __init__(self, config: dict | None = None):
        config = config or {}
        self.cache_dir = config.get("cache_dir")
        self.selected_view = bool(config.get("selected_view", True))
        self.planning_time = float(config.get("planning_time", 1.0))
        self.slow_planning_time = float(config.get("slow_planning_time", 4.0))
        self.drive = DriveParams.from_dict(config.get("drive", {}))

    def place(self, world, receptacle: Sighting) -> SkillResult:
        t0 = time.perf_counter()
        robot = robot_for(world)
        steps0 = robot.steps
        detail: dict = {"placer": self.name, "image": receptacle.image.image_id}
        if robot.held is None:
            return SkillResult(False, "nothing is held", detail)
        if not robot.held.kinematic and robot.gripper_opening() <= HELD_OPENING:
            return SkillResult(False, "the hand closed on nothing: the object was lost on the way", detail)
        held = robot.cache.get("held_geometry", DEFAULT_HELD)
        detail["held"] = {k: round(v, 3) for k, v in held.items() if isinstance(v, float)}
        try:
            view = load_view(receptacle, world)
        except ViewError as exc:
            return SkillResult(False, f"selected image unreadable: {exc}", detail)
        expected = expected_surface_point(view, view.labels(), receptacle.pixel)
        up = np.array([0.0, 0.0, 0.05])
        rec_id = None if expected is None else furniture_under(map_of(world), expected + up)
        if rec_id is None:
            # no surface, or what the image shows as one is not a top (a shelf's inner board, seen through its
            # open front; the floor beside a cabinet's door): the top edge of the front the user pointed at
            edge = front_top(view, receptacle.pixel)
            # its top may lie up to FRONT_TOP_ABOVE over the front's edge (a counter's slab over its doors)
            under = None if edge is None else furniture_under(map_of(world), edge + (0.0, 0.0, FRONT_TOP_ABOVE))
            if edge is not None and (under is not None or expected is None):
                expected, rec_id = edge, under
                detail["front_top"] = True
        if expected is None:
            return SkillResult(False, "no horizontal surface in the selected image", detail)
        if rec_id is None and (over := surface_over(map_of(world), expected)) is not None:
            # what the image shows lies inside a piece of furniture (a shelf's inner board, pointed at from
            # afar): the top over it, the one the robot reaches from above
            expected, rec_id = np.array([expected[0], expected[1], over.top_height]), over.id
            detail["top_over"] = True
        detail["expected"] = [round(float(v), 3) for v in expected]
        if rec_id is None:
            return SkillResult(False, "no furniture under the surface seen in the selected image", detail)
        robot.raise_torso()
        standoff = held_standoff(robot, held, float(expected[2]))
        if standoff > STANDOFF:
            detail["standoff_m"] = round(standoff, 3)
        planner = ArmPlanner(robot, self.cache_dir)
        ended = None  # a stand-off's result once it put the object down or let go: no further stand-off then
        why: list[str] = []  # each other stand-off's reason, in order: the first is usually the real one
        robot_map = map_of(world)
        aim = reachable_on_top(robot_map, rec_id, (float(expected[0]), float(expected[1])), standoff_plan(robot_map),
                               floor_plan(world), standoff)
        point = np.array([aim[0], aim[1], expected[2]])
        if aim != (float(expected[0]), float(expected[1])):
            detail["moved_in_to"] = [round(aim[0], 3), round(aim[1], 3)]  # what was pointed at is out of reach
        for choice in range(2):
            detail.pop("reason", None)
            free = detail.pop("free_out_of_reach", None)
            if free is not None:
                # the free part of the top was out of reach from there (a crowded near half, a long top seen
                # end-on): the best stand-off for that part instead of the next one for the expected point
                point = np.array([free[0], free[1], expected[2]])
                detail["to_free_part"] = free
            fail = approach_entity(world, robot, rec_id, (float(point[0]), float(point[1])), detail,
                                   self.drive, 0 if free is not None else choice, standoff)
            if fail is not None:
                why.append(fail.reason)
                continue  # the next stand-off (a base stopped short in a corner may get to another one)
            result = self._at_standoff(world, robot, planner, point, held, detail, rec_id, view,
                                       standoff - STANDOFF)
            if result is not None and (result.success or "released" in detail):
                ended = result
                break
            why.append(result.reason if result is not None
                       else detail.get("reason", "could not put the object down"))
        detail.update(planner.stats(), env_steps=robot.steps - steps0, wall_s=round(time.perf_counter() - t0, 3))
        if ended is not None:
            return SkillResult(ended.success, ended.reason, detail)
        detail["standoff_reasons"] = why
        return SkillResult(False, "; then: ".join(why), detail)

    def _at_standoff(self, world, robot: Robot, planner: ArmPlanner, expected, held: dict, detail: dict,
                     rec_id: str, selected=None, creep_in: float = 0.0):
        xy = (float(expected[0]), float(expected[1]))
        planner.set_scene(world, xy, objects=False)
        size, box_offset = held_box(robot, held)
        planner.attach_box(size, box_offset, checked=bool(held.get("edge")))
        touched = planner.touches_scene()
        if touched:
            # the carrying arm reaches over the furniture's edge as the base stands (a leaning hand's upper arm
            # at a 1.17 m shelf): every plan from there fails at its start, so the base backs off until clear
            detail["arm_touched"] = touched
            backed = back_while(robot, lambda: bool(planner.touches_scene()), ARM_CLEAR_BACK)
            detail["backed_clear_m"] = round(backed, 3)
        # The arm stays in the carry pose: every move aside that was tried (the grasper's look pose, slowly;
        # a level shift of the hand) dropped objects. The hand hides the middle of the view, so the head looks
        # at the expected point and beside it, and the views' points are taken together (the hand and what it
        # holds filtered out: camera.drop_self).
        if not robot.held.kinematic and robot.gripper_opening() <= HELD_OPENING:
            return SkillResult(False, "the hand closed on nothing: the object was lost on the way", detail)
        yaw = robot.base_pose().yaw
        side = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
        views = [look_at(robot, np.asarray(expected) + k * LOOK_ASIDE * side) for k in (0, 1, -1)]
        detail["view"] = {"camera": [round(float(v), 3) for v in views[0].camera_pose[:3]],
                          "head": [round(float(v), 3) for v in robot.qpos()[robot.head_idx]]}
        # Stacked as points (the geometry is per point). The selected image joins them when its wide view is
        # held up beside the hand's (a plate held by its rim hangs in front of the head camera and hid the
        # surface where it was to go): it shows the surface without the robot in it.
        stack = views + ([selected] if selected is not None and self.selected_view else [])
        points = np.concatenate([v.points.reshape(-1, 1, 3) for v in stack])
        normals = np.concatenate([v.normals.reshape(-1, 1, 3) for v in stack])
        # the surface is looked for on the receptacle the map has there, at about the height the image shows:
        # the highest plane around may be a neighbour's top (a counter beside a washing machine)
        plane = receptacle_plane(points, normals, map_of(world).receptacle(rec_id).footprint, expected,
                                 bool(detail.get("front_top") or detail.get("top_over")))
        if plane is None:
            move_arm_to(robot, planner, carry_goal(robot, planner), self.planning_time, use_attach=True)
            return SkillResult(False, "no horizontal surface seen near the receptacle", detail)
        if held.get("edge"):  # pinched by its edge (a book): put down with that edge over the surface's edge
            return self._edge_put_down(world, robot, planner, plane, points, held, detail, rec_id, size, box_offset)
        # an object put down by a hand pointing down can be turned to fit (its footprint's rectangle); one held
        # by a leaning hand lies the way the lean goes (the rectangle turned with the reach's direction)
        shaped = "length" in held and "yaw_in_hand" in held and "round_radius" not in held
        shoulder = shoulder_xy(robot)

        def spots_within(max_reach: float) -> tuple[list, float]:
            # where no spot holds all of it, one where its edge may reach past the top's edge: a plate held by
            # its rim is wider than many a nightstand's free space
            for overhang in (0.0, OVERHANG):
                # a round object's disk (its rectangle's corners need room it does not take)
                found = perception.free_spots(plane, points, held.get("round_radius", held["radius"]),
                                              shoulder, max_reach,
                                              footprint=(held["length"], held["width"]) if shaped else None,
                                              yaw_of=leaning_yaws(held, shoulder) if shaped else None,
                                              overhang=overhang)
                if found:
                    break
            return found, overhang

        # an object held beside the hand (a bowl by its rim) is put down with the hand on its near side
        spots, overhang = spots_within(MAX_REACH + beside_hand(held))
        detail["surface"] = {"z": round(plane.z, 3), "points": len(plane.xy), "free_cells": len(spots),
                             "overhang": overhang}
        if not spots:
            anywhere, _ = spots_within(math.inf)
            if anywhere:
                detail["free_out_of_reach"] = [round(anywhere[0][0], 3), round(anywhere[0][1], 3)]
            move_arm_to(robot, planner, carry_goal(robot, planner), self.planning_time, use_attach=True)
            return SkillResult(False, "no free spot seen on the surface within reach", detail)
        # obstacles for the arm: the points standing above the plane over the furniture (the map holds the
        # furniture and walls around it), as small boxes on a coarse grid. Beside it they were the robot's own
        # hand and held object where the self-filter missed them, in the air where the arm had to pass: RRT found
        # no way to a shelf top beside a wall
        seen = above_plane_boxes(points, plane, xy, footprint=map_of(world).receptacle(rec_id).footprint)
        planner.set_scene(world, xy, objects=False, seen=seen)
        planner.attach_box(size, box_offset)
        detail["seen_self"] = planner.forget_touching([name for name, _, _ in seen])
        yaw0 = closing_yaw(robot)
        if abs(float(held.get("tilt", 0.0))) > 0.1:  # a leaning hand gets to spots far out, not near the base
            spots = sorted(spots, key=lambda s: abs(s[2] - LEAN_REACH))
        tries = []  # (spot, its index, reach, a release pose), in the order they are tried
        for k, (x, y, reach, yaw) in enumerate(perception.spread(spots, SPOTS)):
            z = plane.z + DROP + held["below_tcp"]
            upright = release_poses(held, (x, y, z), yaw0, shoulder_xy(robot), yaw)
            tries += [((x, y), k, reach, r) for r in upright + leaned_high(upright, held, shoulder_xy(robot))]
        detail["lifted_first_m"] = lift_over(robot, planner, held, plane.z)
        if creep_in > 0.0 and clears_top(robot, held, plane.z):
            # the stand-off was further out for the object hanging below the top: in again, over the top now,
            # so the reach is the usual one (the kettle's release over the 1.17 m shelf had no IK 5 cm further)
            detail["crept_in_m"] = round(back_straight(robot, creep_in, -0.1), 3)
        result = self._put_down_first(world, robot, planner, plane, held, tries, detail)
        if result is None:
            move_arm_to(robot, planner, carry_goal(robot, planner), self.planning_time, use_attach=True)
        return result

    def _put_down_first(self, world, robot: Robot, planner: ArmPlanner, plane, held: dict, tries: list,
                        detail: dict) -> SkillResult | None:
        """`_put_down` at the first of `tries` ((spot, its index, reach, release pose)) with a path above it
        (`plans_in_turn`); None while the object is still held (the arm where the last try left it)."""
        plans = plans_in_turn(tries, lambda t, budget: self._path_above(planner, t[3], budget),
                              lambda: planner.last_status.startswith("RRT Failed"), self.planning_time,
                              self.slow_planning_time)
        for (spot, k, reach, release), traj, slow in plans:
            if traj is None:
                detail["reason"] = f"no path above a free spot ({planner.last_status})"
                continue
            if slow:
                detail["slow_plan"] = True
            result = self._put_down(world, robot, planner, plane, held, spot, release, traj, detail)
            if result is not None:
                detail.update(spot=[round(spot[0], 3), round(spot[1], 3), k], reach=round(reach, 3))
                return result
        return None

    def _edge_put_down(self, world, robot: Robot, planner: ArmPlanner, plane, points: np.ndarray, held: dict,
                       detail: dict, rec_id: str, size, box_offset):
        """Put down an object held by its edge (skills/edge_pinch.py): level, square to the surface's edge
        facing the robot (the map's footprint), that edge of the object just past it, on a free stretch; where
        none is found or reached, hanging (`_hanging_put_down`)."""
        footprint = map_of(world).receptacle(rec_id).footprint
        shoulder = shoulder_xy(robot)
        n, e = edge_pinch.facing_edge(footprint, shoulder)
        torso_up = planner

        poses, clear = edge_pinch.free_put_down_poses(held, n, e, np.asarray(shoulder), plane.z, points, footprint)
        detail["surface"] = {"z": round(plane.z, 3), "points": len(plane.xy), "edge_spots": len(poses),
                             "clear": clear}
        result = self._edge_spots(world, robot, planner, plane, points, held, detail, poses, size, box_offset,
                                  footprint)
        if result is None and poses and plane.z < edge_pinch.LOW_TOP:
            # a low top (a 0.45 m coffee table): the level hand gets over its edge with the torso down
            move_arm_to(robot, planner, carry_goal(robot, planner), self.planning_time, use_attach=True)
            robot.raise_torso(edge_pinch.TORSO_LOW)
            planner = ArmPlanner(robot, self.cache_dir, torso=edge_pinch.TORSO_LOW)
            detail["torso_low"] = True
            result = self._edge_spots(world, robot, planner, plane, points, held, detail, poses, size,
                                      box_offset, footprint)
        if result is None:
            move_arm_to(robot, planner, carry_goal(robot, planner), self.planning_time, use_attach=True)
        robot.raise_torso()  # a no-op but after a low top's put-down; the arm is folded in by then
        if result is not None:
            return result
        level_why = detail.get("reason", "no free stretch of the surface's edge seen to put it down on")
        detail["level_put_down"] = level_why
        result = self._hanging_put_down(world, robot, torso_up, plane, points, held, detail, footprint, size,
                                        box_offset)
        if result is not None:
            return result
        detail["reason"] = f"{level_why}; hanging: {detail.get('reason', 'no free spot for it to fall on')}"
        return None

    def _hanging_put_down(self, world, robot: Robot, planner: ArmPlanner, plane, points: np.ndarray, held: dict,
                          detail: dict, footprint, size, box_offset) -> SkillResult | None:
        """Where no level put-down over the surface's edge is found (the edge is taken up, or the level hand
        does not get over it): the object hanging from the hand, leaning, is set down on its lower edge at one
        end of a free spot as large as it is and let go, to fall flat over the spot (edge_pinch.hanging_release).
        A SkillResult once let go, None while it is still held."""
        depth, span = held["depth"], held["span"]
        spots, overhang = hanging_spots(plane, points, held, shoulder_xy(robot))
        detail["hanging_spots"] = len(spots)
        if overhang and spots:
            detail["hanging_overhang"] = overhang
        detail.pop("reason", None)
        if not spots:
            return None
        xy = (float(spots[0][0]), float(spots[0][1]))
        seen = above_plane_boxes(points, plane, xy, footprint=footprint)
        planner.set_scene(world, xy, objects=False, seen=seen)
        planner.attach_box(size, box_offset, checked=True)
        planner.forget_touching([name for name, _, _ in seen])
        tries = []
        for k, (x, y, reach, yaw) in enumerate(perception.spread(spots, SPOTS)):
            for fall in (yaw, yaw + math.pi):  # it lies from its lower edge at one end of the spot to the other
                f = np.array([math.cos(fall), math.sin(fall)])
                edge = np.array([x, y]) - f * depth / 2
                tries.append(((x, y), k, reach, edge_pinch.hanging_release(size, box_offset, edge, plane.z,
                                                                           fall + math.pi, edge_pinch.HANG_LEAN)))
        # as it may stand a while before it falls: its height is its depth
        lying_down = {**held, "edge": False, "height": depth, "radius": 0.5 * max(depth, span)}
        result = self._put_down_first(world, robot, planner, plane, lying_down, tries, detail)
        if result is None:
            move_arm_to(robot, planner, carry_goal(robot, planner), self.planning_time, use_attach=True)
        else:
            detail["hanging"] = True
        return result

    def _edge_spots(self, world, robot: Robot, planner: ArmPlanner, plane, points: np.ndarray, held: dict,
                    detail: dict, poses, size, box_offset, footprint) -> SkillResult | None:
        """`_edge_put_down` at `poses` (edge_pinch.put_down_poses's) in turn: a SkillResult once the object was
        let go, None while it is still held (the arm where the last try left it)."""
        if poses:
            xy = tuple(float(v) for v in poses[0][1])
            seen = above_plane_boxes(points, plane, xy, footprint=footprint)
            planner.set_scene(world, xy, objects=False, seen=seen)
            planner.attach_box(size, box_offset, checked=True)
            detail["seen_self"] = planner.forget_touching([name for name, _, _ in seen])
            detail["lifted_first_m"] = lift_over(robot, planner, held, plane.z)
            # a level hand just in front of the stand-off is too close to the shoulder (as for the pinch)
            backed = 0.0
            for step in edge_pinch.BACK_STEPS:
                if step:
                    backed += back_straight(robot, step)
                if any(planner.ik(sapien.Pose(r.p + np.array([0.0, 0.0, edge_pinch.LEVEL_RISES[-1]]), r.q))
                       is not None for r, _ in poses[:3]):
                    break
            detail["backed_clear_m"] = round(backed, 3)
        for k, (release, centre) in enumerate(poses[:SPOTS]):
            traj = level_above(planner, release, held)
            if traj is None:
                detail["reason"] = f"no straight move above a free stretch of the edge ({planner.last_status})"
                continue
            result = self._put_down(world, robot, planner, plane, held, (float(centre[0]), float(centre[1])),
                                    release, traj, detail)
            if result is not None:
                detail.update(spot=[round(float(centre[0]), 3), round(float(centre[1]), 3), k])
                return result
        return None

    def _path_above(self, planner: ArmPlanner, release: sapien.Pose, planning_time: float):
        """A path to ABOVE the release pose; where the hand cannot get that high (a kettle held by its knob over
        a shelf top at 1.17 m), to just above it. None when neither was found."""
        for rise in (ABOVE, ABOVE_LOW):
            above = sapien.Pose(release.p + np.array([0.0, 0.0, rise]), release.q)
            traj = planner.plan_pose(above, use_attach=True, planning_time=planning_time)
            if traj is not None or not planner.last_status.startswith("IK"):
                return traj
        return None

    def _put_down(self, world, robot: Robot, planner: ArmPlanner, plane, held: dict, spot, release: sapien.Pose,
                  traj, detail: dict) -> SkillResult | None:
        """Follow `traj` above the release pose (the object's centre over `spot`), lower the object until it
        meets the surface, let go, lift the hand and look. None (still holding it) when there is no straight
        way down from there."""
        robot.follow(traj)
        lowered = lower_until_contact(robot, planner, release, EDGE_SPARE_RISES if held.get("edge") else ())
        if lowered is None:  # no straight way down from here: opening here would drop it from on high
            detail["reason"] = f"no straight move down to the release pose ({planner.last_status})"
            return None
        detail["lowered_past_m"] = lowered
        middle = plane.z + held["height"] / 2  # of an edge-held object's thickness, as it will lie
        if held.get("edge") and lowered < -CENTRE_TOL and not withdraws_down(planner, robot.tcp_pose(), held,
                                                                            middle):
            # let go this high, the object's edge would lie on the open lower finger all the way back
            detail["reason"] = "let go above the release pose, no straight move down and back from there"
            return None
        detail["release_error_m"] = round(float(np.linalg.norm(robot.tcp_pose().p - release.p)), 4)
        let_go_at = robot.tcp_pose().p[:2].copy()  # the object lies under the hand, wherever the spot was
        robot.set_gripper(GRIPPER_OPEN, steps=12)  # and let it land before the hand moves
        robot.release()
        robot.cache.pop("held_geometry", None)
        detail["released"] = True
        if held.get("edge"):
            release, detail["centred_m"] = centre_open_hand(robot, planner, middle)
            release, detail["withdrawn"] = withdraw_level(robot, planner, release, held, middle)
        up = way_up(planner, release, held)
        detail["hand_up"] = up is not None
        robot.follow(up if up is not None else np.array([robot.arm_target]))
        seen = self._seen_at(world, robot, planner, plane, spot, held, let_go_at)
        detail["seen_on_surface"] = seen
        detail["backed_m"] = round(back_straight(robot, BACK_AFTER_PLACING), 3)
        move_arm_to(robot, planner, CARRY_ARM, 0.3)
        return SkillResult(seen, "" if seen else "the object is not seen on the surface after release", detail)

    def _seen_at(self, world, robot: Robot, planner: ArmPlanner, plane, spot, held: dict,
                 let_go_at=None) -> bool:
        """Look at the spot: enough points standing on the plane there (the object, released)."""
        robot.step(n=10)  # let it settle
        # what was just put down is where the arm must not go now (a move to the look pose swept a candle
        # off a nightstand): a box over the spot and where the hand let go (the hand may have ended up to
        # 15 cm from the spot; a box over the spot alone let the arm sweep a bottle off a dresser)
        r, h = held["radius"], held["height"]
        xy = np.array([spot[:2], spot[:2] if let_go_at is None else let_go_at[:2]], dtype=np.float64)
        lo, hi = xy.min(0) - r - 0.01, xy.max(0) + r + 0.01
        planner.set_scene(world, spot, objects=False,
                          seen=[("placed", [float(hi[0] - lo[0]), float(hi[1] - lo[1]), h + 0.02],
                                 sapien.Pose([float(lo[0] + hi[0]) / 2, float(lo[1] + hi[1]) / 2,
                                              plane.z + h / 2 + 0.01]))])
        if arm_out_of_view(robot, planner, 0.5):
            # the hand stayed over the spot, and the robot's view of itself (camera.drop_self) would hide
            # what stands just below it: up and out of the way first
            here = robot.tcp_pose()
            up = planner.plan_pose(sapien.Pose(here.p + np.array([0.0, 0.0, 0.15]), here.q), rrt=False)
            if up is not None:
                robot.follow(up)
        view = look_at(robot, (spot[0], spot[1], plane.z))
        pts = view.points
        with np.errstate(invalid="ignore"):
            near = (np.linalg.norm(pts[..., :2] - np.asarray(spot), axis=-1) < held["radius"] + 0.03) \
                & (pts[..., 2] > plane.z + 0.01) & (pts[..., 2] < plane.z + held["height"] + 0.05)
        return int(near.sum()) >= 15


def held_box(robot: Robot, held: dict) -> tuple[list[float], sapien.Pose]:
    """The planner's box for the held object and its pose in gripper_link's frame. For an object held by its
    edge (a book, carried hanging), its own box: its length and width along its axes and its height, about
    its frame in the hand when it closed (`hand_hold`'s `in_hand`): it is checked against the furniture in
    every move (ArmPlanner.held_hits) and its hanging release is set by the box's lowest corner, and the square
    of a 28 x 20 cm book's diagonal is 34 cm wide. For others a square as wide as their footprint's diagonal
    about their centre: no move checks it, and the seen boxes it touches where the planner starts are taken
    for the object itself (`forget_touching`), which a generous box makes sure of."""
    if held.get("edge") and all(k in held for k in ("in_hand", "in_hand_q", "length", "width")):
        return ([max(held["length"], MIN_BOX), max(held["width"], MIN_BOX), max(held["height"], MIN_BOX)],
                sapien.Pose(held["in_hand"], held["in_hand_q"]))
    size = [2 * held["radius"], 2 * held["radius"], held["height"]]
    if "in_hand" in held:  # the object's frame in the hand when it closed (its z axis up then)
        return size, sapien.Pose(held["in_hand"], held.get("in_hand_q", [1.0, 0.0, 0.0, 0.0]))
    tcp = robot.tcp_pose()
    return size, tcp.inv() * sapien.Pose(tcp.p - np.array([0.0, 0.0, held["below_tcp"] - held["height"] / 2]))


def hanging_spots(plane, points: np.ndarray, held: dict, shoulder) -> tuple[list, float]:
    """Spots (`perception.free_spots`'s) where an object held by its edge, let fall flat from hanging, lies
    with edge_pinch.PUT_CLEAR around it (the box along the hand at the pinch: how it falls is less sure than
    how it is put down level); where none holds all of it, its sides up to HANG_OVERHANG of its size past the
    top's edge. Returns them and that share."""
    lying = (held["depth"] + 2 * edge_pinch.PUT_CLEAR, held["span"] + 2 * edge_pinch.PUT_CLEAR)
    for overhang in (0.0, HANG_OVERHANG):
        spots = perception.free_spots(plane, points, 0.5 * math.hypot(*lying), shoulder, MAX_REACH,
                                      footprint=lying, overhang=overhang)
        if spots:
            break
    return spots, overhang


def way_up(planner: ArmPlanner, release: sapien.Pose, held: dict):
    """The straight move up from the release pose after letting go: well clear of the object's top if the arm
    gets there (the moves that follow are joint-space ones, and from just above it one swept a banana off the
    counter), else at least clear of its rim (LEAVE_RISES: a finger inside a large mug on a 1.1 m top, where
    the arm did not get 10 cm higher, dragged it off when the base backed away). None when none is reached."""
    for rise in (ABOVE + held["height"], ABOVE, *LEAVE_RISES):
        up = planner.plan_pose(sapien.Pose(release.p + np.array([0.0, 0.0, rise]), release.q), rrt=False)
        if up is not None:
            return up
    return None


def level_above(planner: ArmPlanner, release: sapien.Pose, held: dict) -> np.ndarray | None:
    """A straight, slow joint-space move from the hanging carry to the level hand above `release`
    (`edge_pinch.level_rises` over it, the highest first): the object turns from hanging to level on the way,
    its weight levering on the pinch more and more, and a planned path's detours swung a book out of the
    fingers; of a rise's free moves, the one whose hand twists least about the pinch
    (`edge_pinch.worst_pivot_load`, as for the carry: a book fell to the floor on the way). None when no such
    move is free."""
    here = planner.robot.arm_qpos()
    centre = held.get("in_hand")
    for rise in edge_pinch.level_rises(held):
        free = [(q, path) for q in planner.iks(sapien.Pose(release.p + np.array([0.0, 0.0, rise]), release.q))[:4]
                if (path := planner.straight(q, use_attach=True, speed=CARRY_SPEED)) is not None]
        if free:
            if centre is None:
                return free[0][1]
            return min(free, key=lambda f: edge_pinch.worst_pivot_load(planner.fk, here, f[0], centre))[1]
    return None


def centre_open_hand(robot: Robot, planner: ArmPlanner, middle: float) -> tuple[sapien.Pose, float]:
    """After letting go of an object held by its edge, the open hand goes straight up or down until it is level
    with `middle`, that of the object's thickness as it lies on the surface, where that move is free: the open
    fingers are then both 5 cm off that middle, clear of its top and bottom. Why: the arm, pressing down until
    the object met the top, sank 1-2 cm further once it let go, and the open upper finger lay on a book's top
    (4.3 cm thick) — the level withdrawal dragged the book along and the rise lifted its edge, off the top;
    where it was let go from 2 cm up, the lower finger stayed under its raised edge. Returns where the hand got
    to and how far it moved (measured; up positive)."""
    here = robot.tcp_pose()
    if abs(float(here.p[2]) - middle) < CENTRE_TOL:
        return here, 0.0
    path = planner.plan_pose(sapien.Pose([float(here.p[0]), float(here.p[1]), middle], here.q), rrt=False)
    if path is None:
        return here, 0.0
    robot.follow(path)
    got = robot.tcp_pose()
    return got, round(float(got.p[2] - here.p[2]), 3)


def withdrawal_distance(held: dict) -> float:
    """How far the hand withdraws after letting go of an object held by its edge: its tips past that edge."""
    return FINGER_TIP - held.get("edge_in", 0.0) + edge_pinch.WITHDRAW


def withdrawn(hand: sapien.Pose, held: dict, z: float) -> sapien.Pose:
    """The hand at `hand` withdrawn backwards along the way it points (`withdrawal_distance`), at height `z`."""
    back = hand.p - hand.to_transformation_matrix()[:3, 0] * withdrawal_distance(held)
    return sapien.Pose([float(back[0]), float(back[1]), z], hand.q)


def withdraws_down(planner: ArmPlanner, here: sapien.Pose, held: dict, middle: float) -> bool:
    """Whether the hand at `here` has a straight move down to `middle` (that of the let-go object's
    thickness), there or withdrawn back (`withdraw_level`'s two ways down). Asked before letting go of an
    object held by its edge above its release pose: without one, its edge lies on the open lower finger and
    the level withdrawal or the base backing off drags it along (a book off a 1.17 m top)."""
    return any(planner.plan_pose(pose, rrt=False) is not None
               for pose in (sapien.Pose([float(here.p[0]), float(here.p[1]), middle], here.q),
                            withdrawn(here, held, middle)))


def withdraw_level(robot: Robot, planner: ArmPlanner, release: sapien.Pose, held: dict,
                   middle: float) -> tuple[sapien.Pose, str]:
    """After letting go of an object held by its edge the lower finger is under it: the hand withdraws level,
    backwards along the way it points, until the tips are past the object's edge (the arm's straight move, or
    the base backing off). Where the hand is not yet level with the middle of the object's thickness
    (`middle`; `centre_open_hand` found no straight move there, as where the object was let go from above
    the release pose) it withdraws down to it on the way first: the lower finger leaves the object's edge
    at once, where a level withdrawal dragged it along. Returns where it got to (to rise from) and which of
    the two moved it."""
    level = float(release.p[2])
    heights = [middle, level] if abs(level - middle) >= CENTRE_TOL else [level]
    for z in heights:
        out = planner.plan_pose(withdrawn(release, held, z), rrt=False)
        if out is not None:
            robot.follow(out)
            return robot.tcp_pose(), "arm" if z == level else "arm, down"
    # the base backs away instead, the arm as it is: the hand goes back level with it
    back_straight(robot, withdrawal_distance(held) + 0.02)
    return robot.tcp_pose(), "base"


def held_bottom(robot: Robot, held: dict) -> float:
    """How high the held object's bottom is now (the hand's height less how far it hung below it at the grasp;
    for one pinched by its edge and carried hanging, the lowest corner of its box in the hand)."""
    if held.get("edge"):
        box = robot.tcp_pose() * sapien.Pose(held["in_hand"], held["in_hand_q"])
        half = np.array([held["length"], held["width"], held["height"]]) / 2
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
        return float((corners @ box.to_transformation_matrix()[:3, :3].T + box.p)[:, 2].min())
    return float(robot.tcp_pose().p[2]) - held["below_tcp"]


def held_standoff(robot: Robot, held: dict, top_z: float) -> float:
    """How far out from the furniture's edge the base stands to put down what the hand carries: STANDOFF, or
    further where the held object hangs lower than the top, so that its front stays HELD_CLEAR off the
    furniture as the base drives in. A kettle held by its knob hangs 0.99 to 1.16 m high in the carry pose:
    its spout hit the front of a 1.17 m shelf, and the kettle turned 50 to 85 degrees between the fingers and
    fell when let go."""
    if held_bottom(robot, held) > top_z + HELD_CLEAR:
        return STANDOFF
    tcp = robot.tcp_pose()
    centre = (tcp * sapien.Pose(held["in_hand"])).p if "in_hand" in held else tcp.p
    base = robot.base_pose()
    ahead = (centre[0] - base.x) * math.cos(base.yaw) + (centre[1] - base.y) * math.sin(base.yaw)
    return max(STANDOFF, float(ahead) + held["radius"] + HELD_CLEAR)


def lift_over(robot: Robot, planner: ArmPlanner, held: dict, top_z: float) -> float:
    """Raise the hand straight up until the held object's bottom is HELD_CLEAR over the top at `top_z`, when
    it hangs lower: the path above a spot then starts over the top instead of sweeping the object up across
    the furniture's front edge (a kettle dragged over a shelf's edge turned 60 degrees between the fingers:
    the planner's box is the seen object's, and a view sees less than the whole of it); part of the way where
    the arm cannot get that high there (LIFT_SHARES). Returns the rise."""
    rise = top_z + HELD_CLEAR - held_bottom(robot, held)
    if rise <= 0:
        return 0.0
    tcp = robot.tcp_pose()
    for share in LIFT_SHARES:  # as far up as the arm gets there: the hand-down carry pose is near the body
        up = planner.plan_pose(sapien.Pose(tcp.p + np.array([0.0, 0.0, share * rise]), tcp.q), rrt=False,
                               use_attach=True)
        if up is not None:
            robot.follow(up)
            return round(share * rise, 3)
    return 0.0


def clears_top(robot: Robot, held: dict, top_z: float) -> bool:
    """Whether the held object's bottom is over the top at `top_z` (within half a centimetre of HELD_CLEAR)."""
    return held_bottom(robot, held) >= top_z + HELD_CLEAR - 0.005


def plans_in_turn(tries: list, plan: Callable, missed: Callable[[], bool], budget: float, slow_budget: float):
    """(try, path or None, slow) for each of `tries` planned in order with `budget` (`plan(try, budget)`),
    then once more with `slow_budget` for the first whose plan `missed()` says ran out of time (RRTConnect
    found no way there; its IK was found): a short budget for every try keeps the common case fast, and a level
    hand over a shelf top beside a wall needed 4 s once in two. Lazy: each plan starts from where
    the caller left the arm."""
    slow = None
    for t in tries:
        path = plan(t, budget)
        if path is None and slow is None and missed():
            slow = t
        yield t, path, False
    if slow is not None:
        yield slow, plan(slow, slow_budget), True


def lower_until_contact(robot: Robot, planner: ArmPlanner, release: sapien.Pose,
                        spare: tuple[float, ...] = ()) -> float | None:
    """Lower the hand straight down to `release` and on up to GUARD below it, stopping where it meets
    resistance: from CONTACT_ABOVE over the release pose on, the hand lags LAG behind the height its joints
    were commanded to and has stopped going down (the object, or the finger tips, on the surface), as a robot
    feels contact through its joint efforts. How far the held object's bottom hangs below the hand is only
    known from the grasp, so the release pose alone leaves it dropped or pressed in by a few centimetres: a
    tall bottle dropped 3 cm topples. Where there is no straight way down to the release pose either, to
    `spare` metres above it, in turn (for what lies flat and is not hurt by the drop: a book over a 0.96 m top
    found none to the release pose; let go from there, its edge falls onto the open lower finger, which
    withdraws down and back at once, `withdraw_level`). Returns how far below the release pose the hand
    stopped (negative: above it); None when there is no straight way down."""
    for rise in (-GUARD, 0.0, *spare):
        path = planner.plan_pose(sapien.Pose(release.p + np.array([0.0, 0.0, rise]), release.q), rrt=False)
        if path is not None:
            break
    else:
        return None
    # slowly (STEP_DOWN per control step): at the planner's pace the hand trails its command by 4 cm anyway
    start = robot.arm_qpos()
    goal = unwrap_like(np.asarray(path[-1], dtype=np.float64), start)  # a roll joint a turn away must not spin
    drop = float(robot.tcp_pose().p[2] - planner.fk(goal).p[2])
    ts = np.linspace(0.0, 1.0, max(2, int(math.ceil(abs(drop) / STEP_DOWN)) + 1))[1:]
    step = abs(drop) / len(ts)
    lagging, z = 0, float(robot.tcp_pose().p[2])
    for t in ts:
        q = start + (goal - start) * t
        robot.follow([q], settle=0)
        before, z = z, float(robot.tcp_pose().p[2])
        went = before - z
        # Contact: behind the command, stopped, and near where the surface is expected. An arm starting to move
        # under its load (a plate held by its rim) trails by more than LAG too: taken for contact 10 cm above
        # the bed, it let a plate drop there.
        commanded = float(planner.fk(q).p[2])
        near = commanded < release.p[2] + CONTACT_ABOVE
        lagging = lagging + 1 if near and z - commanded > LAG and went < STALL * step else 0
        if lagging >= 2:
            robot.follow([robot.arm_qpos()], settle=0)  # hold where it stopped, not pressing on
            break
    else:
        robot.follow([], settle=10, tol=0.01)
    return round(float(release.p[2] - robot.tcp_pose().p[2]), 4)


def release_poses(held: dict, spot: tuple[float, float, float], yaw0: float, shoulder: tuple[float, float],
                  object_yaw: float | None = None) -> list[sapien.Pose]:
    """Hand poses that put the held object down upright at `spot` (x, y, and the hand's height), the hand as
    it was when it grasped (`held["tilt"]`, skills/grasping.py `hand_hold`): pointing down, closing so that
    the object's long axis lies along `object_yaw` (the way it fits the spot; of the two closing directions
    the one nearer the hand's now, `yaw0`), or without one turned about the vertical from `yaw0`; or leaning
    (a side grasp: level) away from the shoulder about towards the spot, the way that lays the object along
    `object_yaw` (or without one straight at it and LEAN_ASIDE to either side), short of it by how far the
    object's centre was ahead of the fingers. A leaning hold put down pointing straight down
    would stand the object on its edge."""
    x, y, z = spot
    tilt = float(held.get("tilt", 0.0))
    turn = lean_turn(tilt)
    roll = float(held.get("roll", 0.0))
    if turn is None and abs(roll) > ROLLED:
        return rolled_releases(held, spot, shoulder, object_yaw)
    if turn is None:
        if object_yaw is not None and "yaw_in_hand" in held:
            cy = object_yaw - float(held["yaw_in_hand"])
            cy += math.pi * round((yaw0 - cy) / math.pi)  # the fingers are symmetric: a half turn is the same
            yaws = (cy, cy + math.pi)  # ... but for where an object held beside the hand lands
        else:
            yaws = (yaw0, yaw0 + math.pi / 2, yaw0 - math.pi / 2)
        poses = [centred(top_down(x, y, z, cy), held, (x, y)) for cy in yaws]
        if beside_hand(held) <= BESIDE_HAND:
            return poses[:1] if object_yaw is not None and "yaw_in_hand" in held else poses
        # the hand nearer the shoulder first: it reaches there more easily
        return sorted(poses, key=lambda p: math.hypot(p.p[0] - shoulder[0], p.p[1] - shoulder[1]))
    a0 = math.atan2(y - shoulder[1], x - shoulder[0])
    d = float(held.get("ahead", 0.0))
    if object_yaw is not None and "yaw_in_hand" in held:  # the lean that lays it along object_yaw
        a = object_yaw - turn - float(held["yaw_in_hand"])
        leans = (a + math.pi * round((a0 - a) / math.pi),)
    else:
        leans = (a0, a0 + LEAN_ASIDE, a0 - LEAN_ASIDE)
    return [top_down(x - d * math.cos(a), y - d * math.sin(a), z, a + turn, tilt) for a in leans]


def rolled_releases(held: dict, spot: tuple[float, float, float], shoulder: tuple[float, float],
                    object_yaw: float | None = None) -> list[sapien.Pose]:
    """`release_poses` for a hand that closed leaning along its closing direction (`hand_hold`'s roll: an
    object at the back of a deep counter, held along the reach): leaning the same way again, so the object
    comes down upright, and away from the shoulder, where that lean reaches (leaning back towards the
    shoulder it is turned over). The closing direction lies along `object_yaw` less the object's yaw in the
    hand, either way round (a footprint's rectangle is the same turned half round), else about along the
    reach and LEAN_ASIDE to either side; the lean goes along it, or against it for a negative roll."""
    x, y, z = spot
    roll = float(held["roll"])
    a0 = math.atan2(y - shoulder[1], x - shoulder[0])
    back = 0.0 if roll > 0 else math.pi  # the closing yaw whose lean points along a0
    if object_yaw is not None and "yaw_in_hand" in held:
        cy = object_yaw - float(held["yaw_in_hand"])
        yaws = [cy + math.pi * round((a0 + back - cy) / math.pi)]
    else:
        yaws = [a0 + back, a0 + back + LEAN_ASIDE, a0 + back - LEAN_ASIDE]
    return [centred(top_down(x, y, z, cy, roll=roll), held, (x, y)) for cy in yaws]


def leaned_high(poses: list[sapien.Pose], held: dict, shoulder: tuple[float, float]) -> list[sapien.Pose]:
    """For release poses of a hand pointing down that is above HIGH_HAND, the same poses leaned HIGH_TILT away
    from the shoulder about the hand's own point, raised by what that lean lowers the object's rim. A small kettle
    held by its knob, for a shelf top at 1.17 m, puts the hand at 1.37 m, where Fetch's IK finds no hand
    pointing down 5 to 35 cm into the top, and several leaning 0.5 rad. The object then lands on its rim and
    settles on its base: tipping it over would take a lean past its base's half-width over its centre's
    height."""
    if abs(float(held.get("tilt", 0.0))) > 0.1 or abs(float(held.get("roll", 0.0))) > ROLLED:
        return []  # a leaning hold leaned further: the kettle fell off, 2 of 2
    out = []
    for pose in poses:
        if pose.p[2] < HIGH_HAND:
            continue
        a = math.atan2(pose.p[1] - shoulder[1], pose.p[0] - shoulder[0])
        # a turn about the horizontal axis across the reach: the hand's axis further down-and-away, its
        # wrist nearer the shoulder and lower
        h = -HIGH_TILT / 2
        lean = sapien.Pose(q=[math.cos(h), -math.sin(a) * math.sin(h), math.cos(a) * math.sin(h), 0.0])
        p = pose.p + np.array([0.0, 0.0, held["radius"] * math.sin(HIGH_TILT)])
        out.append(sapien.Pose(p, (lean * sapien.Pose(q=pose.q)).q))
    return out


def centred(pose: sapien.Pose, held: dict, spot_xy) -> sapien.Pose:
    """`pose`, moved level so that the held object's centre (`held["in_hand"]`, in gripper_link's frame), not
    the hand, comes over `spot_xy`."""
    if "in_hand" not in held:
        return pose
    c = (pose * sapien.Pose(held["in_hand"])).p
    return sapien.Pose(pose.p + np.array([spot_xy[0] - c[0], spot_xy[1] - c[1], 0.0]), pose.q)


def lean_turn(tilt: float) -> float | None:
    """For a leaning hand (`tilt` from the vertical, signed): the closing direction's turn from the direction
    it leans in; None for a hand pointing down."""
    if abs(tilt) <= 0.1:
        return None
    return math.pi / 2 if tilt > 0 else -math.pi / 2


def leaning_yaws(held: dict, shoulder) -> Callable[[np.ndarray], np.ndarray] | None:
    """For `free_spots`: the yaws of the held object's long axis that a leaning hand can give it at each
    spot (leaning from the shoulder towards it, or LEAN_ASIDE to either side); None for a hand pointing down
    (it turns the object freely)."""
    turn = lean_turn(float(held.get("tilt", 0.0)))
    if turn is None and abs(float(held.get("roll", 0.0))) > ROLLED:
        turn = 0.0  # a rolled hand closes along its lean (the object's yaw is the same half a turn round)
    if turn is None:
        return None
    offsets = np.array([0.0, LEAN_ASIDE, -LEAN_ASIDE]) + turn + float(held["yaw_in_hand"])

    def yaws(xy: np.ndarray) -> np.ndarray:
        a = np.arctan2(xy[:, 1] - shoulder[1], xy[:, 0] - shoulder[0])
        return a[:, None] + offsets[None, :]

    return yaws


def above_plane_boxes(points: np.ndarray, plane, near_xy, cell: float = 0.05, radius: float = 0.7,
                      footprint=None):
    """Boxes over 5 cm cells holding points above the plane (within `radius` of `near_xy`, and over the
    furniture's `footprint` grown by OBSTACLE_MARGIN where given): what the arm must not sweep through when it
    lowers the object."""
    with np.errstate(invalid="ignore"):
        ok = (np.isfinite(points).all(-1) & (points[..., 2] > plane.z + 0.015) & (points[..., 2] < plane.z + 0.5)
              & (np.linalg.norm(points[..., :2] - np.asarray(near_xy), axis=-1) < radius))
    if footprint is not None:
        ok &= on_footprint(points, footprint, -OBSTACLE_MARGIN)
    pts = points[ok]
    if not len(pts):
        return []
    cells, inverse, counts = np.unique(np.floor(pts[:, :2] / cell).astype(int), axis=0, return_inverse=True,
                                       return_counts=True)
    top = np.full(len(cells), -np.inf)
    np.maximum.at(top, inverse.ravel(), pts[:, 2])
    out = []
    for (i, j), t, n in zip(cells, top, counts, strict=True):
        if n < 3:
            continue
        centre = [(i + 0.5) * cell, (j + 0.5) * cell, (plane.z + t) / 2]
        out.append((f"above{i}_{j}", [cell, cell, max(float(t) - plane.z, 0.01)], sapien.Pose(centre)))
    return out
