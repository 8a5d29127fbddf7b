"""Whether a task could be done at all: room on the receptacle's top for the target (ground truth, for the
benchmarks' scoring: a placer cannot be blamed for a top that is full)."""

from __future__ import annotations

import dataclasses

from worlds.scoring import free_radius, has_room


def test_a_washing_machine_top_with_a_kettle_has_no_room_for_a_large_plate(skills_loader):
    """w140: the rim benchmark's large plate (26.8 cm) for a 48 cm washing machine top that holds a small kettle;
    the perception placer found no free spot there. With the kettle gone, the plate fits."""
    spec = skills_loader.spec("w140")
    plate, rec = spec.object("obj5"), spec.receptacle("rec6")
    assert (plate.category, plate.size, rec.kind) == ("plate", "large", "washing machine")
    there = [o.id for o in spec.objects if o.on == rec.id]
    assert there
    world = skills_loader.load_spec(spec)
    assert 0.05 < free_radius(world, plate.id, rec.id) < 0.13 and not has_room(world, plate.id, rec.id)
    assert has_room(world, there[0], plate.on)  # a small object on the plate's own table
    bare = dataclasses.replace(spec, objects=tuple(o for o in spec.objects if o.on != rec.id))
    world = skills_loader.load_spec(bare)
    assert free_radius(world, plate.id, rec.id) > 0.14 and has_room(world, plate.id, rec.id)
