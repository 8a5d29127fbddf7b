"""The perception skills' geometry (skills/perception.py) on synthetic views, without the simulator; and the
role contract's Sighting."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sapien

from plugins.roles.skills import Sighting
from plugins.rotations import quat_to_matrix
from plugins.types import ContractError, ImageRecord, Pose2D, Selection
from skills import perception

K = np.array([[100.0, 0.0, 64.0], [0.0, 100.0, 64.0], [0.0, 0.0, 1.0]])


def _pitched_camera(pitch: float, at=(0.0, 0.0, 1.4)) -> tuple[float, ...]:
    """A camera pose looking along +x, pitched down by `pitch` (SAPIEN: x forward, z up)."""
    q = (math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0)  # about +y: positive pitch looks down
    return (*at, *q)


def _render(pose, boxes, table_z=0.7, h=128, w=128):
    """Ray-cast depth of a floor, a table top (z = table_z, x in [0.4, 1.4], |y| < 0.6) and axis-aligned
    boxes ((x0, y0, x1, y1, z1) standing on the table, or (..., z1, z0) from z0 up), plus each pixel's label
    (1 table, 2.. boxes)."""
    rot = quat_to_matrix(pose[3:])
    origin = np.asarray(pose[:3])
    u = (np.arange(w) - K[0, 2]) / K[0, 0]
    v = (np.arange(h) - K[1, 2]) / K[1, 1]
    cam = np.stack(np.broadcast_arrays(1.0, -u[None, :], -v[:, None]), -1)
    rays = cam @ rot.T
    best = np.full((h, w), np.inf)
    label = np.zeros((h, w), int)

    def slab(lo, hi, lab):
        with np.errstate(divide="ignore", invalid="ignore"):
            t0 = (np.asarray(lo) - origin) / rays
            t1 = (np.asarray(hi) - origin) / rays
        tmin = np.nanmax(np.minimum(t0, t1), -1)
        tmax = np.nanmin(np.maximum(t0, t1), -1)
        hit = (tmax >= tmin) & (tmin > 0) & (tmin < best)
        best[hit], label[hit] = tmin[hit], lab

    slab((-5, -5, -1), (5, 5, 0.0), 0)
    slab((0.4, -0.6, table_z - 0.04), (1.4, 0.6, table_z), 1)
    for k, (x0, y0, x1, y1, z1, *z0) in enumerate(boxes):
        slab((x0, y0, z0[0] if z0 else table_z), (x1, y1, z1), 2 + k)
    depth = best  # t along a ray whose forward component is 1: the depth along the optical axis
    return np.where(np.isfinite(depth), depth, 0.0), label


def _seen(boxes, pitch=0.9):
    """A rendered view of the table and `boxes`: world points, normals, ground-truth labels."""
    pose = _pitched_camera(pitch)
    depth, label = _render(pose, boxes)
    pts = perception.backproject(depth, K, pose)
    return pts, perception.normals(pts, np.asarray(pose[:3])), label


def _objects(label, pts, nrm):
    return [s for s in perception.segments(label, pts, 5) if perception.is_object(s, pts, nrm, label)]


def test_backprojection_recovers_the_table_height():
    pose = _pitched_camera(0.8)
    depth, label = _render(pose, [])
    pts = perception.backproject(depth, K, pose)
    table = pts[label == 1]
    assert np.median(table[:, 2]) == pytest.approx(0.7, abs=1e-6) and table[:, 2].max() <= 0.7 + 1e-6
    nrm = perception.normals(pts, np.asarray(pose[:3]))
    assert np.nanmedian(nrm[label == 1][:, 2]) > 0.99


def test_cloud_grasp_of_a_square_box_closes_across_a_side_not_its_diagonal():
    """An 8 cm square box turned 0.73 rad: its cloud's covariance has no axis, and closing along one at
    random (42 degrees off, 11 cm across the diagonal) put the fingers on its top."""
    rng = np.random.default_rng(1)
    yaw = 0.73
    a, b = rng.uniform(-0.04, 0.04, (2, 3000))
    x = 1.0 + a * math.cos(yaw) - b * math.sin(yaw)
    y = 0.2 + a * math.sin(yaw) + b * math.cos(yaw)
    g = perception.cloud_grasp(np.stack([x, y, rng.uniform(0.7, 0.82, 3000)], 1), support_z=0.7)
    assert g.width == pytest.approx(0.08, abs=0.006) and g.length == pytest.approx(0.08, abs=0.006)
    assert abs(math.remainder(g.major_yaw - yaw, math.pi / 2)) < 0.05


def test_a_round_object_seen_from_one_side_is_as_wide_as_its_circle():
    """A kettle body 12.8 cm across seen from one side: the cloud is the near half of its side (6.4 cm
    deep) and a handle; its circle says 12.8 cm. A flat face and a box's corner are no circle's arc."""
    rng = np.random.default_rng(2)
    n = 2000
    t = rng.uniform(-math.pi / 2, math.pi / 2, n)  # the half facing a camera on -x
    z = rng.uniform(0.7, 0.86, n)
    side = np.stack([1.0 - 0.064 * np.cos(t), 0.064 * np.sin(t), z], 1)
    handle = np.stack([rng.uniform(0.93, 0.94, 100), rng.uniform(0.07, 0.12, 100), rng.uniform(0.77, 0.79, 100)], 1)
    got = perception.round_width(np.concatenate([side, handle]), support_z=0.7)
    assert got == pytest.approx(0.128, abs=0.006)
    u = rng.uniform(-0.05, 0.05, n)
    face = np.stack([np.full(n, 1.0), u, z], 1)
    assert perception.round_width(face, support_z=0.7) is None
    corner = np.stack([np.where(u < 0, 1.0, 1.0 + u), np.where(u < 0, u, 0.0), z], 1)
    assert perception.round_width(corner, support_z=0.7) is None


def test_a_piece_of_the_grasped_object_is_no_obstacle_a_neighbour_is():
    """The kettle's body, a segment of its own under the lid the grasp is of, lies in the grown cloud; it was
    kept as an obstacle box around the lid and no hand pose was free. A toy 16 cm away stays one."""
    rng = np.random.default_rng(3)

    def seg(label, centre, half):
        pts = np.asarray(centre) + rng.uniform(-1, 1, (400, 3)) * np.asarray(half)
        return perception.Segment(label, 400, pts, pts.mean(0), (0.0, 0.0))

    body, lid = seg(3, (1.0, 0.0, 0.78), (0.05, 0.05, 0.08)), seg(2, (1.0, 0.0, 0.87), (0.03, 0.03, 0.01))
    toy = seg(6, (1.0, 0.16, 0.74), (0.03, 0.03, 0.03))
    cloud = np.concatenate([lid.points, body.points])
    assert perception.part_of(body, cloud) and not perception.part_of(toy, cloud)


def test_an_elongated_knob_is_grasped_across_its_short_side_first():
    """A kettle's knob, 8 x 1.9 cm, reached along its short side: the most natural wrist closes along its
    length (the fingers 7.9 cm apart on its small ends, where it slipped out); across its 1.9 cm comes first."""
    from skills.approach import top_down_candidates

    cands = top_down_candidates(1.0, 0.0, 1.2, 0.0, (0.08, 0.019), reach_yaw=math.pi / 2)
    assert abs(math.sin(cands[0].closing_yaw)) > 0.99 and cands[0].width == pytest.approx(0.019)
    assert any(abs(math.cos(c.closing_yaw)) > 0.99 for c in cands)  # along its length too, later


def test_cloud_grasp_of_a_rotated_bar_closes_across_it():
    rng = np.random.default_rng(0)
    yaw = 0.6
    a = rng.uniform(-0.1, 0.1, 4000)  # 20 cm long
    b = rng.uniform(-0.02, 0.02, 4000)  # 4 cm wide
    z = rng.uniform(0.7, 0.75, 4000)
    x = 1.0 + a * math.cos(yaw) - b * math.sin(yaw)
    y = 0.2 + a * math.sin(yaw) + b * math.cos(yaw)
    g = perception.cloud_grasp(np.stack([x, y, z], 1), support_z=0.7)
    assert abs(g.x - 1.0) < 0.01 and abs(g.y - 0.2) < 0.01
    assert abs(math.remainder(g.major_yaw - yaw, math.pi)) < 0.05
    assert abs(g.width - 0.04) < 0.01 and abs(g.length - 0.2) < 0.02
    assert abs(g.top - 0.75) < 0.005 and g.bottom == 0.7
    assert abs(math.remainder(g.closing_yaw - yaw - math.pi / 2, math.pi)) < 0.05


def test_one_sided_view_centres_the_footprint_not_the_mean():
    """Seen from the front (-x side) only the front face and the top show: the centre is the footprint's."""
    pose = _pitched_camera(0.9)
    box = (0.9, -0.03, 0.96, 0.03, 0.8)
    depth, label = _render(pose, [box])
    pts = perception.backproject(depth, K, pose)
    g = perception.cloud_grasp(pts[label == 2])
    assert abs(g.x - 0.93) < 0.01 and abs(g.y) < 0.01
    assert abs(g.top - 0.8) < 0.005


