"""Pre-exploration: Fetch visits waypoints in every room and takes head-camera images at several headings
and head tilts (room sweeps), then stands in front of every piece of furniture and looks down onto its top
(close views), with ground-truth visibility from segmentation.

Why close views: from a room waypoint an object on furniture is a few pixels (a banana about 20x5 at 256x256),
too small for any retriever. Close views are planned from the spec's furniture geometry only (position, yaw,
dims: what a robot's map holds), never from the objects' poses: for each receptacle, aim points spread along
its top (left / centre / right), a stand-off base pose on its +y (room) side facing the aim point, free and
reachable on the FloorPlan (other distances and lateral shifts are tried when the first is blocked), and the
head tilted so the optical axis meets the aim point. Deep furniture (a bed) also gets views from its sides.

Image ids:
- room sweep: `<world_id>_<room>p<n>_h<heading>_t<tilt index>` (waypoint `<room>p<n>`);
- close view: `<world_id>_<rec_id>_c<n>` (waypoint `<rec_id>_c<n>`; `meta.view` = "close", `meta.receptacle`).
`parse_image_id` reads both.

Files written under the world's cache dir (the dataset's world dir):
- `images/<image_id>.png`        RGB, 8 bit
- `images/<image_id>.seg.png`    16-bit PNG of entity labels: 0 = background (floor, walls, robot),
                                 label = `seg_ids[entity_id]` (receptacles first, then objects; see
                                 `WorldSpec.seg_ids`)
- `images/<image_id>.depth.png`  16-bit PNG, depth along the optical axis in millimetres, 0 = nothing
- `exploration.json`             `Exploration.to_dict()` plus `seg_ids`, `camera`, `config`, `key`
  `ImageRecord.path` and `meta.seg` / `meta.depth` are relative to the world dir. `camera_pose` is
  (x, y, z, qw, qx, qy, qz) of the camera in the world (SAPIEN convention: x forward, y left, z up).
  `bbox[e]` = (x0, y0, x1, y1) pixel box, x1/y1 exclusive.

Cached: `exploration.json` is written last (temp file, then rename) and holds a key made of the spec and the
explorer config; a rerun with the same key returns it without rendering.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import re
import shutil
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from plugins.files import atomic_write_json
from plugins.roles.explore import ExplorationError
from plugins.rotations import wrap_angle
from plugins.types import Exploration, ImageRecord, Pose2D
from worlds.fetch import HEAD_TILT_LIMITS
from worlds.floorplan import FloorPlan
from worlds.spec import Receptacle, WorldSpec

SCHEMA = 1
SWEEP_ID = re.compile(r"^(?P<world>.+)_(?P<waypoint>(?P<room>[^_]+)p(?P<n>\d+))_h(?P<heading>\d+)_t(?P<tilt>\d+)$")
CLOSE_ID = re.compile(r"^(?P<world>.+)_(?P<waypoint>(?P<receptacle>[^_]+)_c(?P<n>\d+))$")
# Close views (metres): the ideal stand-off of the base centre from the furniture's edge (the floor plan
# keeps the base BASE_RADIUS = 0.42 from it), how far from that ideal a free cell may be, and the least
# distance between two close views' bases of one receptacle.
STANDOFF = 0.45
MAX_SHIFT = 1.2
MIN_SPACING = 0.35
AIM_ABOVE_TOP = 0.05  # metres above the surface: objects stand on it
SIDE_VIEW_DEPTH = 1.2  # furniture deeper than this (a bed) is also looked at from its sides


@dataclass(frozen=True)
class ExploreConfig:
    """How many views per world: rooms x waypoints_per_room x headings x len(tilts) room-sweep images, plus
    up to `close_views` close views per receptacle (aim points along its top) and, for deep furniture, up to
    two from its sides."""

    waypoints_per_room: int = 3
    headings: int = 10
    tilts: tuple[float, ...] = (0.0, 0.3, 0.6)  # head tilt (radians, down positive)
    close_views: int = 3  # per receptacle, 0: room sweeps only

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ExploreConfig:
        return cls(waypoints_per_room=int(data.get("waypoints_per_room", cls.waypoints_per_room)),
                   headings=int(data.get("headings", cls.headings)),
                   tilts=tuple(float(t) for t in data.get("tilts", cls.tilts)),
                   close_views=int(data.get("close_views", cls.close_views)))

    def to_dict(self) -> dict[str, Any]:
        return {"waypoints_per_room": self.waypoints_per_room, "headings": self.headings,
                "tilts": list(self.tilts), "close_views": self.close_views}


@dataclass(frozen=True)
class CloseView:
    """A planned close view: where the base stands (facing the aim point) and the point on the furniture's
    top the camera's optical axis goes through."""

    id: str  # `<rec_id>_c<n>`
    receptacle: str
    room: str
    base: Pose2D
    aim: tuple[float, float, float]


