"""The ground-truth boundary: the default skills act on what the robot has (`RobotView`: its body, cameras,
joints, base pose and its own map), never on the World's spec, entities or their poses."""

from __future__ import annotations

import pytest

from plugins.roles.skills import GroundTruthError, RobotView

TARGET, RECEPTACLE = "obj3", "rec11"  # w5: a toy duck on a table; a coffee table with room


def test_a_robot_view_gives_the_robot_and_refuses_the_simulators_knowledge():
    class World:  # a stand-in World (test double)
        spec = "the blueprint"
        base = "the env"

        def actor(self, entity_id):
            return entity_id

    view = RobotView(World(), robot_map="map")
    assert view.base == "the env" and view.robot_map == "map"
    for name in ("spec", "actor", "seg_ids", "surface", "floorplan", "score_grasp", "per_scene_labels"):
        with pytest.raises(GroundTruthError, match=f"world.{name} is simulator ground truth"):
            getattr(view, name)


def test_only_skills_registered_with_ground_truth_get_the_world():
    from plugins import Registry

    reg = Registry(extra_modules=("skills.plugin",), entry_points=False)
    reads = {(role, e.provided.name) for role in ("mapper", "navigator", "grasper", "placer")
             for e in (reg.get(role, n) for n in reg.names(role)) if e.provided.ground_truth}
    assert {("mapper", "rgbd"), ("navigator", "planar"), ("grasper", "perception"),
            ("placer", "perception")}.isdisjoint(reads)
    assert {("mapper", "oracle-spec"), ("grasper", "oracle-mplib"), ("placer", "oracle-surface")} <= reads


@pytest.mark.slow
def test_the_default_pipeline_carries_the_target_without_ground_truth(fresh_world, mapped_w5):
    """planar + perception + perception on the rgbd map, handed a RobotView only: any read of the spec, an
    entity or its pose raises GroundTruthError and fails the episode (try: read `world.spec` in a skill)."""
    from plugins import Registry
    from skills.episode import run_episode, sighting_of

    _, exploration, robot_map = mapped_w5
    world = fresh_world("w5")
    world.robot_map = robot_map
    reg = Registry(extra_modules=("skills.plugin",), entry_points=False)
    nav, grasper, placer = (reg.create(role, "planar" if role == "navigator" else "perception")
                            for role in ("navigator", "grasper", "placer"))
    target, receptacle = sighting_of(exploration, world, TARGET), sighting_of(exploration, world, RECEPTACLE)
    ep = run_episode(world, nav, grasper, placer, target, receptacle, TARGET, RECEPTACLE,
                     robot_view=RobotView(world, robot_map))
    assert ep.grasped, ep.results["grasp"].reason
    assert ep.placed, (ep.results["place"].reason, ep.results["place"].detail)