def test_objects_are_found_on_their_support_and_matched_by_position():
    pose = _pitched_camera(0.9)
    depth, label = _render(pose, [(0.8, -0.25, 0.86, -0.19, 0.78), (0.95, 0.1, 1.0, 0.15, 0.8)])
    pts = perception.backproject(depth, K, pose)
    nrm = perception.normals(pts, np.asarray(pose[:3]))
    segs = perception.segments(label, pts, 5)
    objects = [s for s in segs if perception.is_object(s, pts, nrm, label)]
    assert sorted(s.label for s in objects) == [2, 3]  # the table top is too wide, the floor is no segment
    assert perception.nearest_segment(objects, (0.97, 0.12, 0.75), 0.1).label == 3
    assert perception.nearest_segment(objects, (0.5, 0.5, 0.75), 0.1) is None
    # pointing: the segment under the pixel, else the one nearest it; no pixel: nearest the image centre
    u, v = (int(c) for c in next(s for s in objects if s.label == 2).pixel_centre)
    assert perception.pointed_segment(label, (u, v), objects).label == 2
    assert perception.pointed_segment(label, None, objects).label in (2, 3)
    assert perception.pointed_segment(label, (0, 0), []) is None


def test_a_patch_level_with_its_support_is_no_object():
    pts, nrm, label = _seen([(0.8, -0.25, 0.86, -0.19, 0.78), (0.95, 0.1, 1.05, 0.2, 0.703)])
    # the 3 mm mat on the table is texture, not something to grasp
    assert [s.label for s in _objects(label, pts, nrm)] == [2]


def test_pointing_at_an_object_merged_into_its_support_gives_its_surface_point():
    pts, nrm, label = _seen([(0.9, -0.03, 0.96, 0.03, 0.76)])
    merged = np.where(label == 2, 1, label)  # a colour segmenter merged the box into the table
    objects = _objects(merged, pts, nrm)
    assert objects == []
    vs, us = np.nonzero(label == 2)
    pixel = (int(us.mean()), int(vs.mean()))
    point, seg = perception.pointed_point(merged, pts, pixel, objects)
    assert seg is None and abs(point[0] - 0.93) < 0.04 and abs(point[1]) < 0.03 and 0.7 < point[2] <= 0.765
    # with the object cut out, pointing anywhere on it gives its segment's centroid
    objects = _objects(label, pts, nrm)
    point, seg = perception.pointed_point(label, pts, pixel, objects)
    assert seg.label == 2 and np.allclose(point, seg.centroid)
    assert perception.pointed_point(label, pts, (500, 500), objects) == (None, None)
    # and found again by height alone: what rises above the table near the expected point
    got = perception.raised_segment(pts, merged, 0.7, (0.93, 0.0), 0.15)
    assert got is not None
    seg, cut = got
    assert seg.label == int(merged.max()) + 1 and (cut == seg.label).sum() == seg.pixels
    assert abs(seg.centroid[0] - 0.93) < 0.03 and abs(seg.centroid[1]) < 0.02 and seg.points[:, 2].max() <= 0.761
    assert perception.raised_segment(pts, merged, 0.7, (0.5, 0.4), 0.15) is None  # nothing rises there


def test_a_wide_body_is_grasped_by_its_neck():
    """A vase-like cloud: a 10 cm body 20 cm high, a 6 cm neck 5 cm high on it. Too wide as a whole; the neck
    slice is spanned, and the finger tips stop above the body."""
    rng = np.random.default_rng(0)

    def cylinder(r, z0, z1, n):
        a, z = rng.uniform(0, 2 * math.pi, n), rng.uniform(z0, z1, n)
        rr = r * np.sqrt(rng.uniform(0, 1, n))
        side = rng.uniform(0, 1, n) < 0.7
        rr[side] = r
        return np.stack([1.0 + rr * np.cos(a), 0.2 + rr * np.sin(a), z], 1)

    cloud = np.concatenate([cylinder(0.05, 0.7, 0.9, 3000), cylinder(0.03, 0.9, 0.95, 1000)])
    whole = perception.cloud_grasp(cloud, 0.7)
    assert min(whole.width, whole.length) > 0.097
    neck = perception.neck_grasp(cloud, 0.7, 0.097)
    assert neck is not None and min(neck.width, neck.length) <= 0.07
    assert 0.895 <= neck.bottom <= 0.93 and abs(neck.top - 0.95) < 0.005
    assert abs(neck.x - 1.0) < 0.01 and abs(neck.y - 0.2) < 0.01
    assert perception.neck_grasp(cylinder(0.06, 0.7, 0.8, 2000), 0.7, 0.097) is None  # a wide drum: no neck


