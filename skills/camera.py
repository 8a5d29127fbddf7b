"""What the perception skills look at: a selected image from the exploration files, and the live head camera.

Both become a `View` (RGB, depth in metres, intrinsics, camera pose) so that one segmentation and geometry
path (skills/perception.py, the project's `rgbd` segmenter) serves the image the user picked and the fresh
observation alike. Nothing here reads the simulator's segmentation.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import cached_property, lru_cache
from pathlib import Path

import numpy as np

from plugins.roles.skills import Sighting
from plugins.rotations import wrap_angle
from plugins.types import ImageRecord, Pose2D
from retrieval.data import DatasetError, load_depth, load_rgb
from retrieval.segmenters import sibling
from skills import perception
from worlds.fetch import HEAD_TILT_LIMITS

SEGMENTER = {"name": "rgbd"}  # RGB-D only (retrieval/segmenters.py)


@lru_cache(maxsize=1)
def skills_segmenter():
    """The one segmenter every perception skill labels its views with (SEGMENTER), built on first use and
    kept for the process: the grasper and the placer of one host share it."""
    from retrieval.segmenters import make_segmenter

    return make_segmenter(SEGMENTER)


class ViewError(ValueError):
    """A selected image's files are missing or unreadable."""


@dataclass
class View:
    rgb: np.ndarray
    depth: np.ndarray  # metres along the optical axis, 0 = nothing
    intrinsic: np.ndarray  # 3 x 3
    camera_pose: tuple[float, ...]  # x, y, z, qw, qx, qy, qz

    @cached_property
    def points(self) -> np.ndarray:
        return perception.backproject(self.depth, self.intrinsic, self.camera_pose)

    @cached_property
    def normals(self) -> np.ndarray:
        return perception.normals(self.points, np.asarray(self.camera_pose[:3]))

    def record(self, image_id: str = "live") -> ImageRecord:
        """An ImageRecord for the segmenter (it reads the camera pose from it)."""
        return ImageRecord(image_id=image_id, path="", base_pose=Pose2D(0.0, 0.0, 0.0),
                           camera_pose=tuple(self.camera_pose))

    def labels(self, segmenter=None) -> np.ndarray:
        """Segment labels of this view, by `segmenter` (default: `skills_segmenter()`)."""
        segmenter = segmenter or skills_segmenter()
        depth_mm = np.clip(np.round(self.depth * 1000.0), 0, 65535).astype(np.uint16)
        return segmenter.segment(self.rgb, depth_mm, self.record())

    def object_segments(self, labels: np.ndarray) -> list[perception.Segment]:
        """Plausible hand-sized objects on a support (skills/perception.py, `is_object`)."""
        segs = perception.segments(labels, self.points, perception.OBJECT_MIN_PIXELS)
        return [s for s in segs if perception.is_object(s, self.points, self.normals, labels)]


def head_intrinsic(height: int, fov_y: float) -> np.ndarray:
    f = (height / 2) / math.tan(fov_y / 2)
    return np.array([[f, 0.0, height / 2], [0.0, f, height / 2], [0.0, 0.0, 1.0]])


def load_view(sighting: Sighting, world=None) -> View:
    """The sighting's image, depth, intrinsics and camera pose, read from the exploration files."""
    rec = sighting.image
    if len(rec.camera_pose) != 7:
        raise ViewError(f"image {rec.image_id}: no camera pose")
    try:
        rgb = load_rgb(rec.path)
        given = rec.meta.get("depth")
        depth = load_depth(given if isinstance(given, str) else sibling(rec.path, ".depth.png"))
    except DatasetError as exc:
        raise ViewError(str(exc)) from None
    k = np.asarray(sighting.intrinsic) if sighting.intrinsic is not None else _exploration_intrinsic(rec)
    if k is None and world is not None:
        k = live_intrinsic(world)
    if k is None:
        raise ViewError(f"image {rec.image_id}: no camera intrinsics")
    return View(rgb, depth, np.asarray(k, dtype=np.float64), tuple(rec.camera_pose))


def _exploration_intrinsic(rec: ImageRecord) -> np.ndarray | None:
    path = Path(rec.path).parent.parent / "exploration.json"
    try:
        k = json.loads(path.read_text()).get("camera", {}).get("intrinsic")
    except (OSError, ValueError):
        return None
    return np.asarray(k, dtype=np.float64) if k is not None else None


def live_intrinsic(world) -> np.ndarray:
    return world.head_camera().get_params()["intrinsic_cv"][0].cpu().numpy().astype(np.float64)


