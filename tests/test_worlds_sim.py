"""The env, world switching, the World surface and exploration (one shared env: tests/fixtures_sim.py)."""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

import numpy as np
import pytest

from plugins import Registry
from plugins.roles.worlds import WorldError
from plugins.types import Exploration, Pose2D
from tests.fixtures_sim import SMALL, TINY_EXPLORE
from worlds.env import CAMERA_SIZE
from worlds.explore import WaypointExplorer, absolute, parse_image_id
from worlds.generator import generate
from worlds.instructions import IMAGE_SIZE, OBJECT_MIN_PIXELS


def _digest(folder: Path) -> str:
    h = hashlib.sha256()
    for p in sorted((folder / "images").iterdir()):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def test_plugins_are_registered_like_third_party_ones():
    reg = Registry(extra_modules=("worlds.plugin",), entry_points=False)
    assert "procedural" in reg.names("world") and "waypoints" in reg.names("explorer")
    assert reg.create("explorer", "waypoints", {"headings": 4}).config.headings == 4


def test_world_switch_is_fast_and_the_world_surface_works(world_loader):
    world = world_loader.load_spec(generate(21, "w000021", SMALL))
    t = time.perf_counter()
    world = world_loader.load_spec(generate(22, "w000022", SMALL))
    switch = time.perf_counter() - t
    assert switch < 2.0, f"world switch took {switch:.2f} s"
    spec = world.spec
    assert world.world_id == "w000022"
    rec = spec.receptacles[0]
    actor = world.actor(rec.id)
    assert np.allclose(actor.pose.p[0, :2].numpy(), rec.position[:2], atol=1e-4)
    surface = world.surface(rec.id)
    assert surface.top == pytest.approx(rec.top_height) and len(surface.corners) == 4
    obj = spec.objects[0]
    assert world.actor(obj.id).pose.p[0, 2].item() == pytest.approx(obj.position[2], abs=1e-3)
    with pytest.raises(WorldError, match="no entity"):
        world.actor("obj999")
    world.set_base_pose(Pose2D(1.0, 1.5, 0.7))
    got = world.base_pose()
    assert (got.x, got.y, got.yaw) == pytest.approx((1.0, 1.5, 0.7), abs=1e-5)
    with pytest.raises(WorldError, match="unknown world"):
        world_loader.load("kitchen-42")