def test_support_plane_is_the_table_and_free_spots_avoid_objects():
    pose = _pitched_camera(0.9)
    box = (0.85, -0.05, 0.95, 0.05, 0.8)
    depth, label = _render(pose, [box])
    pts = perception.backproject(depth, K, pose)
    nrm = perception.normals(pts, np.asarray(pose[:3]))
    plane = perception.support_plane(pts, nrm, (0.9, 0.0))
    assert plane is not None and abs(plane.z - 0.7) < 0.005
    spots = perception.free_spots(plane, pts, radius=0.04, shoulder_xy=(0.0, 0.0), max_reach=1.5)
    assert spots, "the table has room"
    for x, y, *_ in spots:
        assert not (box[0] - 0.04 < x < box[2] + 0.04 and box[1] - 0.04 < y < box[3] + 0.04)
        assert 0.4 + 0.04 <= x <= 1.4 - 0.04 and abs(y) <= 0.6 - 0.04
    # spots with room to spare first (away from the table's edges and the box), nearest the shoulder first
    x, y, *_ = spots[0]
    spare = 0.04 + 0.02 + perception.SPARE_ROOM - 0.015
    assert x - 0.4 >= spare and 1.4 - x >= spare and 0.6 - abs(y) >= spare
    assert not (box[0] - spare < x < box[2] + spare and box[1] - spare < y < box[3] + spare)
    near = min(spots, key=lambda s: s[2])
    assert near[2] < spots[0][2], "the nearest spot is at the front edge: not the first"
    assert perception.free_spots(plane, pts, radius=0.04, shoulder_xy=(0.0, 0.0), max_reach=0.3) == []
    picked = perception.spread(spots, 3)
    assert len(picked) == 3 and all(math.dist(a[:2], b[:2]) >= 0.06 for a in picked for b in picked if a is not b)


def test_pixel_inside_lies_on_the_mask():
    mask = np.zeros((20, 20), bool)
    mask[2:5, 2:18] = True
    mask[2:18, 2:5] = True  # an L: its centroid is off the mask
    u, v = perception.pixel_inside(mask)
    assert mask[v, u]
    assert perception.pixel_inside(np.zeros((3, 3), bool)) is None


def test_sighting_round_trip_drops_ground_truth_and_checks_the_pixel():
    rec = ImageRecord("w1_rec0_c0", "/x/images/a.png", Pose2D(1.0, 2.0, 0.5), camera_pose=(0, 0, 1, 1, 0, 0, 0),
                      visible={"obj1": 30}, bbox={"obj1": (1, 2, 3, 4)}, meta={"depth": "/x/images/a.depth.png"})
    s = Sighting.from_dict(Sighting(rec, (5, 6)).to_dict())
    assert s.pixel == (5, 6) and s.image.visible == {} and s.image.bbox == {}
    assert s.image.meta["depth"] == "/x/images/a.depth.png"
    for bad in ([1], [-1, 2], [1.5, 2], "12"):
        with pytest.raises(ContractError):
            Sighting.from_dict({"image": rec.to_dict(), "pixel": bad})
    sel = Selection.from_dict({"target_image": "a", "receptacle_image": None, "target_pixel": [3, 4]})
    assert sel.target_pixel == (3, 4) and sel.receptacle_pixel is None
    with pytest.raises(ContractError):
        Selection.from_dict({"target_image": "a", "receptacle_image": None, "target_pixel": [3]})


def test_a_plate_on_the_table_is_not_the_surface_the_image_shows():
    """A 26 cm plate 2.5 cm above the table top is a large plane too; an object put on it does not rest on
    the table. The height the selected image shows the surface at picks the table."""
    plate = (0.75, -0.13, 1.01, 0.13, 0.725)
    pts, nrm, _ = _seen([plate])
    highest = perception.support_plane(pts, nrm, (0.9, 0.0), min_area=0.05)
    assert highest is not None and abs(highest.z - 0.725) < 0.005, "the plate is the highest large plane"
    plane = perception.support_plane(pts, nrm, (0.9, 0.0), min_area=0.05, prefer_z=0.71)
    assert plane is not None and abs(plane.z - 0.7) < 0.005
    spots = perception.free_spots(plane, pts, radius=0.04, shoulder_xy=(0.0, 0.0), max_reach=1.5)
    assert spots and not any(0.75 - 0.04 < x < 1.01 + 0.04 and abs(y) < 0.13 + 0.04 for x, y, *_ in spots)


def test_side_grasps_close_across_the_thin_side_at_mid_height():
    """A cereal box on a 1.17 m shelf, its broad face to the robot: the level grasps close across its 6.6 cm
    thickness, the fingers coming from beside it (no hand pointing down reaches above it there), at
    mid-height, the pre-grasp straight back along the approach; too low an object gets none."""
    from skills.approach import SIDE_Z, hand_is_level, side_candidates, top_down

    x, y, bottom, top = 1.0, 0.0, 1.17, 1.44
    cands = side_candidates(x, y, top, bottom, math.pi / 2, (0.197, 0.066), (0.0, 0.0))
    assert cands and all(hand_is_level(c.pose) for c in cands)
    for c in cands:
        m = c.pose.to_transformation_matrix()
        closing = m[:3, 1]
        assert abs(closing[0]) > 0.99, "fingers close along x: across the box's 6.6 cm"
        assert c.width == pytest.approx(0.066)
        assert np.allclose(c.approach, m[:3, 0], atol=1e-5) and abs(c.approach[2]) < 1e-9
        assert bottom + SIDE_Z <= c.pose.p[2] <= top - 0.03
        assert abs(c.pose.p[0] - x) < 1e-5  # along the box's long axis, the palm 3.5 cm inside its end
        assert abs(abs(c.pose.p[1] - y) - (0.197 / 2 - 0.035)) < 1e-5
    assert side_candidates(x, y, bottom + 0.05, bottom, 0.0, (0.05, 0.05), (0.0, 0.0)) == []
    assert not hand_is_level(top_down(x, y, 1.3, 0.0))


def test_a_side_held_object_is_put_down_level_as_it_was_held():
    """The placer's release poses: an object held from the side (or by a leaning hand) is released with the
    hand as it grasped (rolling a level hand over would turn the object upside down), leaning away from the
    shoulder, short of the spot by how far ahead of the fingers the object was; a top-down hold is released
    pointing down."""
    from skills.approach import hand_is_level, level, top_down
    from skills.grasping import hand_hold
    from skills.perception_placing import release_poses

    for up in (True, False):
        tcp = level(1.0, 0.0, 1.0, 0.0, up=up)
        held = hand_hold(tcp, np.array([1.03, 0.0, 0.95]))
        assert abs(abs(held["tilt"]) - math.pi / 2) < 1e-3 and held["ahead"] == pytest.approx(0.03, abs=1e-4)
        assert np.allclose(held["in_hand"], [0.03, 0.0, -0.05 if up else 0.05], atol=1e-4)
        poses = release_poses(held, (2.0, 1.0, 0.8), 0.0, (2.0, 0.0))
        assert len(poses) == 3
        for p in poses:
            m = p.to_transformation_matrix()
            assert hand_is_level(p) and (m[2, 2] > 0.99 if up else m[2, 2] < -0.99)
            assert m[:2, 0] @ np.array([0.0, 1.0]) > 0.9, "leaning away from the shoulder"
            assert np.allclose(p.p[:2] + 0.03 * m[:2, 0], (2.0, 1.0), atol=1e-3) and p.p[2] == pytest.approx(0.8)
    leaning = hand_hold(top_down(1.0, 0.0, 1.0, math.pi / 2, 0.45), np.array([1.0, 0.0, 0.9]))
    assert leaning["tilt"] == pytest.approx(0.45, abs=1e-3)
    again = release_poses(leaning, (2.0, 1.0, 0.8), 0.0, (0.0, 1.0))[0]
    assert np.allclose(again.to_transformation_matrix()[:3, :3],
                       top_down(0, 0, 0, math.pi / 2, 0.45).to_transformation_matrix()[:3, :3], atol=1e-4)
    down = release_poses(hand_hold(top_down(1.0, 0.0, 1.0, 0.3), np.array([1.0, 0.0, 0.9])), (2.0, 1.0, 0.8),
                         0.3, (2.0, 0.0))
    assert all(not hand_is_level(p) and np.allclose(p.p, (2.0, 1.0, 0.8)) for p in down)


