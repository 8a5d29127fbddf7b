"""Which instructions become episodes: targets no grasp of the gripper fits (wider than it opens, no rim to
pinch, too thick to pinch by the edge) are skipped (by default), and the catalog's width (read without a
simulator) is the width the simulator builds."""

from __future__ import annotations

import math

import pytest
from typer.testing import CliRunner

from orchestrator.batch import read_dataset_episodes
from orchestrator.cli import app
from tests.factories import write_dataset
from worlds import catalog
from worlds.fetch import FLAT_MAX, MAX_OPENING


def _dataset(root, categories: dict[str, str]):
    """A one-world dataset whose objects have the given categories, one instruction per object."""
    from worlds.generator import generate

    data = generate(11, "w1").to_dict()
    for obj in data["objects"]:
        obj["category"], obj["scale"] = categories.get(obj["id"], "can"), 1.0
    items = [{"id": f"i{k}", "instruction": f"bring the {obj['category']}", "target_id": obj["id"],
              "receptacle_id": data["receptacles"][0]["id"]} for k, obj in enumerate(data["objects"][:4])]
    write_dataset(root, data, items)
    return root, [o["id"] for o in data["objects"][:4]]


def test_wide_targets_are_skipped_unless_asked(tmp_path):
    root, ids = _dataset(tmp_path, {"obj0": "ball", "obj1": "plate", "obj2": "tissue box", "obj3": "book"})
    assert ids[:3] == ["obj0", "obj1", "obj2"]
    kept = read_dataset_episodes(root, "test", None, MAX_OPENING)
    # a plate: pinched by the rim; a book (3.5 cm thick): by its edge; a 12 cm ball and a 9.4 cm tissue box: no
    assert [e["target"] for e in kept["episodes"]] == [ids[1], ids[3]]
    assert kept["skipped"] == 2
    everything = read_dataset_episodes(root, "test", None, None)
    assert [e["target"] for e in everything["episodes"]] == ids and everything["skipped"] == 0
    # the limit counts episodes that run, not instructions read
    assert [e["target"] for e in read_dataset_episodes(root, "test", 1, MAX_OPENING)["episodes"]] == [ids[1]]


def test_cli_names_what_it_skipped(tmp_path):
    root, _ = _dataset(tmp_path / "d", {"obj0": "ball", "obj1": "ball", "obj2": "tissue box", "obj3": "ball"})
    res = CliRunner().invoke(app, ["run", "--dataset", str(root), "--run-dir", str(tmp_path / "run")])
    assert res.exit_code == 2
    assert "skipped 4 instructions whose target no grasp fits (wider than the gripper's 9.7 cm opening, no rim, " \
        "thicker than 6 cm" in " ".join(res.output.split())
    assert "no episodes" in res.output.lower()


@pytest.mark.parametrize("size", sorted(catalog.SIZES))
def test_catalog_width_matches_the_simulator(world_loader, size):
    """Every category, built by the env at each size: its narrowest horizontal collision extent equals the
    catalog's `footprint_width` (the rule must not drift from the geometry it stands for)."""
    import sapien

    from worlds import hulls
    from worlds.generator import generate
    from worlds.shapes import local_extents
    from worlds.spec import WorldSpec

    data = generate(5, "wgrip").to_dict()
    cats = sorted(catalog.OBJECT_CATEGORIES)
    # one object per receptacle, so that a wider category swapped in cannot overlap a neighbour
    firsts = {}
    for obj in data["objects"]:
        firsts.setdefault(obj["on"], obj)
    objects = data["objects"] = list(firsts.values())
    assert len(objects) >= 6
    scale = catalog.SIZES[size]
    widths = {}
    for start in range(0, len(cats), len(objects)):
        chunk = cats[start:start + len(objects)]
        for obj, cat in zip(objects, chunk, strict=False):
            obj.update(category=cat, size=size, scale=scale)
        spec = WorldSpec.from_dict(data)
        world = world_loader.load_spec(spec)
        for obj, cat in zip(spec.objects, chunk, strict=False):
            lo, hi = local_extents(world.actor(obj.id))
            widths[cat] = (float(min(hi[:2] - lo[:2])), catalog.OBJECT_CATEGORIES[cat].footprint_width * obj.scale)
            if cat in ("bowl", "jar"):  # a hollow mesh collides with its pieces (worlds/hulls.py), not one hull
                body = world.actor(obj.id)._objs[0].find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
                assert len(body.get_collision_shapes()) == len(hulls.pieces(catalog.OBJECT_CATEGORIES[cat].mesh))
    assert set(widths) == set(cats)
    for cat, (simulated, catalogued) in widths.items():
        assert math.isclose(simulated, catalogued, abs_tol=2e-3), (cat, simulated, catalogued)