def parse_image_id(image_id: str) -> dict[str, Any]:
    """The parts of an exploration image id: {"kind": "sweep", world, waypoint, room, heading, tilt} or
    {"kind": "close", world, waypoint, receptacle, n}. Raises ValueError for anything else."""
    m = SWEEP_ID.match(image_id)
    if m:
        return {"kind": "sweep", "world": m["world"], "waypoint": m["waypoint"], "room": m["room"],
                "heading": int(m["heading"]), "tilt": int(m["tilt"])}
    m = CLOSE_ID.match(image_id)
    if m:
        return {"kind": "close", "world": m["world"], "waypoint": m["waypoint"], "receptacle": m["receptacle"],
                "n": int(m["n"])}
    raise ValueError(f"not an exploration image id: {image_id!r}")


def _aims(rec: Receptacle, n: int) -> list[tuple[float, float, float, float]]:
    """(aim lx, aim ly, ideal base lx, ideal base ly) in the receptacle's local frame for its close views.

    Front views: `n` aim points spread along the top's width at its depth centre, the base STANDOFF in front
    of each (fanned out to at least MIN_SPACING apart on narrow furniture, so the views differ). Side views
    (deep furniture only): aim at the half of the top nearer the wall, from beyond its left and right ends."""
    sx0, sy0, sx1, sy1 = rec.surface
    w, d = rec.dims[0], rec.dims[1]
    cx, cy = (sx0 + sx1) / 2, (sy0 + sy1) / 2
    step = (sx1 - sx0) / n
    out = []
    for k in range(n):
        off = k - (n - 1) / 2
        out.append((cx + off * step, cy, cx + off * max(step, MIN_SPACING), d / 2 + STANDOFF))
    if n and d > SIDE_VIEW_DEPTH:
        far = (sy0 + cy) / 2
        out += [(sx0 + 0.25 * (sx1 - sx0), far, -(w / 2 + STANDOFF), far),
                (sx1 - 0.25 * (sx1 - sx0), far, w / 2 + STANDOFF, far)]
    return out


def plan_close_views(spec: WorldSpec, plan: FloorPlan, per_receptacle: int,
                     reach: np.ndarray | None = None) -> list[CloseView]:
    """Close views of every receptacle, from the spec's furniture geometry only (see the module docstring).

    Each view's base stands on the free cell, reachable from the robot's start and inside the receptacle's
    room, nearest its ideal stand-off (at most MAX_SHIFT away; so a blocked front is seen at an angle from
    beside the obstacle) and at least MIN_SPACING from the receptacle's other views, facing the aim point.
    A view with no such cell is left out."""
    if per_receptacle <= 0:
        return []
    reach = plan.reachable() if reach is None else reach
    gx, gy = np.meshgrid(plan.cx, plan.cy)
    out: list[CloseView] = []
    for rec in spec.receptacles:
        room = spec.room(rec.room)
        mask = reach & (gx >= room.x0) & (gx <= room.x1) & (gy >= room.y0) & (gy <= room.y1)
        pts = np.stack([gx[mask], gy[mask]], axis=1)
        z = rec.top_height + AIM_ABOVE_TOP
        used: list[np.ndarray] = []
        for ax, ay, bx, by in _aims(rec, per_receptacle):
            if len(pts) == 0:
                break
            aim = rec.to_world(ax, ay)
            spot = spaced_spot(pts, rec.to_world(bx, by), MAX_SHIFT, used)
            if spot is None:
                continue
            x, y = spot
            aim = (round(aim[0], 4), round(aim[1], 4), round(z, 4))
            yaw = round(math.atan2(aim[1] - y, aim[0] - x), 6)
            out.append(CloseView(f"{rec.id}_c{len(used) - 1}", rec.id, rec.room, Pose2D(x, y, yaw), aim))
    return out