def test_a_thin_object_is_grasped_with_the_tips_nearer_its_support():
    """A phone 1 cm thick lying on a table: the finger tips stop 3 mm over the table, so 7 mm of its sides lie
    between them (4 mm with the usual clearance: missed whenever the hand stopped a few millimetres short); a
    kettle's 2 cm knob (a neck: the body below) and anything taller keep the usual clearance."""
    from skills.approach import grasp_height
    from skills.perception_grasping import tip_clearance
    from worlds.fetch import FINGER_TIP, TIP_CLEAR

    bottom, top = 0.80, 0.81
    tips = grasp_height(top, bottom, tip_clearance(top - bottom, True)) - FINGER_TIP
    assert 0.002 <= tips - bottom <= 0.004 and top - tips >= 0.006
    assert tip_clearance(0.01, False) == TIP_CLEAR and tip_clearance(0.035, True) == TIP_CLEAR


def test_fingers_closing_along_the_reach_lean_forward_and_put_the_object_down_as_they_held_it():
    """A toy duck 11 cm long lying across the reach at the back of a counter: only its 5 cm side fits
    between the fingers, which then close along the reach, and a hand pointing down does not get that far.
    The rolled candidates lean the fingers forward (away from the robot) about the closing direction; the
    hold remembers the roll, and the release poses lean the same way again, away from the shoulder, so the
    object comes down upright. A wall's pinch gets none; neither do the natural grasps."""
    from skills.approach import ROLLS, top_down, top_down_candidates
    from skills.grasping import hand_hold
    from skills.perception_placing import leaning_yaws, release_poses

    reach = math.pi / 2  # the robot reaches along +y
    cands = top_down_candidates(0.0, 1.0, 1.06, 0.0, (0.109, 0.051), reach, 0.101, span=(0.98, 1.09))
    rolled = [c for c in cands if c.pose.to_transformation_matrix()[2, 1] > 0.1]
    assert len(rolled) == len(ROLLS) and len(cands) == 2 + len(ROLLS) and cands[-len(ROLLS):] == rolled
    for c, roll in zip(rolled, ROLLS, strict=True):
        m = c.pose.to_transformation_matrix()
        assert np.allclose(m[:3, :3].T @ m[:3, :3], np.eye(3), atol=1e-5) and np.linalg.det(m[:3, :3]) > 0
        assert m[1, 0] == pytest.approx(math.sin(roll), abs=1e-5), "fingers lean forward, along the reach"
        assert m[2, 0] == pytest.approx(-math.cos(roll), abs=1e-5)
        assert m[1, 1] == pytest.approx(math.cos(roll), abs=1e-5)
        assert c.width == pytest.approx(0.051)
    for level in (top_down_candidates(0.0, 1.0, 1.06, 0.0, (0.109, 0.051), reach, 0.101, rolls=()),
                  top_down_candidates(0.0, 1.0, 1.06, 0.0, (0.109, 0.051), reach, 0.101)):  # a rim's pinch
        assert [c.closing_yaw for c in level] == [c.closing_yaw for c in cands[:2]] and len(level) == 2
    # a flat object (a 4 cm sponge): the closing line's rise would take the far finger over its top
    assert len(top_down_candidates(0.0, 1.0, 1.0, 0.0, (0.12, 0.085), reach, 0.101, span=(0.96, 1.0))) == 2
    low = top_down_candidates(0.0, 1.0, 1.0, 0.0, (0.12, 0.06), reach, 0.101, span=(0.96, 1.02))
    assert len(low) == 3 and low[-1].pose.p[2] > 1.0, "raised so that the lower tip clears the support"
    natural = top_down_candidates(0.0, 1.0, 1.06, 0.0, (0.051, 0.109), reach, 0.101, span=(0.98, 1.09))
    assert all(abs(c.pose.to_transformation_matrix()[2, 1]) < 1e-5 for c in natural)

    duck = sapien.Pose([0.0, 1.0, 1.03])
    held = hand_hold(rolled[0].pose, duck)
    assert held["roll"] == pytest.approx(ROLLS[0], abs=1e-5) and held["tilt"] == pytest.approx(0.0, abs=1e-5)
    assert hand_hold(top_down(0.0, 1.0, 1.06, 0.3, 0.45), duck)["roll"] == pytest.approx(0.0, abs=1e-5)
    shoulder = (2.0, 0.0)  # the spot lies along -x from this shoulder: the hand must lean along -x
    # the footprint's yaws the lean allows at the spot (free_spots asks for one of them)
    allowed = leaning_yaws(held, shoulder)(np.array([[1.0, 0.0]]))[0]
    assert math.cos(2 * (allowed[0] - math.pi / 2)) == pytest.approx(1.0), "the duck's length across the reach"
    for yaw in (None, *allowed, allowed[0] + math.pi):
        poses = release_poses(held, (1.0, 0.0, 0.9), 0.0, shoulder, yaw)
        assert poses
        for p in poses:
            m = p.to_transformation_matrix()
            assert m[:2, 0] @ np.array([-1.0, 0.0]) / np.linalg.norm(m[:2, 0]) > 0.9, "leaning away from the shoulder"
            assert math.asin(m[2, 1]) == pytest.approx(ROLLS[0], abs=1e-5) or \
                math.asin(-m[2, 1]) == pytest.approx(ROLLS[0], abs=1e-5)
            # the object's frame comes back upright, over the spot
            obj = p * sapien.Pose(held["in_hand"], held["in_hand_q"])
            assert obj.to_transformation_matrix()[2, 2] == pytest.approx(1.0, abs=1e-5)
            assert np.allclose(obj.p[:2], (1.0, 0.0), atol=1e-5)
            if yaw is not None:  # the footprint lies as the spot asked (either way round)
                ox = obj.to_transformation_matrix()[:2, 0]
                assert abs(ox @ np.array([math.cos(yaw), math.sin(yaw)])) == pytest.approx(1.0, abs=1e-5)