def test_a_narrow_top_part_is_what_the_fingers_span():
    """A vase's neck and a kettle's lid knob stand clear above the wider body: a top-down grasp closes on
    them; a tissue box's 4 mm slot cover is too shallow to close on, so the box stays too wide."""
    cats = catalog.OBJECT_CATEGORIES
    assert math.isclose(cats["vase"].grip_width, 0.06) and math.isclose(cats["vase"].footprint_width, 0.10)
    assert cats["kettle"].grip_width < 0.03 < MAX_OPENING < cats["kettle"].footprint_width
    assert cats["tissue box"].grip_width == cats["tissue box"].footprint_width > MAX_OPENING
    assert cats["mug"].grip_width == cats["mug"].footprint_width  # its handle is no top part
    # a mesh's top part: a bottle's neck, a teddy bear's head; a cardboard box's top is the whole box
    large = catalog.SIZES["large"]
    for name in ("bottle", "teddy bear"):
        assert cats[name].footprint_width * large > MAX_OPENING > cats[name].grip_width * large, name
    assert math.isclose(cats["box"].grip_width, cats["box"].footprint_width, rel_tol=1e-6)


def test_vessels_too_wide_to_span_are_pinched_by_their_rim():
    """A plate, a bowl, a tray, a jar and a large mug span more than the gripper opens, but their walls are thin
    enough to pinch: episodes keep them. A book lying flat has no such part but is thin enough to pinch by its
    edge (skills/edge_pinch.py); a large tissue box and a 12 cm ball are neither: skipped."""
    from worlds.spec import WorldObject

    def obj(category, size):
        return WorldObject(id="o", category=category, room="kitchen", colour="red", material="plastic", size=size,
                           on="r", position=(0.0, 0.0, 0.0), yaw=0.0, scale=catalog.SIZES[size])

    for category in ("plate", "bowl", "tray", "mug", "jar"):
        o = obj(category, "large")
        assert o.grip_width > MAX_OPENING and 0.004 < o.rim < 0.02 and o.fits(MAX_OPENING), category
    for category in ("tissue box", "ball"):
        o = obj(category, "large")
        assert o.rim == 0.0 and not o.fits(MAX_OPENING), category
    for size in catalog.SIZES:
        book = obj("book", size)
        assert book.grip_width > MAX_OPENING and book.rim == 0.0 and book.height <= FLAT_MAX, size
        assert book.fits(MAX_OPENING), size
    assert obj("cup", "medium").fits(MAX_OPENING) and obj("cup", "medium").rim == 0.0


@pytest.mark.parametrize("category", ["bowl", "jar"])
def test_a_hollow_vessel_collides_with_its_wall_not_its_hull(category):
    """A hollow mesh's collision pieces (worlds/hulls.py) reach its rim but leave the inside empty: a point in
    the middle at 60 % of its height is inside no piece, one in the wall near the rim is inside one."""
    import numpy as np
    from scipy.spatial import Delaunay

    from worlds import hulls

    asset = catalog.OBJECT_CATEGORIES[category].mesh
    assert asset.hollow
    pieces = hulls.pieces(asset)
    assert len(pieces) > hulls.SECTORS
    lo, hi = (np.array(v) for v in catalog.mesh_bounds(asset))
    up = "xyz".index(asset.up)
    mid = (lo + hi) / 2
    inside = mid.copy()
    inside[up] = lo[up] + 0.6 * (hi[up] - lo[up])
    allv = np.concatenate(pieces)
    # a point of the wall just under the rim, on the +x side: the piece vertices' outermost there
    band = np.abs(allv[:, up] - (hi[up] - 0.05 * (hi[up] - lo[up]))) < 0.05 * (hi[up] - lo[up])
    wall = allv[band][np.argmax(allv[band][:, 0])] - np.array([0.005 * (hi[0] - lo[0]), 0.0, 0.0])

    def within(p):
        return any(Delaunay(v).find_simplex(p[None])[0] >= 0 for v in pieces)

    assert not within(inside)
    assert within(wall)



def test_the_closing_commands_aim_the_fingers_where_they_say():
    """The normalised gripper actions map onto the controller's finger range: open at its top, the default
    close 1 cm past closed (what ManiSkill's Fetch aims at), a rim's firm close 4 cm past."""
    from skills.robot import GRIPPER_CLOSED, GRIPPER_FIRM, GRIPPER_OPEN
    from worlds.fetch import FINGER_TARGETS

    lo, hi = FINGER_TARGETS

    def aim(action):
        return lo + (action + 1.0) / 2.0 * (hi - lo)

    assert math.isclose(aim(GRIPPER_OPEN), 0.05) and math.isclose(aim(GRIPPER_CLOSED), -0.01, abs_tol=1e-9)
    assert math.isclose(aim(GRIPPER_FIRM), -0.04) and -1.0 <= GRIPPER_FIRM < GRIPPER_CLOSED < GRIPPER_OPEN <= 1.0
