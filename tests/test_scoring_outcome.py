"""What an episode did to the world, read from the simulator afterwards (`worlds.scoring.describe_outcome`):
the report's account of an episode without target and receptacle ids, which nothing can score."""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.slow  # builds a world in the session's simulator


def test_the_outcome_names_the_object_carried_and_the_one_held(fresh_world):
    import sapien

    from worlds.scoring import describe_outcome, place_failure
    from worlds.shapes import lowest_point

    world = fresh_world("w140")
    assert describe_outcome(world) == {"held": None, "moved": [], "summary": "nothing moved"}
    carried, lifted = world.spec.objects[:2]
    onto = next(r for r in world.spec.receptacles if r.id not in (carried.on, lifted.on))
    actor = world.actor(carried.id)
    x0, y0, x1, y1 = onto.footprint
    actor.set_pose(sapien.Pose([(x0 + x1) / 2, (y0 + y1) / 2, onto.top_height + 0.3]))
    actor.set_pose(sapien.Pose([(x0 + x1) / 2, (y0 + y1) / 2,
                                onto.top_height + 0.3 - (lowest_point(actor) - onto.top_height)]))
    up = world.actor(lifted.id)
    up.set_pose(sapien.Pose([*lifted.position[:2], world.spec.receptacle(lifted.on).top_height + 0.4]))
    outcome = describe_outcome(world)
    moved = {m["object"]: m for m in outcome["moved"]}
    assert set(moved) == {carried.id, lifted.id}
    assert (moved[carried.id]["from"], moved[carried.id]["onto"]) == (carried.on, onto.id)
    assert (moved[lifted.id]["from"], moved[lifted.id]["onto"]) == (lifted.on, None)
    assert outcome["held"] == lifted.id
    what = f"{carried.colour} {carried.category}"
    assert f"{carried.id} ({what}) carried from {carried.on} onto {onto.id}" in outcome["summary"]
    assert f"{lifted.id} ({lifted.colour} {lifted.category}) held, taken from {lifted.on}" in outcome["summary"]
    # a placement that is not the task, judged for an episode with ids: the carried object on another
    # receptacle than the episode's, or another object than the episode's target on its receptacle
    assert place_failure(world, carried.id, carried.on) == "wrong receptacle"
    assert place_failure(world, lifted.id, onto.id) == "wrong object"