def test_an_object_held_beside_the_hand_is_put_down_centred_on_the_spot():
    """A plate held by its rim hangs 10 cm beside the pointing-down hand: the release poses put its centre,
    not the hand, over the spot, the hand nearer the shoulder first."""
    from skills.approach import top_down
    from skills.grasping import hand_hold
    from skills.perception_placing import release_poses

    grasp = top_down(1.0, 0.0, 0.8, math.pi / 2)  # closing along y: the plate's centre 10 cm along +y
    plate = sapien.Pose([1.0, 0.1, 0.75])
    held = hand_hold(grasp, plate)
    for object_yaw in (None, 0.4):
        poses = release_poses({**held, "yaw_in_hand": 0.0}, (2.0, 1.0, 0.9), math.pi / 2, (2.0, 0.0), object_yaw)
        assert len(poses) >= 2
        for p in poses:
            centre = (p * sapien.Pose(held["in_hand"])).p
            assert np.allclose(centre[:2], (2.0, 1.0), atol=1e-6) and p.p[2] == pytest.approx(0.9)
            assert math.hypot(p.p[0] - 2.0, p.p[1] - 1.0) == pytest.approx(0.1, abs=1e-6)
        dists = [math.hypot(p.p[0] - 2.0, p.p[1]) for p in poses]
        assert dists == sorted(dists) and dists[0] < 1.0


def test_a_block_that_turned_flat_between_the_fingers_is_still_held_one_that_slid_out_is_not():
    """A 5.6 cm block closed on across a corner (7.4 cm) turned flat in the hand on the way (6.4 cm): still
    held (it was taken for a slip, and the retry looked for it on the table). A bottle held round its 7 cm
    body that slid down to its 3 cm neck, and fingers closed on nothing, are not."""
    from skills.perception_grasping import SeenHold

    class Fingers:  # what SeenHold.still reads of the robot
        def __init__(self, opening):
            self.opening = opening

        def step(self, n=1):
            pass

        def gripper_opening(self):
            return self.opening

    def still(seen_width, at_close, now):
        hold = SeenHold(perception.CloudGrasp(1.0, 0.0, 0.0, seen_width, seen_width + 0.01, 0.8, 0.74))
        hold.opening = at_close
        return hold.still(Fingers(now))

    assert still(0.067, 0.074, 0.0645)
    assert not still(0.072, 0.07, 0.03)
    assert not still(0.067, 0.074, 0.001)
    assert still(0.067, 0.07, 0.069)


def test_the_planner_carries_the_seen_box_upright_whatever_the_hand_points():
    """The box the planner carries for a held object (SeenHold.carry_box) stands as the object stood: 20 cm
    tall along the world's z, whether the hand points down or grasped it from the side (the box was once
    given in the hand's axes, which lay a tall object down in the planner, and carry moves dragged it
    through the shelf it stood on)."""
    from skills.approach import level, top_down
    from skills.perception_grasping import SeenHold

    class Hand:  # the one thing SeenHold.closed reads of the robot
        def __init__(self, pose):
            self.pose = pose

        def tcp_pose(self):
            return self.pose

    seen = perception.CloudGrasp(1.0, 0.0, 0.4, 0.05, 0.1, 1.2, 1.0)
    for pose in (top_down(1.0, 0.0, 1.17, 0.4 + math.pi / 2), level(0.97, 0.0, 1.1, 0.0)):
        hold = SeenHold(seen)
        hold.closed(Hand(pose))
        size, offset = hold.carry_box(None)
        box = pose * offset
        m = box.to_transformation_matrix()[:3, :3]
        extent = np.abs(m) @ np.asarray(size)  # the box's extent along the world axes
        assert extent[2] == pytest.approx(0.2, abs=1e-4)
        assert np.allclose(box.p, (1.0, 0.0, 1.1), atol=1e-4)
        assert math.atan2(m[1, 0], m[0, 0]) == pytest.approx(0.4, abs=1e-4)  # along the object's axis


def test_a_long_object_fits_a_gap_its_disk_does_not():
    """An 18 cm wide free strip between two low boxes on the table: a phone (15 x 7 cm) put down along the
    strip fits, the disk around its footprint (8.3 cm radius) does not; the spot says which way it fits, and
    the release turns the hand so that the phone lies that way."""
    from skills.grasping import hand_hold
    from skills.perception_placing import release_poses

    walls = [(0.4, -0.6, 1.4, -0.09, 0.75), (0.4, 0.09, 1.4, 0.6, 0.75)]
    pts, nrm, _ = _seen(walls)
    plane = perception.support_plane(pts, nrm, (0.9, 0.0), prefer_z=0.7)
    assert plane is not None and abs(plane.z - 0.7) < 0.005
    radius = 0.5 * math.hypot(0.15, 0.07)
    assert perception.free_spots(plane, pts, radius, (0.0, 0.0), 1.5) == []
    spots = perception.free_spots(plane, pts, radius, (0.0, 0.0), 1.5, footprint=(0.15, 0.07))
    assert spots and all(abs(y) < 0.02 and abs(math.remainder(yaw, math.pi)) < 0.01 for _, y, _, yaw in spots)
    from skills.approach import top_down

    # held across its long axis (the fingers close across the phone's width): the object's x axis lies a
    # quarter turn from the closing direction
    tcp = top_down(0.0, 0.0, 1.0, math.pi / 2)
    phone = sapien_pose_with_yaw(0.0, 0.0, 0.95, 0.0)
    held = {**hand_hold(tcp, phone), "length": 0.15, "width": 0.07}
    x, y, _, yaw = spots[0]
    (release,) = release_poses(held, (x, y, 0.8), 0.0, (0.0, 0.0), yaw)
    closing = release.to_transformation_matrix()[:3, 1]
    assert abs(closing[0]) < 1e-3, "the fingers close across the strip: the phone lies along it"


def test_a_long_object_held_by_a_leaning_hand_fits_where_the_lean_lays_it():
    """A phone held from the side, along the lean: the leaning hand lays it along the direction it reaches
    in, so it fits the 18 cm strip reached along from its end (as a disk it fits nowhere), and nowhere when
    the strip is reached across from beside it; the release leans the way that lays it along the strip."""
    from skills.approach import top_down
    from skills.grasping import hand_hold
    from skills.perception_placing import leaning_yaws, release_poses

    walls = [(0.4, -0.6, 1.4, -0.09, 0.75), (0.4, 0.09, 1.4, 0.6, 0.75)]
    pts, nrm, _ = _seen(walls)
    plane = perception.support_plane(pts, nrm, (0.9, 0.0), prefer_z=0.7)
    held = {**hand_hold(top_down(0.5, 0.0, 1.0, math.pi / 2, math.pi / 2), sapien_pose_with_yaw(0.55, 0.0, 1.0, 0.0)),
            "length": 0.15, "width": 0.07}
    radius = 0.5 * math.hypot(0.15, 0.07)

    def spots(shoulder):
        return perception.free_spots(plane, pts, radius, shoulder, 1.5, footprint=(0.15, 0.07),
                                     yaw_of=leaning_yaws(held, shoulder))

    along = spots((0.0, 0.0))
    assert along and all(abs(y) < 0.02 and abs(math.remainder(yaw, math.pi)) < 0.3 for _, y, _, yaw in along)
    assert spots((0.9, -1.0)) == []
    x, y, _, yaw = along[0]
    (release,) = release_poses(held, (x, y, 0.8), 0.0, (0.0, 0.0), yaw)
    lean = release.to_transformation_matrix()[:3, 0]
    assert lean[0] > 0.9, "leaning out along the strip, away from the shoulder"
    assert abs(math.remainder(math.atan2(lean[1], lean[0]) - yaw, math.pi)) < 1e-6