def cache_key(spec_json: str, config: ExploreConfig, camera_size: int) -> str:
    blob = json.dumps({"spec": spec_json, "config": config.to_dict(), "camera": camera_size,
                       "schema": SCHEMA},
                      sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def load_cached(cache_dir: str | Path, key: str | None = None) -> Exploration | None:
    """The exploration in `cache_dir` if present (and made with `key`, when given), with absolute paths."""
    path = Path(cache_dir) / "exploration.json"
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError:
        return None
    if key is not None and data.get("key") != key:
        return None
    return absolute(Exploration.from_dict(data), Path(cache_dir))


def spaced_spot(pts: np.ndarray, near, reach: float, used: list) -> tuple[float, float] | None:
    """The floor point of `pts` (N x 2) nearest `near` within `reach` metres and at least MIN_SPACING from
    every point of `used` (a close view's base: views from one spot see the same), rounded to 0.1 mm and
    added to `used`; None when there is none."""
    d2 = ((pts - np.asarray(near, dtype=np.float64)) ** 2).sum(1)
    ok = d2 <= reach ** 2
    for u in used:
        ok &= ((pts - u) ** 2).sum(1) >= MIN_SPACING ** 2 - 1e-9
    if not ok.any():
        return None
    x, y = (round(float(v), 4) for v in pts[int(np.argmin(np.where(ok, d2, np.inf)))])
    used.append(np.array([x, y]))
    return x, y


def explored_before(dataset: Path | None, world, cache_dir: str, key_for) -> tuple[Exploration | None, Path, str]:
    """What an explorer finds before it renders anything: the dataset's exploration of the world (its config
    `dataset`), else the one cached in `cache_dir` under the key `key_for(camera size)`, else None; with the
    cache folder and the key a new exploration is published under."""
    cache = Path(cache_dir)
    if dataset is not None:
        return from_dataset(dataset, world.world_id), cache, ""
    key = key_for(int(world.head_camera().config.width))
    return load_cached(cache, key), cache, key


def from_dataset(dataset: Path, world_id: str) -> Exploration:
    """The exploration a dataset holds for a world (an explorer's `dataset` config): read, never re-rendered
    or rewritten, because the dataset's instructions and ground truth refer to exactly those images."""
    found = load_cached(Path(dataset) / "worlds" / world_id)
    if found is None:
        raise ExplorationError(f"dataset {dataset} has no exploration for world {world_id}")
    return found


def absolute(exploration: Exploration, root: Path) -> Exploration:
    """The exploration with its file paths (kept relative on disk, so a dataset can move) made absolute:
    the explorer contract hands out paths any process on this machine can open."""
    root = Path(root).resolve()

    def fix(rec: ImageRecord) -> ImageRecord:
        meta = {k: (str(root / v) if k in ("seg", "depth") and isinstance(v, str) else v)
                for k, v in rec.meta.items()}
        return dataclasses.replace(rec, path=str(root / rec.path), meta=meta)

    return Exploration(exploration.world_id, tuple(fix(rec) for rec in exploration.images))


class WaypointExplorer:
    """The built-in `waypoints` explorer.

    With config `dataset` (a dataset dir), the world's exploration is the one the dataset holds: it is read,
    never re-rendered or rewritten, because the dataset's instructions and ground truth refer to exactly
    those images.
    """

    def __init__(self, config: dict[str, Any] | None = None):
        config = config or {}
        self.config = ExploreConfig.from_dict(config)
        self.dataset = Path(config["dataset"]) if config.get("dataset") else None

    def explore(self, world, cache_dir: str) -> Exploration:
        found, cache, key = explored_before(self.dataset, world, cache_dir,
                                            lambda size: cache_key(world.spec.to_json(), self.config, size))
        if found is not None:
            return found
        plan = FloorPlan(world.spec)
        waypoints = plan.waypoints(self.config.waypoints_per_room)
        if not waypoints:
            raise ExplorationError(f"world {world.world_id}: no reachable waypoint")
        close = plan_close_views(world.spec, plan, self.config.close_views)
        exploration = publish(world, cache, key, self.config.to_dict(),
                              lambda out: self._shoot(world, waypoints, close, out))
        # The world's base returns to its start so the next user finds it where the spec says.
        world.set_base_pose(Pose2D(*world.spec.robot_start))
        world.set_joints({"head_tilt_joint": 0.0, "head_pan_joint": 0.0})
        return exploration

    def _shoot(self, world, waypoints, close: list[CloseView], out: Path) -> tuple[list[ImageRecord], dict]:
        with Shooter(world, out) as shot:
            for wp in waypoints:
                phase = (hash_unit(wp.id) * 2 * math.pi) / self.config.headings
                for h in range(self.config.headings):
                    yaw = wrap_angle(phase + h * 2 * math.pi / self.config.headings)
                    world.set_base_pose(Pose2D(wp.x, wp.y, yaw))
                    for t, tilt in enumerate(self.config.tilts):
                        world.set_joints({"head_tilt_joint": tilt, "head_pan_joint": 0.0})
                        shot.capture(f"{world.world_id}_{wp.id}_h{h}_t{t}", Pose2D(wp.x, wp.y, round(yaw, 6)),
                                     wp.id, {"view": "sweep", "room": wp.room, "heading": h, "head_tilt": tilt})
            head = head_geometry(world) if close else None
            for view in close:
                tilt = aim_tilt(head, view.base, view.aim)
                world.set_base_pose(view.base)
                world.set_joints({"head_tilt_joint": tilt, "head_pan_joint": 0.0})
                shot.capture(f"{world.world_id}_{view.id}", view.base, view.id,
                             {"view": "close", "room": view.room, "receptacle": view.receptacle, "heading": None,
                              "head_tilt": tilt, "aim": list(view.aim)})
        return shot.records, {}


class Shooter:
    """Head-camera captures as exploration images: RGB, label and depth PNGs under `out/images` (encoded on a
    second thread, overlapping the next render) and one `ImageRecord` each. Ground-truth `visible` / `bbox`
    are labelled from the simulator's segmentation (`world.per_scene_labels()`, `world.seg_ids`): scoring
    after the fact, never read to decide where to look. Use as a context manager; leaving it waits for
    every write (and re-raises a failed one)."""

    def __init__(self, world, out: Path):
        self.world, self.out = world, Path(out)
        (self.out / "images").mkdir()
        labels = world.per_scene_labels()
        # Renderer id -> dataset label lookup (robot, walls and floor map to 0).
        self.lut = np.zeros(max(labels) + 2 if labels else 2, np.uint16)
        for per_scene, eid in labels.items():
            self.lut[per_scene] = world.seg_ids[eid]
        self.names = {v: k for k, v in world.seg_ids.items()}
        self.cam = world.head_camera()
        # The raw SAPIEN camera: ManiSkill's get_obs converts every texture to torch and back, which cost
        # about half the frame time here.
        self.render_camera = self.cam.camera._render_cameras[0]
        self.scene = world.base.scene
        self.records: list[ImageRecord] = []
        self._writes = []
        self._pool = ThreadPoolExecutor(max_workers=1)

    def __enter__(self) -> Shooter:
        return self

    def __exit__(self, *exc) -> None:
        self._pool.shutdown(wait=True)
        if exc[0] is None:
            for w in self._writes:
                w.result()  # re-raise a failed write here

    def capture(self, image_id: str, base_pose: Pose2D, waypoint: str, meta: dict[str, Any]) -> ImageRecord:
        """Render the head camera where the robot now stands; the record is appended to `records` and
        returned, with the depth image (uint16 mm) as `self.depth` until the next capture."""
        self.scene.update_render(update_sensors=True, update_human_render_cameras=False)
        rgb, depth, seg = _picture(self.render_camera, self.lut)
        base = f"images/{image_id}"
        self._writes.append(self._pool.submit(_write_pngs, self.out / base, rgb, seg, depth))
        visible, bbox = visibility(seg, self.names)
        pose = self.cam.camera.get_global_pose().raw_pose[0]
        record = ImageRecord(
            image_id=image_id, path=f"{base}.png", base_pose=base_pose, waypoint=waypoint,
            camera_pose=tuple(round(float(v), 5) for v in pose), visible=visible, bbox=bbox,
            meta={"seg": f"{base}.seg.png", "depth": f"{base}.depth.png", **meta})
        self.records.append(record)
        self.depth = depth
        return record


def camera_record(camera) -> dict[str, Any]:
    """The head camera as `exploration.json` records it: size, vertical field of view, the 3x3 intrinsics."""
    return {"width": int(camera.config.width), "height": int(camera.config.height),
            "fov_y": float(camera.config.fov), "intrinsic": camera.get_params()["intrinsic_cv"][0].tolist()}


def publish(world, cache: Path, key: str, config: dict[str, Any], shoot) -> Exploration:
    """Run `shoot(folder)` (returns the image records and extra fields for `exploration.json`) into a temp
    folder under `cache`, move its images into place, then write `exploration.json` last (atomically): a
    killed explorer leaves the old exploration or none, never half of one. Returns it with absolute paths."""
    cache.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".explore-", dir=cache))
    try:
        images, more = shoot(tmp)
        final = cache / "images"
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp / "images", final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    exploration = Exploration(world.world_id, tuple(images))
    record = {**exploration.to_dict(), "schema": SCHEMA, "key": key, "seg_ids": world.seg_ids,
              "config": config, "camera": camera_record(world.head_camera()),
              "depth": {"format": "png16", "unit": "mm"}, **more}
    atomic_write_json(cache / "exploration.json", record, indent=1, sort_keys=True)
    return absolute(exploration, cache)




