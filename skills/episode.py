"""One fetch-and-carry episode run by the skills alone (navigate, grasp, navigate, place), as the
orchestrator's world host runs it, with the ground-truth target and receptacle standing in for the
selected images: used by the skills benchmark and the slow tests.

The navigation goals imitate the oracle's selected image: the base pose of an exploration image, i.e. a
waypoint of the explorer (worlds/explore.py, its default config) in the entity's room, nearest the entity,
at the explorer's heading that looks most directly at it (headings are 60 degrees apart, so the robot is
not facing the entity exactly).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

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
    yaw = min(yaws, key=lambda a: abs(math.remainder(a - want, 2 * math.pi)))
    return Pose2D(wp.x, wp.y, math.remainder(yaw, 2 * math.pi))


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


def run_episode(world, navigator, grasper, placer, target_id: str, receptacle_id: str) -> EpisodeResult:
    """Navigate to the target's image pose, grasp, navigate to the receptacle's, place; stop at the first
    failure. `skill_s` is the wall time of the four skill calls (world loading excluded)."""
    spec = world.spec
    obj = spec.object(target_id)
    rec = spec.receptacle(receptacle_id)
    goal_t = image_pose_for(spec, obj.position[:2], obj.room)
    goal_r = image_pose_for(spec, rec.position[:2], rec.room)
    out = EpisodeResult(world.world_id, target_id, receptacle_id)
    t0 = time.perf_counter()
    for name, call in (("navigate_target", lambda: navigator.navigate(world, goal_t)),
                       ("grasp", lambda: grasper.grasp(world, target_id)),
                       ("navigate_receptacle", lambda: navigator.navigate(world, goal_r)),
                       ("place", lambda: placer.place(world, receptacle_id))):
        res = call()
        out.results[name] = res
        if not res.success:
            break
    out.skill_s = time.perf_counter() - t0
    return out