def test_a_receptacle_pointed_at_on_its_front_is_expected_at_its_top():
    """A washing machine 0.8 m high seen from the robot's head, the user pointing at its door: the segment is
    the front and a door ledge (a small level face at 0.64 m); the surface to put things on is the top, a
    segment of its own above it in the image (the door's ledge was taken for it, and no furniture was
    found under it)."""
    from types import SimpleNamespace

    from skills.perception_placing import expected_surface_point

    pose = _pitched_camera(0.35, at=(0.0, 0.0, 1.05))
    depth, label = _render(pose, [(0.6, -0.3, 1.2, 0.3, 0.8, 0.0), (0.57, -0.15, 0.6, 0.15, 0.64, 0.3)], table_z=-0.5)
    pts = perception.backproject(depth, K, pose)
    nrm = perception.normals(pts, np.asarray(pose[:3]))
    with np.errstate(invalid="ignore"):
        top = (label == 2) & (nrm[..., 2] > perception.UP)
    segments = np.where((label >= 2) & ~top, 7, np.where(top, 8, 0))
    vs, us = np.nonzero(segments == 7)
    pixel = (int(np.median(us)), int(vs.max()) - 3)
    assert segments[pixel[1], pixel[0]] == 7 and (top.sum() > 50)
    got = expected_surface_point(SimpleNamespace(points=pts, normals=nrm), segments, pixel)
    assert got is not None and got[2] == pytest.approx(0.8, abs=0.01) and 0.6 < got[0] < 1.2