def head_geometry(world) -> tuple[float, float, float]:
    """(forward offset, height) of the head tilt axis in the base frame and the camera's offset from that
    axis perpendicular to the optical axis (up), read from the robot at pan 0 / tilt 0."""
    world.set_base_pose(Pose2D(0.0, 0.0, 0.0))
    world.set_joints({"head_tilt_joint": 0.0, "head_pan_joint": 0.0})
    links = world.base.agent.robot.links_map
    axis = links["head_tilt_link"].pose.p[0].numpy()
    cam = world.head_camera().camera.get_global_pose().p[0].numpy()
    return float(axis[0]), float(axis[2]), float(cam[2] - axis[2])


def aim_tilt(head: tuple[float, float, float], base: Pose2D, aim: tuple[float, float, float]) -> float:
    """Head tilt (pan 0, the base facing the aim point) whose optical axis passes through `aim`.

    In the vertical plane through the base heading, with the aim at (D, -H) from the tilt axis and the camera
    `e` above the axis along the camera's up: D sin(t) - H cos(t) = e, so t = atan2(H, D) + asin(e / r)."""
    forward, height, e = head
    dist = math.hypot(aim[0] - base.x, aim[1] - base.y) - forward
    drop = height - aim[2]
    r = math.hypot(dist, drop)
    tilt = math.atan2(drop, dist) + math.asin(max(-1.0, min(1.0, e / r)))
    return round(min(max(tilt, HEAD_TILT_LIMITS[0]), HEAD_TILT_LIMITS[1]), 4)


