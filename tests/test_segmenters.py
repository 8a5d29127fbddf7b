"""The `segmenter` role: its built-ins, the overlay that paints their masks, and ground truth kept away from
retrievers."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from orchestrator.hosts import RetrievalHost
from plugins import PluginError, Registry
from plugins.roles.segmentation import SegmentationError
from plugins.types import Exploration, ImageRecord, Pose2D, Query
from retrieval.encoders import SegOverlay, overlay_masks
from retrieval.oracle_masks import OracleMasks
from retrieval.segmenters import RGBDSegmenter, make_segmenter, relabel_spatial


def _record(path, seg_path=None, camera_pose=(), **kw) -> ImageRecord:
    meta = {"seg": str(seg_path)} if seg_path else {}
    return ImageRecord(image_id="i0", path=str(path), base_pose=Pose2D(0.0, 0.0, 0.0), camera_pose=camera_pose,
                       meta=meta, **kw)


def _entities() -> np.ndarray:
    """Three entities (ids 3, 7, 12) and a 4-pixel speck (id 9) on a 40×40 background."""
    seg = np.zeros((40, 40), np.uint16)
    seg[20:30, 5:15] = 7
    seg[2:8, 25:35] = 3
    seg[12:18, 12:30] = 12
    seg[35:37, 35:37] = 9
    return seg


def test_both_builtins_are_registered_with_an_oracle_description():
    reg = Registry()
    assert {"oracle-masks", "rgbd"} <= set(reg.names("segmenter"))
    assert "oracle" in reg.get("segmenter", "oracle-masks").provided.description
    assert "oracle" not in reg.get("segmenter", "rgbd").provided.description
    assert "segmenter" in {e.role for e in reg.entries()}  # `plugins list` shows them


def test_oracle_masks_carry_no_entity_ids(tmp_path):
    seg = _entities()
    permuted = np.zeros_like(seg)
    for old, new in {3: 40, 7: 1, 12: 2, 9: 5}.items():
        permuted[seg == old] = new
    rgb = np.zeros((40, 40, 3), np.uint8)
    out = []
    for name, s in (("a", seg), ("b", permuted)):
        Image.fromarray(s).save(tmp_path / f"{name}.seg.png")
        record = _record(tmp_path / "x.png", tmp_path / f"{name}.seg.png")
        out.append(OracleMasks(min_pixels=5).segment(rgb, None, record))
    np.testing.assert_array_equal(out[0], out[1])
    labels = out[0]
    assert labels.dtype == np.int32 and sorted(np.unique(labels)) == [0, 1, 2, 3]
    assert labels[2, 25] == 1 and labels[12, 12] == 2 and labels[20, 5] == 3  # raster order of first pixel
    assert labels[35, 35] == 0  # the speck is under min_pixels
    # without meta.seg it reads <image>.seg.png beside the image
    Image.fromarray(seg).save(tmp_path / "c.seg.png")
    np.testing.assert_array_equal(OracleMasks(min_pixels=5).segment(rgb, None, _record(tmp_path / "c.png")), labels)


def test_relabel_depends_only_on_which_pixels_share_a_label():
    seg = _entities().astype(np.int64)
    assert np.array_equal(relabel_spatial(seg), relabel_spatial(seg * 1000 + 17 * (seg > 0)))
    assert relabel_spatial(np.zeros((3, 3), int)).max() == 0


def test_rgbd_fast_helpers_give_numpys_bits():
    """The segmenter's per-pixel helpers stand in for numpy's general routines: the same bits, so the
    segments (and every feature cached from them) do not change with the speed-up."""
    from retrieval.segmenters import _cross3, _dot3, _label_extremes, _norm3

    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(2, 37, 41, 3))
    assert np.array_equal(_cross3(a, b), np.cross(a, b))
    assert np.array_equal(_norm3(a), np.linalg.norm(a, axis=-1))
    assert np.array_equal(_dot3(a, b), (a * b).sum(-1))
    labels = rng.integers(0, 9, 500)
    values = rng.normal(size=(500, 3))
    lo, hi = _label_extremes(labels, values, 11)  # labels 9 and 10 have no pixel
    want_lo, want_hi = np.full((11, 3), np.inf), np.full((11, 3), -np.inf)
    np.minimum.at(want_lo, labels, values)
    np.maximum.at(want_hi, labels, values)
    assert np.array_equal(lo, want_lo) and np.array_equal(hi, want_hi)
    empty_lo, empty_hi = _label_extremes(np.zeros(0, int), np.zeros((0, 3)), 2)
    assert np.isinf(empty_lo).all() and np.isinf(empty_hi).all()


def _ray_cast_scene(h=96, w=96, fov_y=1.2):
    """A camera 1.1 m up, pitched 0.7 rad down, looking along +x at a grey table top (plane z = 0.7) with
    two grey boxes standing on it: same colour everywhere, so only the geometry separates them."""
    pitch = 0.7
    f = (h / 2) / np.tan(fov_y / 2)
    u = (np.arange(w) - (w - 1) / 2) / f
    v = (np.arange(h) - (h - 1) / 2) / f
    cam = np.stack(np.broadcast_arrays(1.0, -u[None, :], -v[:, None]), -1)  # forward, left, up; forward = 1
    rot = np.array([[np.cos(pitch), 0, np.sin(pitch)], [0, 1, 0], [-np.sin(pitch), 0, np.cos(pitch)]])
    rays = cam @ rot.T
    origin = np.array([0.0, 0.0, 1.1])
    t_best = np.full((h, w), np.inf)
    label = np.zeros((h, w), int)
    t_plane = (0.7 - origin[2]) / rays[..., 2]
    hit = (t_plane > 0) & (np.abs(origin[0] + t_plane * rays[..., 0] - 1.2) < 0.8)
    t_best[hit], label[hit] = t_plane[hit], 1
    boxes = [((0.95, 0.12), (0.15, 0.1, 0.18)), ((1.05, -0.2), (0.12, 0.12, 0.12))]
    for n, ((cx, cy), (sx, sy, sz)) in enumerate(boxes, start=2):
        lo, hi = np.array([cx - sx / 2, cy - sy / 2, 0.7]), np.array([cx + sx / 2, cy + sy / 2, 0.7 + sz])
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo - origin) / rays, (hi - origin) / rays
        t_in, t_out = np.minimum(t1, t2).max(-1), np.maximum(t1, t2).min(-1)
        ok = (t_in <= t_out) & (t_in > 0) & (t_in < t_best)
        t_best[ok], label[ok] = t_in[ok], n
    depth = np.where(np.isfinite(t_best), t_best * 1000, 0).astype(np.uint16)  # forward component = t
    # camera pose: rotation about the y axis by the pitch, as a wxyz quaternion
    pose = (*origin, np.cos(pitch / 2), 0.0, np.sin(pitch / 2), 0.0)
    rgb = np.full((h, w, 3), 150, np.uint8)
    return rgb, depth, pose, label


def test_rgbd_finds_two_boxes_on_a_plane():
    rgb, depth, pose, truth = _ray_cast_scene()
    assert {1, 2, 3} <= set(np.unique(truth))
    seg = RGBDSegmenter(fov_y=1.2).segment(rgb, depth, _record("scene.png", camera_pose=pose))
    assert seg.dtype == np.int32 and seg.shape == truth.shape
    for box in (2, 3):
        mask = truth == box
        best = max((np.logical_and(mask, seg == s).sum() / np.logical_or(mask, seg == s).sum())
                   for s in range(1, seg.max() + 1))
        assert best >= 0.6, f"box {box}: best IoU {best:.2f}"
    box_segments = {int(np.bincount(seg[truth == b]).argmax()) for b in (2, 3)}
    assert len(box_segments) == 2 and 0 not in box_segments  # two segments, neither background


def test_rgbd_removes_the_floor_and_does_not_read_ground_truth():
    rgb, depth, pose, truth = _ray_cast_scene()
    pose_on_floor = (pose[0], pose[1], pose[2] - 0.7, *pose[3:])  # the same scene 0.7 m lower: a floor
    rec = _record("scene.png", camera_pose=pose_on_floor, visible={"box": 10 ** 6}, bbox={"box": (0, 0, 1, 1)})
    seg = RGBDSegmenter(fov_y=1.2).segment(rgb, depth, rec)
    plane = truth == 1
    assert (seg[plane] == 0).mean() > 0.9
    np.testing.assert_array_equal(seg, RGBDSegmenter(fov_y=1.2).segment(rgb, depth, rec.without_ground_truth()))


def test_bad_config_and_bad_input_are_clear_errors(tmp_path):
    with pytest.raises(PluginError, match=r"segmenter rgbd: unknown config keys \['jmp'\]"):
        Registry().create("segmenter", "rgbd", {"jmp": 0.1})
    with pytest.raises(PluginError, match="unknown segmenter 'sam'"):
        make_segmenter({"name": "sam"})
    with pytest.raises(SegmentationError, match="a segmenter choice"):
        make_segmenter({"config": {}})
    with pytest.raises(SegmentationError, match="fov_y"):
        RGBDSegmenter(fov_y=4.0)
    with pytest.raises(SegmentationError, match="jump"):
        make_segmenter({"name": "rgbd", "config": {"jump": "big"}})
    with pytest.raises(SegmentationError, match="min_pixels"):
        OracleMasks(min_pixels=0)
    rgb = np.zeros((8, 8, 3), np.uint8)
    with pytest.raises(SegmentationError, match="segmentation missing"):
        OracleMasks().segment(rgb, None, _record(tmp_path / "none.png"))
    with pytest.raises(SegmentationError, match="uint8"):
        RGBDSegmenter().segment(rgb.astype(np.float32), None, _record("x.png"))
    with pytest.raises(SegmentationError, match="depth must be"):
        RGBDSegmenter().segment(rgb, np.zeros((4, 4), np.uint16), _record("x.png"))


# -- the overlay paints the segmenter's labels, with colours that carry no identity ---------------------------

class FixedSegmenter:
    """Segmenter double: returns given labels and remembers the records it saw."""

    version = "fixed-v1"

    def __init__(self, labels):
        self.labels = labels
        self.seen = []

    def segment(self, rgb, depth, record):
        self.seen.append((depth, record))
        return self.labels


class MeanColour:
    dim = 3
    version = "mean-v1"

    def features(self, images, paths=None):
        return {"global": np.array([im.reshape(-1, 3).mean(0) for im in images], np.float32)}


def test_overlay_colours_are_per_image_ranks_not_entity_ids():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (40, 40, 3), dtype=np.uint8)
    seg = _entities().astype(np.int32)
    permuted = np.select([seg == 3, seg == 7, seg == 12, seg == 9], [50, 2, 1, 8], 0)
    np.testing.assert_array_equal(overlay_masks(image, seg), overlay_masks(image, permuted))
    assert not np.array_equal(overlay_masks(image, seg), image)


def test_overlay_takes_the_segmenters_labels_and_record(tmp_path):
    world = tmp_path / "w"
    (world / "images").mkdir(parents=True)
    image = np.full((40, 40, 3), 100, np.uint8)
    Image.fromarray(image).save(world / "images" / "a.png")
    depth = np.full((40, 40), 1500, np.uint16)
    Image.fromarray(depth).save(world / "images" / "a.depth.png")
    record = ImageRecord("a", "images/a.png", Pose2D(1.0, 2.0, 0.5), camera_pose=(1, 2, 1, 1, 0, 0, 0),
                         visible={"mug": 50}, bbox={"mug": (0, 0, 5, 5)}, meta={"seg": "images/a.seg.png"})
    (world / "exploration.json").write_text(json.dumps({"world_id": "w", "images": [record.to_dict()]}))
    labels = _entities().astype(np.int32)
    fake = FixedSegmenter(labels)
    sog = SegOverlay(MeanColour(), segmenter=fake)  # no .seg.png exists: the overlay must not read one
    got = sog.features([image], [world / "images" / "a.png"])["global"]
    np.testing.assert_allclose(got[0], overlay_masks(image, labels).reshape(-1, 3).mean(0), rtol=1e-6)
    seen_depth, seen = fake.seen[0]
    np.testing.assert_array_equal(seen_depth, depth)
    assert seen.camera_pose == (1, 2, 1, 1, 0, 0, 0) and seen.visible == {} and seen.bbox == {}
    assert seen.meta["seg"] == str(world / "images" / "a.seg.png")
    assert "fixed-v1" in sog.version and sog.version.startswith("sog2(")


# -- ground truth never reaches a retriever --------------------------------------------------------------------

def _exploration(tmp_path) -> Exploration:
    return Exploration("w0", tuple(
        ImageRecord(f"w0-{i:03d}", str(tmp_path / f"{i}.png"), Pose2D(float(i), 0.0, 0.0),
                    visible={"obj0": 100, "rec1": 500}, bbox={"obj0": (1, 2, 3, 4)}, meta={"room": "r0"})
        for i in range(3)))


def test_retrieval_host_strips_visible_and_bbox(tmp_path):
    out = tmp_path / "seen.json"
    host = RetrievalHost()
    rankings = host.rank({"name": "recording", "config": {"out": str(out)}},
                         [Query("bring the mug to the table", "target").to_dict()],
                         _exploration(tmp_path).to_dict(), 2)
    assert len(rankings) == 1
    seen = json.loads(out.read_text())
    assert len(seen) == 3 and all(r["visible"] == {} and r["bbox"] == {} for r in seen)
    assert seen[0]["meta"] == {"room": "r0"} and seen[0]["base_pose"]["x"] == 0.0  # the rest is kept


def test_dense_labeler_ranks_without_ground_truth(tmp_path):
    from retrieval.data import Instruction
    from retrieval.labeler import dense_label
    from tests.doubles import RecordingRetriever

    out = tmp_path / "seen.json"
    images = _exploration(tmp_path).images
    ins = Instruction("i0", "bring the mug to the table", "obj0", "rec1")
    result = dense_label(RecordingRetriever({"out": str(out)}), images, [ins],
                         lambda ins, mode, rec, score: rec.shows(ins.target_id if mode == "target"
                                                                 else ins.receptacle_id),
                         top_k=2)
    assert all(r["visible"] == {} for r in json.loads(out.read_text()))
    assert result.accepted[("i0", "target")] == ["w0-000", "w0-001"]  # the verifier still sees the truth