def sapien_pose_with_yaw(x, y, z, yaw):
    import sapien

    return sapien.Pose([x, y, z], [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def test_a_retry_takes_only_what_could_be_the_object_that_slipped():
    """After a slip the grasper looks again around where it grasped; what it finds there must not be larger
    than what it first saw (a neighbour, once the target fell to the floor), and may be smaller (the first
    look merged a 9 cm toy with what stood behind it), or lie on its side."""
    from skills.perception_grasping import looks_alike

    assert looks_alike((0.09, 0.04, 0.04), (0.33, 0.24, 0.1))
    assert looks_alike((0.05, 0.11, 0.05), (0.04, 0.10, 0.05))
    assert not looks_alike((0.18, 0.14, 0.07), (0.04, 0.10, 0.05))
    assert not looks_alike((0.04, 0.30, 0.05), (0.04, 0.10, 0.05))
    assert looks_alike((0.07, 0.24, 0.07), (0.235, 0.07, 0.07))  # toppled: lying as long as it stood high


def test_a_head_of_another_colour_is_grasped_with_the_body_it_stands_on():
    """A spray bottle: a 7 cm body 17 cm high, its trigger head (another segment) on top. Alone the head
    "stands" on the body's top; with its body it stands on the table. A cube on a flat book stays alone."""
    body, head = (0.9, -0.035, 0.97, 0.035, 0.87), (0.92, -0.015, 0.95, 0.015, 0.895, 0.87)
    pts, nrm, label = _seen([body, head])
    segs = perception.segments(label, pts, 3)
    top = next(s for s in segs if s.label == 3)
    assert perception.support_below(top, pts, nrm, label) == pytest.approx(0.87, abs=0.005)  # the premise
    whole, merged = perception.with_its_body(top, pts, nrm, label, segs)
    assert whole.label == 3 and whole.pixels == (label >= 2).sum() and not (merged == 2).any()
    support = perception.support_below(whole, pts, nrm, merged)
    assert support == pytest.approx(0.7, abs=0.005)
    g = perception.cloud_grasp(whole.points, support)
    assert g.top == pytest.approx(0.895, abs=0.005) and g.bottom == pytest.approx(0.7)
    assert abs(g.x - 0.935) < 0.01 and abs(g.y) < 0.01
    book, cube = (0.85, -0.1, 1.05, 0.1, 0.73), (0.93, -0.03, 0.99, 0.03, 0.79, 0.73)
    pts, nrm, label = _seen([book, cube])
    segs = perception.segments(label, pts, 3)
    alone = next(s for s in segs if s.label == 3)
    assert perception.with_its_body(alone, pts, nrm, label, segs)[0] is alone


def test_segment_checks_come_in_bisection_order_and_cover_every_step():
    """The shortcut's collision checks of a segment: every control step once, the end and the middle first
    (a blocked segment is mostly blocked in its middle: found in a few checks, a 3.4 s plan took 1.3 s)."""
    from skills.motion import bisection_order

    for n in (0, 1, 2, 3, 7, 100):
        assert sorted(bisection_order(n)) == list(range(n))
    order = bisection_order(101)
    assert order[:2] == [100, 49] and set(order[:7]) == {100, 49, 24, 74, 11, 36, 61}



def _cloud_of(boxes, pitch=0.9):
    pts, _, label = _seen(boxes, pitch)
    keep = label >= 2
    return pts[keep]


def test_a_vessel_too_wide_to_span_is_pinched_by_its_near_wall():
    """A 24 x 24 cm tray (1 cm walls, 3.5 cm high, floor 8 mm thick) seen from the robot's side: pinched on
    the wall nearest the shoulder, closing across that wall, finger tips above the floor; a book lying flat
    (a solid slab) is no vessel, and a stepped dome (its top in the middle, like a ball) has no rim."""
    x0, x1, y0, y1, top = 0.9, 1.14, -0.12, 0.12, 0.735
    tray = [(x0, y0, x1, y1, 0.708), (x0, y0, x0 + 0.01, y1, top), (x1 - 0.01, y0, x1, y1, top),
            (x0, y0, x1, y0 + 0.01, top), (x0, y1 - 0.01, x1, y1, top)]
    cloud = _cloud_of(tray)
    g = perception.rim_grasp(cloud, 0.7, (0.1, 0.0), 0.1)
    assert g is not None
    assert abs(g.x - (x0 + 0.005)) < 0.006 and abs(g.y) < 0.03, (g.x, g.y)
    assert abs(math.sin(g.major_yaw)) > 0.99  # the rim runs along y: the fingers close along x
    assert 0.004 <= g.width <= 0.02 and abs(g.top - top) < 0.004
    assert g.bottom >= 0.708 - 0.003 and g.top - (g.bottom + perception.TIP_CLEAR) >= perception.RIM_MIN_PAD
    # from the side of the shoulder the pinch moves to the wall facing it
    side = perception.rim_grasp(cloud, 0.7, (1.02, -1.0), 0.1)
    assert side is not None and abs(side.y - (y0 + 0.005)) < 0.006 and abs(math.cos(side.major_yaw)) > 0.99
    assert perception.is_vessel(cloud, perception.cloud_grasp(cloud, 0.7))
    book = _cloud_of([(0.9, -0.08, 1.13, 0.08, 0.735)])
    dome = _cloud_of([(1.02 - r, -r, 1.02 + r, r, 0.7 + h) for r, h in ((0.08, 0.03), (0.06, 0.06), (0.045, 0.09),
                                                                         (0.03, 0.11))])
    assert not perception.is_vessel(book, perception.cloud_grasp(book, 0.7))
    for solid in (book, dome):  # a flat top; a top in the middle
        assert perception.rim_grasp(solid, 0.7, (0.1, 0.0), 0.1) is None


def test_a_piece_resting_on_nothing_but_its_object_joins_it_from_farther():
    """A bowl's lit outer wall and its shaded inside, 3 cm apart with the rim between them unseen, are one
    cloud; a neighbour standing on the support as close is not taken in, nor its cap (which floats, but on
    the neighbour's body)."""
    rng = np.random.default_rng(4)

    def seg(label, lo, hi):
        pts = rng.uniform(lo, hi, (300, 3))
        return perception.Segment(label, len(pts), pts, pts.mean(0), (0.0, 0.0))

    wall = seg(1, (1.0, -0.1, 0.70), (1.01, 0.1, 0.78))  # stands on the support at 0.70
    inside = seg(2, (1.04, -0.08, 0.73), (1.15, 0.08, 0.77))  # 3 cm beyond it, 3 cm over the support
    neighbour = seg(3, (0.96, 0.13, 0.70), (1.0, 0.2, 0.8))  # 3 cm beside the wall, on the support
    cap = seg(4, (0.96, 0.11, 0.80), (1.0, 0.2, 0.82))  # the neighbour's cap: floating, but on its body
    cloud = perception.grow_cloud(wall, [inside, neighbour, cap], 0.70)
    assert len(cloud) == 600 and cloud[:, 0].max() > 1.1
    alone = perception.grow_cloud(inside, [wall, neighbour, cap], 0.70)  # seeded on the floating piece
    assert len(alone) == 600
    # loose points (pixels the segmenter left out) join one by one along a run from the object, no further
    run = np.stack([np.full(20, 1.005), np.linspace(0.1, 0.19, 20), np.full(20, 0.75)], 1)  # 5 mm apart
    far = np.array([[1.3, 0.0, 0.75]])
    grown = perception.grow_cloud(wall, [], 0.70, loose=np.concatenate([run, far]))
    assert len(grown) == 320
    # a plate's floor 2.5 cm from its rim's outer face, the rim's top left out by the segmenter: the floor
    # joins once the loose points between them have
    floor = seg(5, (1.035, -0.1, 0.712), (1.2, 0.1, 0.714))
    rim_top = np.stack([np.linspace(1.011, 1.033, 6), np.zeros(6), np.linspace(0.75, 0.716, 6)], 1)
    assert len(perception.grow_cloud(wall, [floor], 0.70)) == 300
    assert len(perception.grow_cloud(wall, [floor], 0.70, loose=rim_top)) == 606


def test_a_turned_trays_cloud_grows_over_its_whole_rim_and_its_other_half():
    """A 36 x 26 cm tray turned 45 degrees: its box in world axes is 0.62 m across the corners, its own extent
    0.44 m. The rim's loose points all join (the growth stopped at the box's diagonal, halfway along the near
    wall), and so does the floor's other half, cut off by the divider, although 7 % of its pixels bled
    over the open edge onto the table."""
    rng = np.random.default_rng(7)
    turn = np.array([[math.cos(math.pi / 4), -math.sin(math.pi / 4)], [math.sin(math.pi / 4), math.cos(math.pi / 4)]])

    def tray_frame(local_xy: np.ndarray, z: np.ndarray) -> np.ndarray:
        return np.column_stack([local_xy @ turn.T + np.array([1.0, 0.0]), z])

    n = 400
    near_floor = tray_frame(rng.uniform((-0.17, -0.12), (0.17, -0.01), (n, 2)), np.full(n, 0.712))
    seed = perception.Segment(1, n, near_floor, near_floor.mean(0), (0.0, 0.0))
    t = rng.uniform(-1.0, 1.0, 1200)
    rim = np.concatenate([np.column_stack([0.18 * t[:600], np.full(600, -0.13)]),  # the near wall
                          np.column_stack([np.full(300, 0.18), 0.065 * (t[600:900] - 1.0)]),  # the short ones
                          np.column_stack([np.full(300, -0.18), 0.065 * (t[900:] - 1.0)])])  # near halves
    loose = tray_frame(rim, rng.uniform(0.712, 0.74, len(rim)))
    assert perception.xy_extent(loose) == pytest.approx(math.hypot(0.36, 0.13), abs=0.01)
    cloud = perception.grow_cloud(seed, [], 0.70, loose=loose)
    assert len(cloud) == n + len(loose)
    far_xy = rng.uniform((-0.17, 0.0), (0.17, 0.13), (n, 2))
    z = np.where(np.arange(n) < 28, 0.70, 0.712)  # 7 % on the table
    far_floor = tray_frame(far_xy, z)
    other = perception.Segment(2, n, far_floor, far_floor.mean(0), (0.0, 0.0))
    far_walls = tray_frame(np.column_stack([np.repeat([0.18, -0.18], 150), rng.uniform(0.0, 0.13, 300)]),
                           rng.uniform(0.712, 0.74, 300))
    everything = np.concatenate([loose, far_walls])
    assert len(perception.grow_cloud(seed, [other], 0.70, loose=everything)) == 2 * n + len(everything)


def test_a_pointed_surface_point_picks_the_object_it_lies_on_not_the_nearest_centroid():
    """A plate pointed at on its rim in a far view: the point is 9 cm from the plate's centre and 7 cm from a
    cup's beside it. The plate's surface passes through the point; the cup's does not."""
    rng = np.random.default_rng(5)

    def seg(label, pts):
        return perception.Segment(label, len(pts), pts, pts.mean(0), (0.0, 0.0))

    a, r = rng.uniform(0, 2 * math.pi, 800), 0.088 * np.sqrt(rng.uniform(0, 1, 800))
    plate = seg(1, np.stack([4.17 + r * np.cos(a), 1.68 + r * np.sin(a), np.full(800, 0.915)], 1))
    b = rng.uniform(0, 2 * math.pi, 300)
    cup = seg(2, np.stack([4.29 + 0.028 * np.cos(b), 1.58 + 0.028 * np.sin(b), rng.uniform(0.9, 0.955, 300)], 1))
    point = (4.255, 1.655, 0.915)
    assert perception.nearest_segment([plate, cup], point, 0.15).label == 2  # by centroid: the cup
    assert perception.touched_segment([plate, cup], point, 0.15).label == 1
    assert perception.touched_segment([plate, cup], (5.0, 1.0, 0.9), 0.15) is None


def test_pointing_at_a_small_object_merged_into_its_support_gives_a_point_on_it_not_behind_it():
    """A 2 cm object a colour segmenter merged into the table: the pointed pixel's window holds more table
    (farther away) than object, and their median lay 45 cm behind a toy duck in a room view; the point is
    the one under the pixel, with its near neighbours in depth."""
    pts, nrm, label = _seen([(0.92, -0.01, 0.94, 0.01, 0.76)])
    vs, us = np.nonzero(label == 2)
    assert 0 < len(vs) < 49  # fewer pixels than the pointing window
    merged = np.where(label == 2, 1, label)
    pixel = (int(np.median(us)), int(np.median(vs)))
    point, seg = perception.pointed_point(merged, pts, pixel, _objects(merged, pts, nrm))
    assert seg is None and abs(point[0] - 0.93) < 0.015 and abs(point[1]) < 0.015 and point[2] > 0.705, point


def test_a_front_pointed_at_below_its_top_gives_the_top_edge():
    """A cabinet 1.15 m high seen from a camera at 1.05 m, below its top: the image shows no part of the top,
    and the user points at the middle of its front. The placer looks for the top at the front's upper edge,
    just behind it (`front_top`), where the map has the cabinet; pointing at the floor gives nothing."""
    from types import SimpleNamespace

    from skills.perception_placing import FACE_IN, front_top

    pose = _pitched_camera(0.1, at=(0.0, 0.0, 1.05))
    depth, label = _render(pose, [(0.8, -0.4, 1.3, 0.4, 1.15, 0.0)], table_z=-0.5)
    pts = perception.backproject(depth, K, pose)
    view = SimpleNamespace(points=pts, normals=perception.normals(pts, np.asarray(pose[:3])))
    vs, us = np.nonzero(label == 2)
    pixel = (int(np.median(us)), int(np.median(vs)))
    got = front_top(view, pixel)
    assert got is not None
    assert got[2] == pytest.approx(1.15, abs=0.02)
    assert got[0] == pytest.approx(0.8 + FACE_IN, abs=0.01)
    floor = np.nonzero((label == 0) & (pts[..., 2] < 0.01))
    assert front_top(view, (int(floor[1][0]), int(floor[0][0]))) is None


def test_a_side_panel_pointed_at_near_its_edge_gives_its_top_beside_the_column():
    """A shelf's side panel (the plane x = 1, facing -x) seen at a slant: above the pointed pixel the column runs
    into the open front (points far inside), while the panel's top edge, 1.17 m, is in the columns beside it."""
    from types import SimpleNamespace

    from skills.perception_placing import front_top

    h, w = 40, 40
    pts = np.full((h, w, 3), np.nan)
    nrm = np.zeros((h, w, 3))
    for v in range(h):
        for u in range(w):
            z = 1.17 - 0.02 * v  # row 0 at the top
            if u >= 20 or v >= 25:  # the panel: every row beside the pointed column, its lower rows below it
                pts[v, u], nrm[v, u] = (1.0, 0.5 + 0.005 * u, z), (-1.0, 0.0, 0.0)
            else:  # through the open front: the far side panel
                pts[v, u], nrm[v, u] = (2.2, 0.5 + 0.005 * u, z), (-1.0, 0.0, 0.0)
    got = front_top(SimpleNamespace(points=pts, normals=nrm), (15, 35))
    assert got is not None and got[2] == pytest.approx(1.17, abs=0.02)
    assert got[0] == pytest.approx(1.05, abs=1e-6)


def test_a_front_with_no_top_seen_is_not_given_another_furnitures_top_beside_it():
    """A counter seen end-on from 3 m, its top hidden: the user points at its front (a vertical face). Beside
    it in the image lies the top of something 1.3 m beyond it (a box on a washing machine), which the
    fallback for an unreadable segment took for the counter's surface; it counts only near the pointed
    segment (TOP_NEAR), and with nothing there the placer goes to the front's top edge (`front_top`)."""
    from types import SimpleNamespace

    from skills.perception_placing import expected_surface_point

    def view(beyond: float):
        h, w = 40, 40
        pts, nrm = np.full((h, w, 3), np.nan), np.zeros((h, w, 3))
        labels = np.zeros((h, w), dtype=np.int32)
        for v in range(h):
            for u in range(w):
                if u < 20:  # the front: the plane x = 1 facing -x, 0.39 to 1.17 m high
                    pts[v, u], nrm[v, u], labels[v, u] = (1.0, 0.5 + 0.005 * u, 1.17 - 0.02 * v), (-1, 0, 0), 7
                else:  # an upward-facing top at 0.9 m, `beyond` metres behind the front
                    pts[v, u], nrm[v, u], labels[v, u] = (1.0 + beyond, 0.5 + 0.005 * u, 0.9), (0, 0, 1), 8
        return SimpleNamespace(points=pts, normals=nrm), labels

    far, labels = view(1.3)
    assert expected_surface_point(far, labels, (15, 20)) is None
    near, labels = view(0.3)  # what lies close behind the front may be its top
    got = expected_surface_point(near, labels, (15, 20))
    assert got is not None and got[2] == pytest.approx(0.9) and got[0] == pytest.approx(1.3)


def test_a_top_found_from_a_fronts_edge_may_lie_higher_than_that_edge():
    """A 1.10 m shelf seen from its side: its front's top edge (front_top) was seen at 1.057 m. The fresh view
    holds the top at 1.10 m and a board at 0.57 m; the top is the surface (the board was taken while the top
    had to lie within 4 cm of the edge, as a surface the image shows does)."""
    from skills.perception_placing import receptacle_plane

    xs, ys = np.meshgrid(np.arange(0.82, 1.78, 0.01), np.arange(-0.18, 0.18, 0.01))
    grid = np.column_stack([xs.ravel(), ys.ravel()])
    pts = np.concatenate([np.column_stack([grid, np.full(len(grid), z)]) for z in (1.10, 0.574)])
    nrm = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    footprint, expected = (0.8, -0.2, 1.8, 0.2), np.array([1.3, 0.0, 1.057])
    top = receptacle_plane(pts, nrm, footprint, expected, front=True)
    assert top is not None and abs(top.z - 1.10) < 0.005
    board = receptacle_plane(pts, nrm, footprint, expected, front=False)
    assert board is not None and abs(board.z - 0.574) < 0.005
    assert receptacle_plane(pts, nrm, (3.0, 3.0, 4.0, 4.0), expected, front=True) is None  # not over its map


def test_a_plate_looks_round_from_above_a_book_or_a_tray_does_not():
    """A plate's footprint leaves its rectangle's corners empty (it is put down as a disk, which needs less room
    than its square); a book's or a tray's fills them, and a long oval is no disk either."""
    rng = np.random.default_rng(3)

    def cloud(xy: np.ndarray) -> np.ndarray:
        return np.column_stack([xy + np.array([1.0, 0.3]), rng.uniform(0.70, 0.72, len(xy))])

    ring = rng.uniform(0.0, 2 * math.pi, 1500)
    r = 0.135 * np.sqrt(rng.uniform(0.0, 1.0, 1500))
    plate = cloud(np.column_stack([r * np.cos(ring), r * np.sin(ring)]))
    book = cloud(rng.uniform((-0.115, -0.08), (0.115, 0.08), (1500, 2)))
    square = cloud(rng.uniform(-0.12, 0.12, (1500, 2)))
    oval = cloud(np.column_stack([1.6 * r * np.cos(ring), r * np.sin(ring)]))
    assert perception.looks_round(plate, perception.cloud_grasp(plate, 0.70))
    for other in (book, square, oval):
        assert not perception.looks_round(other, perception.cloud_grasp(other, 0.70))
