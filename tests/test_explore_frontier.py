"""The spec-free explorer (skills/frontier.py): it reads no spec, covers the home's floor, sees the furniture
tops and caches like the spec-planned one. The spec is read only here, after the fact, to score it."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from plugins import Registry
from plugins.roles.mapping import CELL, FREE, OCCUPIED, UNKNOWN, Occupancy
from plugins.types import ContractError, Exploration
from skills.frontier import FrontierConfig, FrontierExplorer, aims, frontiers, next_stand
from tests.fixtures_sim import SMALL
from worlds.explore import absolute, parse_image_id
from worlds.generator import generate

TINY = {"headings": 3, "tilts": [0.3], "max_sweeps": 2, "close_views": 1}


class SpecFree:
    """A World as the spec-free explorer may see it: the robot's body, camera, joints and base pose, and the
    simulator's segmentation labels (ground truth written into `visible` / `bbox` after the fact, never
    read to choose a view). Anything else raises: the spec, the floor plan, the entities and their poses."""

    ALLOWED = frozenset({"world_id", "base", "env", "qpos", "set_joints", "base_pose", "set_base_pose",
                         "head_camera", "per_scene_labels", "seg_ids"})

    def __init__(self, world):
        self._world = world
        self.touched: set[str] = set()

    def __getattr__(self, name: str):
        if name not in SpecFree.ALLOWED:
            raise AssertionError(f"the spec-free explorer read world.{name}")
        self.touched.add(name)
        return getattr(self._world, name)


def _digest(folder: Path) -> str:
    h = hashlib.sha256()
    for p in sorted((folder / "images").iterdir()):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()


# --- without the simulator -----------------------------------------------------------------------------------
def test_the_plugin_is_registered_and_its_config_is_checked():
    reg = Registry(extra_modules=("skills.plugin",), entry_points=False)
    assert "frontier" in reg.names("explorer")
    explorer = reg.create("explorer", "frontier", {"headings": 4, "tilts": [0.2]})
    assert explorer.config.headings == 4 and explorer.config.tilts == (0.2,)
    cfg = FrontierConfig.from_dict({"max_sweeps": 3, "max_images": 99})
    assert FrontierConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ContractError, match="unknown config waypoints_per_room"):
        FrontierExplorer({"waypoints_per_room": 3})
    with pytest.raises(ContractError, match=">= 1"):
        FrontierExplorer({"headings": 0})


def _room(unknown_east: bool) -> Occupancy:
    """A 4 x 3 m room of seen floor inside walls; with `unknown_east` its east wall has a 1 m gap onto
    unseen floor (a door), and a 0.2 m² pocket of unseen floor stands in the room (behind furniture)."""
    cells = np.full((70, 100), UNKNOWN, np.int8)
    cells[5:65, 5:85] = OCCUPIED
    cells[6:64, 6:84] = FREE
    cells[30:39, 40:49] = UNKNOWN  # a pocket: 9 x 9 cells = 0.2 m²
    if unknown_east:
        cells[25:45, 84] = FREE  # the gap in the east wall, unseen floor beyond
    return Occupancy(cells, 0.0, 0.0)


def test_frontiers_are_seen_floor_next_to_unseen_floor_and_pockets_are_none():
    cfg = FrontierConfig()
    assert frontiers(_room(False), cfg) == []  # walls all round, the pocket is too small to explore
    found = frontiers(_room(True), cfg)
    assert len(found) == 1
    ii, jj = np.nonzero(found[0])
    assert set(jj.tolist()) == {84} and 25 <= ii.min() and ii.max() < 45


def test_the_next_stand_point_faces_the_frontier_where_the_base_fits():
    cfg = FrontierConfig()
    room = _room(True)
    here = (1.5, 1.75)
    goal = next_stand(room, here, [here], cfg)
    assert goal is not None
    grid = room.free_for(0.42)
    assert grid.is_free(*goal)  # the base fits there (unknown counts as blocked)
    assert goal[0] > 3.0 and 1.2 < goal[1] < 2.3  # by the gap in the east wall (x = 4.2 m)
    assert np.hypot(goal[0] - here[0], goal[1] - here[1]) >= cfg.min_spacing
    assert next_stand(room, here, [here, goal], cfg) is None  # the gap was swept from beside it already
    # no frontier and all floor within `cover` of a sweep point: done
    assert next_stand(_room(False), here, [here], FrontierConfig(cover=3.0)) is None
    corner = (0.8, 0.8)  # with no frontier left, a grid over the seen floor: the far end of the room next
    far = next_stand(_room(False), corner, [corner], cfg)
    assert far is not None and far[0] > 3.0 and grid.is_free(*far)


def test_close_view_aims_spread_along_a_tops_long_axis():
    region = np.zeros((40, 80), bool)
    region[10:30, 10:70] = True  # 1.5 x 0.5 m at 2.5 cm cells, long along x
    pts = aims(region, 0.0, 0.0, 3)
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    assert xs == sorted(xs) and xs[2] - xs[0] == pytest.approx(1.0, abs=0.05)
    assert max(ys) - min(ys) < 0.05 and all(0.25 < y < 0.75 for y in ys)


# --- in the simulator ----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def explored_w5(world_loader, tmp_path_factory):
    """World w5 (three rooms) explored by the default frontier config through `SpecFree`, and its rgbd map."""
    from skills.mapping_rgbd import RgbdMapper

    world = world_loader.load("w5")
    start = world.base_pose()
    view = SpecFree(world)
    folder = tmp_path_factory.mktemp("frontier-w5")
    ex = FrontierExplorer({}).explore(view, str(folder))
    return world, start, view, folder, ex, RgbdMapper().build(ex)


@pytest.mark.slow
def test_it_never_reads_the_spec_and_writes_the_waypoint_explorers_records(explored_w5):
    import cv2

    world, start, view, folder, ex, _ = explored_w5
    assert "head_camera" in view.touched  # the double was used (it raises on world.spec)
    got = world.base_pose()
    assert (got.x, got.y, got.yaw) == pytest.approx((start.x, start.y, start.yaw), abs=1e-5)  # left as found
    doc = json.loads((folder / "exploration.json").read_text())
    assert len(doc["camera"]["intrinsic"]) == 3 and doc["depth"] == {"format": "png16", "unit": "mm"}
    assert doc["seg_ids"] == world.seg_ids and doc["explored"]["stopped"] in ("no frontier", "max_sweeps")
    assert absolute(Exploration.from_dict(doc), folder) == ex
    first = ex.images[0]
    assert (first.base_pose.x, first.base_pose.y) == pytest.approx((start.x, start.y), abs=1e-3)  # starts here
    kinds = {parse_image_id(im.image_id)["kind"] for im in ex.images}
    assert kinds == {"sweep", "close"}
    assert len({im.image_id for im in ex.images}) == len(ex.images)
    for im in ex.images[::25]:
        depth = cv2.imread(im.meta["depth"], cv2.IMREAD_UNCHANGED)
        assert depth.dtype == np.uint16 and 300 < np.median(depth) < 15000
        assert cv2.imread(im.meta["seg"], cv2.IMREAD_UNCHANGED).dtype == np.uint16 and Path(im.path).is_file()
    close = [im for im in ex.images if im.meta["view"] == "close"]
    assert all(im.meta["surface"].startswith("s") and im.meta["receptacle"] is None for im in close)
    assert len(ex.images) <= FrontierConfig().max_images


@pytest.mark.slow
def test_it_covers_most_of_the_homes_free_floor(explored_w5):
    """Scored after the fact against the spec's floor plan: of the floor where the base fits (0.3 m radius),
    the share the map of the exploration calls free, and a stand point in every room."""
    from bench.mapping import compare

    world, _, _, _, ex, m = explored_w5
    spec = world.spec
    r = compare(m, spec)
    assert r["free_found"] >= 0.85, r["free_found"]
    assert r["free_agrees"] >= 0.97, r["free_agrees"]
    stands = {(im.base_pose.x, im.base_pose.y) for im in ex.images if im.meta["view"] == "sweep"}
    for room in spec.rooms:
        assert any(room.x0 <= x <= room.x1 and room.y0 <= y <= room.y1 for x, y in stands), room.id


@pytest.mark.slow
def test_it_sees_most_receptacles_tops_and_looks_at_them_close(explored_w5):
    """The rgbd map of its exploration has a surface at most receptacles' top (within 5 cm, over the middle of
    the footprint), and most receptacles have a close view aimed onto their top."""
    from bench.mapping import compare

    world, _, _, _, ex, m = explored_w5
    spec = world.spec
    r = compare(m, spec)
    assert len(r["errors"]) >= 0.85 * r["receptacles"], (len(r["errors"]), r["receptacles"])
    aimed = 0
    for rec in spec.receptacles:
        x0, y0, x1, y1 = rec.footprint
        aimed += any(x0 - CELL <= im.meta["aim"][0] <= x1 + CELL and y0 - CELL <= im.meta["aim"][1] <= y1 + CELL
                     and abs(im.meta["aim"][2] - rec.top_height) < 0.1
                     for im in ex.images if im.meta["view"] == "close")
    assert aimed >= 0.8 * len(spec.receptacles), (aimed, len(spec.receptacles))


@pytest.mark.slow
def test_the_exploration_is_deterministic_and_cached(world_loader, tmp_path):
    spec = generate(23, "w000023", SMALL)
    explorer = FrontierExplorer(TINY)
    first = explorer.explore(SpecFree(world_loader.load_spec(spec)), str(tmp_path / "a"))
    json_mtime = (tmp_path / "a" / "exploration.json").stat().st_mtime_ns
    assert FrontierExplorer(TINY).explore(SpecFree(world_loader.load_spec(spec)), str(tmp_path / "a")) == first
    assert (tmp_path / "a" / "exploration.json").stat().st_mtime_ns == json_mtime  # nothing rendered again
    world_loader.load_spec(generate(24, "w000024", SMALL))  # switch away and back: the same images
    second = explorer.explore(SpecFree(world_loader.load_spec(spec)), str(tmp_path / "b"))
    on_disk = [json.loads((tmp_path / d / "exploration.json").read_text())["images"] for d in "ab"]
    assert on_disk[0] == on_disk[1] and len(second.images) == len(first.images)
    assert _digest(tmp_path / "a") == _digest(tmp_path / "b")
    other = FrontierExplorer({**TINY, "headings": 2}).explore(SpecFree(world_loader.load_spec(spec)),
                                                              str(tmp_path / "a"))  # another config: redone
    assert (tmp_path / "a" / "exploration.json").stat().st_mtime_ns != json_mtime
    assert {im.meta["heading"] for im in other.images if im.meta["view"] == "sweep"} == {0, 1}
    dataset = FrontierExplorer({"dataset": str(tmp_path / "ds")})
    (tmp_path / "ds" / "worlds").mkdir(parents=True)
    (tmp_path / "a").rename(tmp_path / "ds" / "worlds" / spec.world_id)
    assert len(dataset.explore(SpecFree(world_loader.load_spec(spec)), "unused").images) == len(other.images)