def _write_pngs(base: Path, rgb: np.ndarray, seg: np.ndarray, depth: np.ndarray) -> None:
    import cv2

    for suffix, image in ((".png", rgb[..., ::-1]), (".seg.png", seg), (".depth.png", depth)):
        if not cv2.imwrite(f"{base}{suffix}", image):
            raise OSError(f"cannot write {base}{suffix}")


def _picture(render_camera, lut: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RGB (uint8), depth (uint16 mm) and dataset labels (uint16) of one capture.

    ManiSkill's "minimal" shader packs position (int16 mm, camera frame, -z forward) and the renderer's
    per-scene segmentation id into one int16 texture, `PositionSegmentation`.
    """
    render_camera.take_picture()
    rgb = np.ascontiguousarray(render_camera.get_picture("Color")[..., :3])
    packed = render_camera.get_picture("PositionSegmentation")
    depth = np.clip(-packed[..., 2].astype(np.int32), 0, 65535).astype(np.uint16)
    raw = packed[..., 3].astype(np.int64)
    seg = lut[np.clip(raw, 0, len(lut) - 1)]
    return rgb, depth, seg


def visibility(seg: np.ndarray, names: dict[int, str]) -> tuple[dict[str, int], dict[str, tuple[int, ...]]]:
    """Pixel count and bounding box (x0, y0, x1, y1; x1, y1 exclusive) of each label present in `seg`."""
    counts = np.bincount(seg.ravel(), minlength=len(names) + 1)
    visible, bbox = {}, {}
    for label in np.nonzero(counts)[0]:
        if label == 0 or label not in names:
            continue
        ys, xs = np.nonzero(seg == label)
        eid = names[int(label)]
        visible[eid] = int(counts[label])
        bbox[eid] = (int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1)
    return visible, bbox


def hash_unit(text: str) -> float:
    """A stable number in [0, 1) from a string (Python's hash() is salted per process)."""
    return int(hashlib.sha256(text.encode()).hexdigest()[:8], 16) / 2**32


