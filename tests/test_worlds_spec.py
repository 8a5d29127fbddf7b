"""WorldSpec, generator, validation and floor plan: pure data, no simulator."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

from plugins.roles.worlds import WorldError
from worlds import catalog
from worlds.floorplan import FloorPlan
from worlds.generator import generate
from worlds.spec import WorldSpec, WorldSpecError, validate


def test_catalog_has_enough_kinds_and_categories():
    assert len(catalog.RECEPTACLE_KINDS) >= 10
    assert len(catalog.OBJECT_CATEGORIES) >= 15
    for cat in catalog.OBJECT_CATEGORIES.values():
        if cat.mesh is not None:
            assert catalog.mesh_path(cat.mesh).is_file()


def test_same_seed_same_spec_and_json_round_trip():
    a, b = generate(11), generate(11)
    assert a.to_json() == b.to_json()
    assert WorldSpec.from_json(a.to_json()) == a
    assert generate(12).to_json() != a.to_json()


def test_generated_worlds_have_lookalikes_and_attributes():
    specs = [generate(s) for s in range(20)]
    assert {len(s.rooms) for s in specs} <= {1, 2, 3}
    assert any(len(s.rooms) == 3 for s in specs) and any(len(s.rooms) == 1 for s in specs)
    dup_kinds = sum(len({r.kind for r in s.receptacles}) < len(s.receptacles) for s in specs)
    dup_cats = sum(len({o.category for o in s.objects}) < len(s.objects) for s in specs)
    assert dup_kinds >= 18 and dup_cats == 20
    for s in specs:
        data = s.to_dict()
        for e in data["receptacles"] + data["objects"]:
            for key in ("id", "colour", "material", "size", "room", "position"):
                assert key in e
        assert all(o["on"] in {r["id"] for r in data["receptacles"]} for o in data["objects"])


def test_every_object_is_within_reach_of_a_free_stand_off():
    """The skills' own stand-offs (skills/approach.py) reach every generated object: before the generator
    checked, 31 of 785 objects in these worlds were over 0.9 m from the shoulder (the back of a deep table,
    a bed's middle), some with no free stand-off at all."""
    from skills.approach import stand_offs, standoff_plan
    from skills.grasping import MAX_REACH
    from skills.mapping_oracle import spec_map

    far = []
    for seed in range(40):
        spec = generate(seed)
        plan = standoff_plan(spec_map(spec))
        for o in spec.objects:
            reach = min((s.reach for s in stand_offs(spec, o.on, o.position[:2], plan)), default=math.inf)
            if reach > MAX_REACH:
                far.append((seed, o.id, round(reach, 2)))
    assert not far


def _with(spec: WorldSpec, **changes) -> WorldSpec:
    return dataclasses.replace(spec, **changes)


def test_unknown_asset_is_named():
    spec = generate(3)
    rec = dataclasses.replace(spec.receptacles[0], kind="spaceship")
    with pytest.raises(WorldSpecError, match=r"receptacle rec0 kind \(unknown asset\): 'spaceship'"):
        validate(_with(spec, receptacles=(rec, *spec.receptacles[1:])))
    obj = dataclasses.replace(spec.objects[0], category="unicorn")
    with pytest.raises(WorldSpecError, match=r"object obj0 category \(unknown asset\): 'unicorn'"):
        validate(_with(spec, objects=(obj, *spec.objects[1:])))


def test_overlapping_furniture_is_named():
    spec = generate(3)
    a, b = spec.receptacles[0], spec.receptacles[1]
    moved = dataclasses.replace(a, id=b.id)  # a second piece where the first stands
    with pytest.raises(WorldSpecError, match=f"overlapping furniture: receptacle {a.id} .* and {b.id}"):
        validate(_with(spec, receptacles=(a, moved, *spec.receptacles[2:])))


def test_object_not_on_a_surface_is_named():
    spec = generate(3)
    obj = spec.objects[0]
    floating = dataclasses.replace(obj, position=(obj.position[0], obj.position[1], obj.position[2] + 0.3))
    with pytest.raises(WorldSpecError, match=f"object {obj.id}: not on a surface"):
        validate(_with(spec, objects=(floating, *spec.objects[1:])))
    nowhere = dataclasses.replace(obj, on="rec999")
    with pytest.raises(WorldSpecError, match=f"object {obj.id}: not on a surface .*rec999"):
        validate(_with(spec, objects=(nowhere, *spec.objects[1:])))
    rec = spec.receptacle(obj.on)
    off = dataclasses.replace(obj, position=(rec.position[0] + 5, rec.position[1], obj.position[2]))
    with pytest.raises(WorldSpecError, match=f"object {obj.id}: not on a surface"):
        validate(_with(spec, objects=(off, *spec.objects[1:])))


def test_robot_start_must_be_on_free_floor():
    spec = generate(3)
    rec = spec.receptacles[0]
    with pytest.raises(WorldSpecError, match=f"robot start .* receptacle {rec.id}"):
        validate(_with(spec, robot_start=(rec.position[0], rec.position[1], 0.0)))
    with pytest.raises(WorldSpecError, match="robot start .* is in no room"):
        validate(_with(spec, robot_start=(-5.0, -5.0, 0.0)))
    for seed in range(60):  # the generator moves the start off furniture (a big bed may cover the centre)
        s = generate(seed)
        assert FloorPlan(s).is_free(*s.robot_start[:2])


def test_bad_json_and_missing_fields_are_clear_errors():
    with pytest.raises(WorldSpecError, match="bad JSON"):
        WorldSpec.from_json("{not json")
    data = generate(3).to_dict()
    data["schema"] = 99
    with pytest.raises(WorldSpecError, match="schema"):
        WorldSpec.from_dict(data)
    data = generate(3).to_dict()
    del data["objects"][0]["colour"]
    with pytest.raises(WorldSpecError, match="object 'obj0' is missing colour"):
        WorldSpec.from_json(json.dumps(data))
    assert issubclass(WorldSpecError, WorldError)


def test_waypoints_are_free_reachable_and_in_their_room():
    for seed in range(10):
        spec = generate(seed)
        plan = FloorPlan(spec)
        reach = plan.reachable()
        wps = plan.waypoints(3)
        rooms = {r.id: r for r in spec.rooms}
        assert {w.room for w in wps} == set(rooms), "every room gets a waypoint"
        for w in wps:
            assert plan.is_free(w.x, w.y)
            i, j = plan.cell(w.x, w.y)
            assert reach[i, j]
            assert rooms[w.room].contains(w.x, w.y)
            for rec in spec.receptacles:  # the base (radius 0.28 m) does not touch furniture
                fp = rec.footprint
                dx = max(fp[0] - w.x, 0, w.x - fp[2])
                dy = max(fp[1] - w.y, 0, w.y - fp[3])
                assert math.hypot(dx, dy) > 0.3


def test_close_views_stand_on_free_reachable_floor_facing_their_receptacle():
    from worlds.explore import parse_image_id, plan_close_views

    per_rec, total = [], 0
    for seed in range(12):
        spec = generate(seed)
        plan = FloorPlan(spec)
        reach = plan.reachable()
        views = plan_close_views(spec, plan, 3)
        assert len({v.id for v in views}) == len(views), "view ids are unique"
        for v in views:
            rec = spec.receptacle(v.receptacle)
            i, j = plan.cell(v.base.x, v.base.y)
            assert plan.is_free(v.base.x, v.base.y) and reach[i, j], "the navigator can drive there"
            assert spec.room(rec.room).contains(v.base.x, v.base.y) and v.room == rec.room
            # Facing the aim point, which lies on the receptacle's top (the spec's geometry, not objects).
            assert math.atan2(v.aim[1] - v.base.y, v.aim[0] - v.base.x) == pytest.approx(v.base.yaw, abs=1e-5)
            lx, ly = rec.to_local(v.aim[0], v.aim[1])
            sx0, sy0, sx1, sy1 = rec.surface
            assert sx0 - 1e-6 <= lx <= sx1 + 1e-6 and sy0 - 1e-6 <= ly <= sy1 + 1e-6
            assert v.aim[2] == pytest.approx(rec.top_height + 0.05, abs=1e-3)
            # Close: well inside a room sweep's distances (the base keeps 0.42 m from the furniture).
            assert math.dist((v.base.x, v.base.y), v.aim[:2]) < 2.0
            assert parse_image_id(f"{spec.world_id}_{v.id}") == {
                "kind": "close", "world": spec.world_id, "waypoint": v.id, "receptacle": rec.id,
                "n": int(v.id.rsplit("_c", 1)[1])}
        counts = [sum(v.receptacle == r.id for v in views) for r in spec.receptacles]
        per_rec += counts
        total += len(views)
    assert sum(c >= 3 for c in per_rec) >= 0.9 * len(per_rec), "most furniture gets 3 close views"
    assert total > 200


def test_image_ids_parse_in_both_forms():
    from worlds.explore import parse_image_id

    assert parse_image_id("w000012_room1p2_h9_t0") == {"kind": "sweep", "world": "w000012", "waypoint": "room1p2",
                                                       "room": "room1", "heading": 9, "tilt": 0}
    assert parse_image_id("w000012_rec10_c2")["receptacle"] == "rec10"
    assert parse_image_id("w_placeholder_rec1_c0")["world"] == "w_placeholder"
    for bad in ("w000012_rec10", "w000012_rec10c2", "w000012_room1p2_h9"):
        with pytest.raises(ValueError):
            parse_image_id(bad)