def test_exploration_is_deterministic_cached_and_labelled(world_loader, tmp_path):
    spec = generate(23, "w000023", SMALL)
    explorer = WaypointExplorer(TINY_EXPLORE)
    world = world_loader.load_spec(spec)
    first = explorer.explore(world, str(tmp_path / "a"))
    json_mtime = (tmp_path / "a" / "exploration.json").stat().st_mtime_ns
    again = explorer.explore(world, str(tmp_path / "a"))  # cache hit: nothing rendered or rewritten
    assert again == first
    assert (tmp_path / "a" / "exploration.json").stat().st_mtime_ns == json_mtime
    world_loader.load_spec(generate(24, "w000024", SMALL))  # switch away and back: same images
    world = world_loader.load_spec(spec)
    second = explorer.explore(world, str(tmp_path / "b"))
    assert len(second.images) == len(first.images)
    on_disk = [json.loads((tmp_path / d / "exploration.json").read_text())["images"] for d in "ab"]
    assert on_disk[0] == on_disk[1]  # same records, paths relative to each cache dir
    assert _digest(tmp_path / "a") == _digest(tmp_path / "b")

    import cv2

    doc = json.loads((tmp_path / "a" / "exploration.json").read_text())
    assert absolute(Exploration.from_dict(doc), tmp_path / "a") == first  # relative on disk
    assert all(Path(im.path).is_file() for im in first.images)
    seg_ids = doc["seg_ids"]
    names = {v: k for k, v in seg_ids.items()}
    rooms = {r.id for r in spec.rooms}
    seen = set()
    for im in first.images:
        rgb = cv2.imread(str(tmp_path / "a" / im.path), cv2.IMREAD_UNCHANGED)
        seg = cv2.imread(str(tmp_path / "a" / im.meta["seg"]), cv2.IMREAD_UNCHANGED)
        depth = cv2.imread(str(tmp_path / "a" / im.meta["depth"]), cv2.IMREAD_UNCHANGED)
        assert rgb.shape == (CAMERA_SIZE, CAMERA_SIZE, 3) and seg.dtype == np.uint16 and depth.dtype == np.uint16
        assert 300 < np.median(depth) < 15000  # millimetres, indoors
        labels, counts = np.unique(seg, return_counts=True)
        from_seg = {names[int(lab)]: int(c) for lab, c in zip(labels, counts, strict=True) if lab}
        assert from_seg == im.visible
        for eid, (x0, y0, x1, y1) in im.bbox.items():
            ys, xs = np.nonzero(seg == seg_ids[eid])
            assert (x0, y0, x1, y1) == (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
        assert im.meta["room"] in rooms and len(im.camera_pose) == 7
        seen |= set(im.visible)
    assert any(e.startswith("obj") for e in seen) and any(e.startswith("rec") for e in seen)


def test_arm_is_out_of_the_head_cameras_view(world_loader):
    world = world_loader.load_spec(generate(25, "w000025", SMALL))
    robot_ids = {int(link.per_scene_id[0]) for link in world.base.agent.robot.get_links()}
    cam = world.head_camera().camera._render_cameras[0]
    x, y, _ = world.spec.robot_start
    worst = 0.0
    for tilt in (0.0, 0.3, 0.6):
        for yaw in (0.0, 2.0, 4.0):
            world.set_base_pose(Pose2D(x, y, yaw))
            world.set_joints({"head_tilt_joint": tilt})
            world.base.scene.update_render(update_sensors=True, update_human_render_cameras=False)
            cam.take_picture()
            seg = cam.get_picture("PositionSegmentation")[..., 3]
            worst = max(worst, float(np.isin(seg, list(robot_ids)).mean()))
    assert worst < 0.01, f"robot covers {worst:.1%} of a head image"


def test_thresholds_are_for_the_camera_size():
    assert IMAGE_SIZE == CAMERA_SIZE, "scale instructions.OBJECT/RECEPTACLE_MIN_PIXELS to the new image size"


def test_close_views_show_the_objects_on_each_receptacle_large(world_loader, tmp_path):
    """Every object on reachable furniture is big in one of that furniture's close views (not a few pixels
    as from a room waypoint), each close view's aim point lies near the image centre, ids are unique and
    parse, and the base pose is free floor the navigator can return to."""
    spec = generate(26, "w000026", SMALL)
    world = world_loader.load_spec(spec)
    ex = WaypointExplorer(TINY_EXPLORE).explore(world, str(tmp_path))
    ids = [im.image_id for im in ex.images]
    assert len(ids) == len(set(ids))
    close = [im for im in ex.images if im.meta["view"] == "close"]
    assert {parse_image_id(i)["kind"] for i in ids} == {"sweep", "close"}
    assert len(close) >= 2.5 * len(spec.receptacles)
    doc = json.loads((tmp_path / "exploration.json").read_text())
    k = np.array(doc["camera"]["intrinsic"])
    best_close, best_sweep = [], []
    for rec in spec.receptacles:
        views = [im for im in close if im.meta["receptacle"] == rec.id]
        assert views, rec.id  # (a corner can leave room for one stand-off only)
        for im in views:
            assert parse_image_id(im.image_id)["receptacle"] == rec.id
            assert world.floorplan.is_free(im.base_pose.x, im.base_pose.y)
            assert im.visible.get(rec.id, 0) > 0.08 * CAMERA_SIZE ** 2, "the furniture fills much of the view"
            # Project the aim point with the recorded camera pose (SAPIEN: x forward, y left, z up).
            x, y, z, qw, qx, qy, qz = im.camera_pose
            rot = _quat_matrix(qw, qx, qy, qz)
            fwd, left, up = rot.T @ (np.array(im.meta["aim"]) - np.array([x, y, z]))
            u = k[0, 0] * (-left / fwd) + k[0, 2]
            v = k[1, 1] * (-up / fwd) + k[1, 2]
            assert abs(u - CAMERA_SIZE / 2) < 0.1 * CAMERA_SIZE and abs(v - CAMERA_SIZE / 2) < 0.1 * CAMERA_SIZE
        for obj in (o for o in spec.objects if o.on == rec.id):
            best_close.append(max(im.visible.get(obj.id, 0) for im in views))
            best_sweep.append(max(im.visible.get(obj.id, 0) for im in ex.images if im.meta["view"] == "sweep"))
    assert min(best_close) >= 2 * OBJECT_MIN_PIXELS, best_close
    assert np.median(best_close) >= 400 and np.median(best_close) > 2 * np.median(best_sweep), \
        (best_close, best_sweep)


def _quat_matrix(w: float, x: float, y: float, z: float) -> np.ndarray:
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def test_the_navigator_reaches_close_view_base_poses(world_loader):
    """The pose a selected close view hands the navigator (ImageRecord.base_pose) can be driven to."""
    import math

    from skills.mapping_oracle import spec_map
    from skills.navigation import PlanarNavigator
    from worlds.explore import plan_close_views
    from worlds.floorplan import FloorPlan

    spec = generate(27, "w000027", SMALL)
    views = plan_close_views(spec, FloorPlan(spec), 3)
    for view in (views[0], views[-1]):
        world = world_loader.load_spec(spec)  # from the spec's start pose
        world.robot_map = spec_map(spec)  # the views are planned on the spec: the navigator on its map
        res = PlanarNavigator({}).navigate(world, view.base)
        assert res.success, (view.id, res.reason)
        end = world.base_pose()
        assert math.hypot(end.x - view.base.x, end.y - view.base.y) < 0.1


def test_a_banana_nudged_about_its_long_axis_does_not_roll_away(world_loader):
    """PhysX has no rolling resistance: a banana built as one straight capsule, put down with the least spin
    (fingers opening beside it), rolled on until it fell off the counter. On its flat seat it rests."""
    import dataclasses

    import sapien

    from skills.robot import robot_for

    spec = world_loader.spec("w100")
    obj = spec.object("obj14")
    banana = dataclasses.replace(obj, category="banana", scale=1.2)
    spec = dataclasses.replace(spec, objects=tuple(banana if o.id == obj.id else o for o in spec.objects))
    world = world_loader.load_spec(spec)
    actor = world.actor(obj.id)
    body = actor._objs[0].find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
    robot = robot_for(world)
    robot.step(n=20)  # settled on its support
    start = np.asarray(actor.pose.sp.p, dtype=float)
    long_axis = actor.pose.sp.to_transformation_matrix()[:3, 0]
    body.set_angular_velocity((3.0 * long_axis).tolist())
    robot.step(n=100)
    moved = float(np.linalg.norm(np.asarray(actor.pose.sp.p, dtype=float)[:2] - start[:2]))
    assert moved < 0.02, moved


def test_a_roll_joint_driven_past_two_pi_follows_its_target(world_loader):
    """PhysX keeps a continuous joint's position within (-2*pi, 2*pi]: driven past it, the reading jumped by
    4*pi and the position drive whirled the arm two turns back (a can swept 2 m off a washing machine). The
    env's Fetch has unwrapped roll joints (worlds/fetch_urdf.py)."""
    from skills.robot import robot_for

    world = world_loader.load("w100")
    robot = robot_for(world)
    start = robot.arm_qpos().copy()
    goal = start.copy()
    joint = 6  # the wrist's roll (the tucked arm's upper arm cannot roll far: the forearm meets the body)
    goal[joint] -= 8.0
    robot.follow([start + (goal - start) * t for t in np.linspace(0.0, 1.0, 120)[1:]], settle=20)
    assert abs(robot.arm_qpos()[joint] - goal[joint]) < 0.1, robot.arm_qpos()[joint]


def test_the_finger_pads_grip_objects_with_a_rubber_pads_friction(world_loader):
    """PhysX averages the two materials' coefficients: ManiSkill's finger pads (2.0) held the objects (0.3)
    with 1.15, and a jar pinched by its wall or a kettle by its knob pivoted between the fingers and fell on
    the way (0 of 5 carried in replays; 3 of 3 with the env's pads)."""
    import sapien

    world = world_loader.load("w100")
    fingers = [s.get_physical_material().static_friction for link in world.base.agent.robot.get_links()
               if link.name.endswith("gripper_finger_link") for obj in link._objs for s in obj.get_collision_shapes()]
    actor = world.actor(world.spec.objects[0].id)
    body = actor._objs[0].find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
    objects = [s.get_physical_material().static_friction for s in body.get_collision_shapes()]
    assert len(fingers) == 2 and objects
    assert min((f + o) / 2 for f in fingers for o in objects) >= 1.4
