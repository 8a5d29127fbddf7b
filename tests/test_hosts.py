"""The world host's skill phases on the test-double plugins, in process (the runner wraps the same class in
a Ray actor)."""

from __future__ import annotations

import dataclasses

import pytest

from orchestrator.fakes import fake_specs
from orchestrator.hosts import SelectionHost, WorldHost
from plugins.roles.selection import SelectionRequest
from plugins.roles.skills import Sighting
from plugins.types import Exploration, Ranked, Ranking


def _held(tmp_path, **plugins):
    """A world host whose robot holds the target, the spec, and a sighting of the receptacle."""
    spec = fake_specs(1, navigator="short", **plugins)[0]
    host = WorldHost(str(tmp_path))
    images = Exploration.from_dict(host.explore(spec.to_dict())).images
    image = next(im for im in images if im.shows(spec.receptacle, 1))
    sighting = Sighting(image.without_ground_truth(), None).to_dict()
    assert host.navigate(spec.to_dict(), images[0].base_pose.to_dict(), True)["success"]
    assert host.grasp(spec.to_dict(), Sighting(images[0].without_ground_truth(), None).to_dict())["success"]
    return host, spec, image, sighting


def test_a_drive_to_the_receptacle_that_stops_short_still_lets_the_placer_try(tmp_path):
    """The receptacle image's pose is only where it was seen from: the placer goes on from where the base
    stopped (a Fetch whose carried arm met a wall in a corner stopped 0.25 m short in 4 of 5 episodes)."""
    host, spec, image, sighting = _held(tmp_path)
    out = host.place(spec.to_dict(), image.base_pose.to_dict(), sighting)
    assert out["success"], out
    assert out["detail"]["navigate"]["reason"].startswith("base stopped 0.250 m")


def test_when_the_placer_fails_after_a_short_stop_the_reason_names_both(tmp_path):
    host, spec, image, sighting = _held(tmp_path, placer="fail")
    out = host.place(spec.to_dict(), image.base_pose.to_dict(), sighting)
    assert not out["success"]
    assert out["reason"] == ("could not reach the receptacle (base stopped 0.250 m / 0.000 rad from the goal), "
                             "then: no free spot seen")


def test_each_fresh_attempt_seeds_the_processs_random_streams_from_the_episode_id(tmp_path):
    """mplib's IK draws its random starts from the C library's rand(): unseeded, an episode's plans depended
    on the episodes the host ran before it (plugins/seeding.py)."""
    import ctypes
    import dataclasses

    rand = ctypes.CDLL(None).rand
    spec = fake_specs(1)[0]
    host = WorldHost(str(tmp_path))
    goal = Exploration.from_dict(host.explore(spec.to_dict())).images[0].base_pose.to_dict()

    def draws(s, fresh=True):
        host.navigate(s.to_dict(), goal, fresh)
        return [rand() for _ in range(3)]

    first = draws(spec)
    assert draws(spec) == first
    assert draws(spec, fresh=False) != first  # a later phase of the attempt goes on with the stream
    assert draws(dataclasses.replace(spec, episode_id=spec.episode_id + "-b")) != first


def _request(tmp_path) -> SelectionRequest:
    spec = fake_specs(1)[0]
    images = Exploration.from_dict(WorldHost(str(tmp_path)).explore(spec.to_dict())).images[:3]
    ranking = {m: Ranking(m, tuple(Ranked(im.image_id, 1.0) for im in images)) for m in ("target", "receptacle")}
    return SelectionRequest("b", spec.episode_id, spec.instruction, ranking, {im.image_id: im for im in images},
                            spec.target, spec.receptacle, 3)


def test_the_selection_host_refuses_ground_truth_for_a_selector_that_does_not_read_it(tmp_path):
    """A selector whose entry does not declare `ground_truth` (top1, web, terminal) must never see ids or
    visibility: a request carrying them is the runner's bug, refused; the oracle gets them."""
    host, request = SelectionHost(), _request(tmp_path)
    assert request.images[next(iter(request.images))].visible  # the explorer's records carry visibility
    with pytest.raises(RuntimeError, match="does not read ground truth"):
        host.select({"name": "top1", "config": {}}, request.to_dict())
    assert host.select({"name": "top1", "config": {}}, request.without_ground_truth().to_dict())["target_image"]
    assert host.select({"name": "oracle", "config": {}}, request.to_dict())["target_image"] == "w0-000"


def test_an_unscored_grasp_keeps_the_graspers_verdict_and_says_what_it_holds(tmp_path):
    """Without ids nothing scores the grasp: the grasper's own verdict stands, and the world's account of
    what happened (`describe_outcome`) goes into the result."""
    spec = dataclasses.replace(fake_specs(1)[0], target=None, receptacle=None)
    host = WorldHost(str(tmp_path))
    images = Exploration.from_dict(host.explore(spec.to_dict())).images
    host.navigate(spec.to_dict(), images[1].base_pose.to_dict(), True)
    out = host.grasp(spec.to_dict(), Sighting(images[1].without_ground_truth(), None).to_dict())
    assert out["success"] and out["detail"]["outcome"]["summary"] == "obj1 held"
