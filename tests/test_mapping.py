"""The mapper role: the robot's map from its own RGB-D exploration (`rgbd`) and from the spec (`oracle-spec`),
stored beside the exploration and rebuilt when stale or unreadable (orchestrator/maps.py)."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from bench.mapping import box_iou, matching_surface
from plugins.roles.mapping import CELL, FREE, OCCUPIED, UNKNOWN, Box, Occupancy, RobotMap, Surface, map_of
from plugins.types import ContractError, Exploration


def _map(source: str = "test") -> RobotMap:
    cells = np.full((20, 30), FREE, dtype=np.int8)
    cells[:, 20:] = UNKNOWN
    cells[5:8, 5:8] = OCCUPIED
    return RobotMap(source, Occupancy(cells, -1.0, 2.0),
                    (Surface("s0", 0.75, (0.0, 2.0, 0.5, 2.4), ((0.0, 2.0), (0.5, 2.0), (0.5, 2.4))),),
                    (Box("s0_0", (0.5, 0.4, 0.75), (0.25, 2.2, 0.375)),), (0.0, 2.5), {"images": 3})


# --- the contract ---------------------------------------------------------------------------------------------
def test_a_map_round_trips_through_json_and_a_foreign_file_is_refused():
    m = _map()
    back = RobotMap.from_dict(json.loads(json.dumps(m.to_dict())))
    assert back.surfaces == m.surfaces and back.boxes == m.boxes and back.start == m.start
    assert np.array_equal(back.occupancy.cells, m.occupancy.cells)
    assert (back.occupancy.x0, back.occupancy.y0) == (-1.0, 2.0)
    for bad in ({}, {"kind": "fetchcarry-map", "schema": 99}, {**m.to_dict(), "surfaces": [{"id": "s"}]},
                {**m.to_dict(), "occupancy": {**m.to_dict()["occupancy"], "shape": [3, 3]}}):
        with pytest.raises(ContractError):
            RobotMap.from_dict(bad)


def test_the_base_fits_only_where_floor_was_seen_and_clear_of_obstacles():
    m = _map()
    plan = m.floor_plan(0.2)
    cx = lambda j: -1.0 + (j + 0.5) * CELL  # noqa: E731
    cy = lambda i: 2.0 + (i + 0.5) * CELL  # noqa: E731
    assert plan.is_free(cx(14), cy(14))  # open floor, far from anything
    assert not plan.is_free(cx(6), cy(6))  # on the obstacle
    assert not plan.is_free(cx(6), cy(10))  # 0.15 m from it: the base's radius does not fit
    assert not plan.is_free(cx(17), cy(10))  # 0.15 m from unknown floor: unknown counts as blocked
    assert not plan.is_free(cx(25), cy(10))  # unknown itself
    assert m.floor_plan(0.2) is plan  # cached per radius


def test_the_skills_find_no_map_without_one_installed():
    with pytest.raises(ContractError, match="no robot map"):
        map_of(SimpleNamespace())
    m = _map()
    assert map_of(SimpleNamespace(robot_map=m)) is m


# --- stored beside the exploration ----------------------------------------------------------------------------
class _CountingMapper:
    """A mapper double: returns a fixed map and counts its builds."""

    stored, version = True, "1"

    def __init__(self):
        self.builds = 0

    def build(self, exploration, world):
        self.builds += 1
        return _map("counting")


def _exploration(poses=((0.0, 0.0, 1.0),)) -> Exploration:
    from plugins.types import ImageRecord, Pose2D

    images = tuple(ImageRecord(image_id=f"w_{k}", path=f"/nowhere/{k}.png",
                               base_pose=Pose2D(0.0, 0.0, 0.0), camera_pose=tuple(p) + (1.0, 0.0, 0.0, 0.0))
                   for k, p in enumerate(poses))
    return Exploration(world_id="w", images=images)


def test_a_map_is_built_once_read_back_and_rebuilt_when_stale_or_corrupt(tmp_path):
    from orchestrator.maps import load_or_build

    mapper, ex = _CountingMapper(), _exploration()
    first = load_or_build(mapper, "counting", {}, ex, None, tmp_path)
    again = load_or_build(mapper, "counting", {}, ex, None, tmp_path)
    assert mapper.builds == 1 and again.surfaces == first.surfaces
    (path,) = tmp_path.glob("counting-*.json")
    path.write_text(path.read_text()[:100])  # a host killed mid-write by something other than us
    load_or_build(mapper, "counting", {}, ex, None, tmp_path)
    assert mapper.builds == 2 and RobotMap.from_dict(json.loads(path.read_text())).source == "counting"
    load_or_build(mapper, "counting", {}, _exploration(((0.0, 0.0, 1.0), (1.0, 0.0, 1.0))), None, tmp_path)
    assert mapper.builds == 3  # another exploration: stale
    mapper.version = "2"
    load_or_build(mapper, "counting", {}, _exploration(((0.0, 0.0, 1.0), (1.0, 0.0, 1.0))), None, tmp_path)
    assert mapper.builds == 4  # another mapper version: stale
    assert not list(tmp_path.glob(".*"))  # no temp file left behind


def test_a_mapper_that_returns_no_map_is_a_contract_error(tmp_path):
    from orchestrator.maps import load_or_build

    bad = SimpleNamespace(stored=True, version="1", build=lambda ex, world: {"surfaces": []})
    with pytest.raises(ContractError, match="expected RobotMap"):
        load_or_build(bad, "bad", {}, _exploration(), None, tmp_path)


# --- oracle-spec ----------------------------------------------------------------------------------------------
def test_the_oracle_map_is_the_spec_floor_plan_and_receptacles():
    from skills.mapping_oracle import OracleSpecMapper
    from worlds.floorplan import FloorPlan
    from worlds.generator import generate

    spec = generate(5)
    m = OracleSpecMapper().build(None, SimpleNamespace(spec=spec))
    assert [s.id for s in m.surfaces] == [r.id for r in spec.receptacles]
    assert m.receptacle(spec.receptacles[0].id).top_height == spec.receptacles[0].top_height
    assert np.array_equal(m.floor_plan(0.3).free, FloorPlan(spec, radius=0.3).free)
    with pytest.raises(ContractError, match="spec"):
        OracleSpecMapper().build(None, SimpleNamespace())


# --- rgbd, on a real exploration ------------------------------------------------------------------------------
@pytest.mark.slow
def test_the_rgbd_map_finds_the_furniture_tops_where_the_spec_has_them(mapped_w5):
    """Each receptacle of the spec is matched to the map's surface nearest in height over its footprint's
    middle: heights within 3 cm, footprints overlapping by IoU >= 0.5 for most. Goes red when the mapper's
    heights, frames or footprints go wrong."""
    spec, _, m = mapped_w5
    assert m.source == "rgbd" and all(s.id.startswith("s") for s in m.surfaces)  # no simulator ids
    matched = []
    for rec in spec.receptacles:
        best = matching_surface(m, rec, 0.03)
        if best is not None:
            matched.append(box_iou(best.footprint, rec.footprint))
    assert len(matched) >= 0.8 * len(spec.receptacles), (len(matched), len(spec.receptacles))
    assert np.median(matched) > 0.7 and sum(v >= 0.5 for v in matched) >= 0.8 * len(matched), matched


@pytest.mark.slow
def test_the_rgbd_floor_grid_agrees_with_the_spec_where_it_was_seen(mapped_w5):
    """Where the rgbd grid says the base fits, the spec's floor plan mostly agrees (and the robot's start is
    free in it); the grid keeps a margin, so it may call free floor blocked, rarely the reverse."""
    from worlds.floorplan import FloorPlan

    spec, _, m = mapped_w5
    ours = m.floor_plan(0.3)
    truth = FloorPlan(spec, radius=0.3)
    assert ours.is_free(*spec.robot_start[:2]) or ours.nearest_free(*spec.robot_start[:2]) is not None
    free = [(float(ours.cx[j]), float(ours.cy[i])) for i, j in np.argwhere(ours.free)]
    assert len(free) > 200
    wrong = sum(not truth.is_free(x, y) for x, y in free)
    assert wrong / len(free) < 0.03, wrong / len(free)
    reach = ours.reachable()
    assert reach.sum() > 0.5 * ours.free.sum()  # one connected floor, not islands


@pytest.mark.slow
def test_the_rgbd_arm_boxes_cover_the_furniture_under_each_top(mapped_w5):
    """Every map surface has obstacle boxes under it reaching up to about its top: the arm planner keeps
    clear of the furniture the robot saw."""
    _, _, m = mapped_w5
    for s in m.surfaces:
        mine = [b for b in m.boxes if b.name.startswith(f"{s.id}_")]
        assert mine, s.id
        top = max(b.centre[2] + b.size[2] / 2 for b in mine)
        assert abs(top - s.top_height) < 0.05 or top > s.top_height, (s.id, top, s.top_height)
    assert math.isfinite(m.stats["build_s"])


@pytest.mark.parametrize("riser, grows", [
    ((slice(12, 16), slice(4, 24)), True),  # along the whole north side: a sofa's back
    ((slice(12, 16), slice(23, 24)), False),  # one cell wide at a corner: a wall seen low beside the top
])
def test_a_footprint_grows_over_what_rises_along_a_side_not_over_a_wall_at_its_corner(riser, grows):
    """The stand-offs are planned from the footprint: a wall joined to a corner of a counter once grew it
    20 cm towards the robot, and every grasp there was out of reach."""
    from skills.mapping_rgbd import RgbdMapConfig, with_body

    heights = np.zeros((30, 30))
    heights[4:12, 4:24] = 0.9  # the top: x 0.2-1.2, y 0.2-0.6 (5 cm cells from the origin)
    heights[riser] = 1.3
    top = Surface("s0", 0.9, (0.2, 0.2, 1.2, 0.6))
    grown = with_body(top, heights, np.zeros_like(heights, bool), 0.0, 0.0, RgbdMapConfig())
    assert grown.footprint[:3] == pytest.approx(top.footprint[:3], abs=0.03)
    assert (grown.footprint[3] > 0.7) is grows, grown.footprint