def observe(world) -> View:
    """Render the head camera now: RGB and depth (the explorer's capture path, without its labels)."""
    cam = world.head_camera()
    render_camera = cam.camera._render_cameras[0]
    world.base.scene.update_render(update_sensors=True, update_human_render_cameras=False)
    render_camera.take_picture()
    rgb = np.ascontiguousarray(render_camera.get_picture("Color")[..., :3])
    packed = render_camera.get_picture("PositionSegmentation")
    depth = np.clip(-packed[..., 2].astype(np.float64), 0, 65535) / 1000.0  # mm, camera looks along -z
    from skills.robot import robot_for

    seen_from = robot_for(world).head_camera_pose()  # where the robot believes its camera is
    pose = tuple(float(v) for v in (*seen_from.p, *seen_from.q))
    return View(rgb, depth, live_intrinsic(world), pose)


ARM_LINKS = ("shoulder_pan_link", "shoulder_lift_link", "upperarm_roll_link", "elbow_flex_link",
             "forearm_roll_link", "wrist_flex_link", "wrist_roll_link", "gripper_link")
SELF_MARGIN = 0.09  # metres around the arm's link chain whose points are the robot itself
HELD_MARGIN = 0.03  # metres around the box of a held object whose grasp measured it


def drop_self(view: View, robot, margin: float = SELF_MARGIN) -> View:
    """The view without the robot's own arm (and what it holds): points within `margin` of the chain of arm
    link origins, or of the segment from the hand 0.25 m down (fingers and a held object; 3 cm when nothing
    is held), or within HELD_MARGIN of the box of an object held by its edge (`held_box_points`),
    become NaN. From the joint state, as a robot filters itself out of its depth images."""
    from scipy.spatial import cKDTree

    chain = [robot.link_position(name) for name in ARM_LINKS]
    tcp = robot.tcp_pose().p
    # what hangs below the hand is the robot's only while it holds something: after a release, the object
    # just put down under the hand must stay in the view (the placer looks for it there)
    chain += [tcp, tcp - np.array([0.0, 0.0, 0.25 if robot.held is not None else 0.03])]
    samples = []
    for a, b in zip(chain[:-1], chain[1:], strict=True):
        n = max(2, int(np.linalg.norm(b - a) / 0.02) + 1)
        samples.append(a + (b - a) * np.linspace(0, 1, n)[:, None])
    tree = cKDTree(np.concatenate(samples))
    pts = view.points
    flat = pts.reshape(-1, 3)
    ok = np.isfinite(flat).all(1)
    d = np.full(len(flat), np.inf)
    d[ok], _ = tree.query(flat[ok], k=1, distance_upper_bound=margin)
    mine = d < margin
    in_box = held_box_points(flat, robot)
    if in_box is not None:
        mine |= in_box
    mine = mine.reshape(pts.shape[:2])
    if not mine.any():
        return view
    depth = np.where(mine, 0.0, view.depth)
    return View(view.rgb, depth, view.intrinsic, view.camera_pose)


def held_box_points(points: np.ndarray, robot, margin: float = HELD_MARGIN) -> np.ndarray | None:
    """Which of `points` (N x 3) lie within `margin` of the box of an object the hand holds by its edge, from
    the size and the frame in the hand its grasp measured (`held_geometry`'s length, width, height, in_hand);
    None where it holds nothing so. Why: a book held by its edge hangs 29 cm below the hand and reaches 14 cm
    to either side of it, past the segment below the hand that `drop_self` filters; its corners, seen over a
    washing machine's front edge, were taken for something standing there, and no stretch of the top was
    free to put it down on. Others hang within that segment (held from above, at most 30 cm tall), and
    are left to it: filtering their seen box too was not measured against the protocol's objects."""
    held = robot.cache.get("held_geometry") or {}
    if robot.held is None or not held.get("edge") or not all(
            k in held for k in ("in_hand", "in_hand_q", "length", "width", "height")):
        return None
    import sapien

    box = (robot.tcp_pose() * sapien.Pose(held["in_hand"], held["in_hand_q"])).to_transformation_matrix()
    half = np.array([held["length"], held["width"], held["height"]]) / 2 + margin
    with np.errstate(invalid="ignore"):
        return (np.abs((points - box[:3, 3]) @ box[:3, :3]) <= half).all(1)


def head_angles(robot, point) -> tuple[float, float]:
    """(pan, tilt) that turn the head camera towards a world point, from the head's links as they are."""
    pan_p = robot.link_position("head_pan_link")
    cam_p = robot.head_camera_pose().p
    base = robot.base_pose()
    dx, dy = float(point[0] - pan_p[0]), float(point[1] - pan_p[1])
    pan = wrap_angle(math.atan2(dy, dx) - base.yaw)
    tilt = math.atan2(float(cam_p[2] - point[2]), math.hypot(dx, dy))
    return float(np.clip(pan, -1.5, 1.5)), float(np.clip(tilt, *HEAD_TILT_LIMITS))


def look_at(robot, point) -> View:
    """Point the head at `point`, then observe; the robot's own arm is filtered out (`drop_self`)."""
    robot.point_head(*head_angles(robot, point))
    return drop_self(observe(robot.world), robot)
