"""One fetch-and-carry episode run by the skills alone (navigate, grasp, navigate, place), as the
orchestrator's world host runs it, from sightings of the selected images, scored from ground truth after
each skill: used by the skills benchmark and the slow tests.

`sighting_of` plays the oracle user who picks the image showing the entity best and points at it.
`image_pose_for` imitates an oracle image's base pose without an exploration (for tests that call the oracle
skills by entity id): a waypoint of the explorer (worlds/explore.py, its default config) in the entity's
room, nearest the entity, at the explorer's heading that looks most directly at it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from plugins.roles.skills import Sighting
from plugins.rotations import wrap_angle
from plugins.types import Pose2D, SkillResult
from worlds.floorplan import FloorPlan


def image_pose_for(spec, entity_xy: tuple[float, float], room: str) -> Pose2D:
    """Where an exploration image showing the entity was taken from (see the module docstring)."""
    from worlds.explore import ExploreConfig, hash_unit

    config = ExploreConfig()
    wps = [w for w in FloorPlan(spec).waypoints(config.waypoints_per_room) if w.room == room]
    wp = min(wps, key=lambda w: math.dist((w.x, w.y), entity_xy))
    phase = (hash_unit(wp.id) * 2 * math.pi) / config.headings  # the explorer's own heading formula
    want = math.atan2(entity_xy[1] - wp.y, entity_xy[0] - wp.x)
    yaws = [phase + h * 2 * math.pi / config.headings for h in range(config.headings)]
    yaw = min(yaws, key=lambda a: abs(wrap_angle(a - want)))
    return Pose2D(wp.x, wp.y, wrap_angle(yaw))


def sighting_of(exploration, world, entity_id: str, min_pixels: int = 30) -> Sighting | None:
    """The sighting a pointing oracle user gives for `entity_id`: the exploration image that shows it with the
    most pixels (ground-truth visibility), with the pixel nearest its mask's centre. None if no image shows
    it with `min_pixels`."""
    from retrieval.data import load_seg
    from retrieval.segmenters import sibling
    from skills.perception import pixel_inside

    shown = [im for im in exploration.images if im.visible.get(entity_id, 0) >= min_pixels]
    if not shown:
        return None
    best = max(shown, key=lambda im: im.visible[entity_id])
    seg_path = best.meta.get("seg") or sibling(best.path, ".seg.png")
    pixel = pixel_inside(load_seg(seg_path) == world.seg_ids[entity_id])
    return Sighting(best.without_ground_truth(), pixel)


@dataclass
class EpisodeResult:
    world_id: str
    target: str
    receptacle: str
    results: dict[str, SkillResult] = field(default_factory=dict)
    skill_s: float = 0.0

    @property
    def grasped(self) -> bool:
        return "grasp" in self.results and self.results["grasp"].success

    @property
    def placed(self) -> bool:
        return "place" in self.results and self.results["place"].success


def run_episode(world, navigator, grasper, placer, target: Sighting, receptacle: Sighting, target_id: str,
                receptacle_id: str, robot_view=None) -> EpisodeResult:
    """Navigate to the target image's pose, grasp, navigate to the receptacle image's pose, place; stop at the
    first failure. The grasp and the place are scored from ground truth afterwards (worlds/scoring.py), with
    `target_id` / `receptacle_id`, which the skills never see. `skill_s` is the wall time of the four skill
    calls and their scoring (world loading excluded). The process's random streams are seeded from the three ids
    first (plugins/seeding.py), so an episode replays alike whatever ran before it. `robot_view`: what the skills
    act on instead of the World (plugins/roles/skills.py `RobotView`); the scoring always reads the World."""
    from plugins.seeding import seed_episode
    from skills.robot import robot_for
    from worlds.scoring import score_grasp, score_place

    out = EpisodeResult(world.world_id, target_id, receptacle_id)
    seed_episode(f"{world.world_id}/{target_id}/{receptacle_id}")
    t0 = time.perf_counter()
    robot = robot_for(world)
    given = world if robot_view is None else robot_view
    for name, call in (("navigate_target", lambda: navigator.navigate(given, target.image.base_pose)),
                       ("grasp", lambda: score_grasp(world, grasper.grasp(given, target), target_id)),
                       ("navigate_receptacle", lambda: navigator.navigate(given, receptacle.image.base_pose)),
                       ("place", lambda: score_place(world, placer.place(given, receptacle), target_id,
                                                     receptacle_id, lambda n: robot.step(n=n)))):
        res = call()
        out.results[name] = res
        if not res.success:
            break
    out.skill_s = time.perf_counter() - t0
    return out
