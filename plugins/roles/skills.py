"""Roles `navigator`, `grasper`, `placer`: the manipulation skills run on the world host's simulator.

What a skill is given is what a robot has, never an entity id or a simulator pose:
- the navigator: the base pose an exploration image was taken from;
- the grasper: a `Sighting` of the selected target image; the placer: a `Sighting` of the selected
  receptacle image;
- all three: the live robot as a `RobotView` (below): its body, head camera, joints and base pose, and the
  robot's own map (plugins/roles/mapping.py: floor grid, furniture tops, arm obstacles, built by the
  episode's mapper from the exploration). Not the World: not its spec, its entities or their poses.

The base pose read from the simulator (`RobotView.base_pose`, the base joints) is the one localisation
assumption: a real robot has odometry and a localiser there.

Why a sighting and not the target id: a user picks an image (and may point into it); the robot must find the
thing it shows. Grasping a look-alike is then a possible outcome, and it is judged after the fact, from the
simulator's ground truth, by the world host (worlds/scoring.py) — never inside a skill.

Skills whose entry declares `Provided(..., ground_truth=True)` (the `oracle-*` ones, and the fast evaluation
paths `teleport` and `kinematic-attach`, which move the simulator's bodies directly) get the World itself and
read simulator ground truth (the image's ground-truth mask, the object's true pose); they are kept to measure
the gap to the perception skills. Every other skill gets the `RobotView`, which raises `GroundTruthError` on
anything else (tests/test_ground_truth.py runs the default pipeline so).

Each returns a `SkillResult`; a failure the robot can have (object slipped, goal unreachable, nothing seen
there) is a `SkillResult(success=False, reason=...)`, not an exception. Exceptions are for bugs and broken
input. A skill's `success` is its own belief (fingers closed on something, the object seen on the surface).

Each attempt of an episode starts with the host process's random streams (the C library's `rand()`, Python's
`random`, numpy's global generator) seeded from the episode id (plugins/seeding.py): a skill that draws from
them replays alike for one episode, whatever the host ran before it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

from plugins.markers import hookspec
from plugins.provided import Provided
from plugins.types import ContractError, ImageRecord, Pose2D, SkillResult


class GroundTruthError(ContractError):
    """A skill without `ground_truth` reached for what only the simulator knows."""


class RobotView:
    """What the robot has of a World: the simulator env (`base`, `env`: the robot's body, its cameras, the
    physics step), its joints (`qpos`, `set_joints`), its base pose (`base_pose`, the localisation
    assumption), `head_camera()`, the world host's `step_observers` (recording) and `robot_map`. Everything
    else of the World (`spec`, `actor`, `seg_ids`, `surface`, `floorplan`, scoring, ...) raises.

    One per World (the host keeps it), so a skill's robot state (what it holds) lasts from grasp to place."""

    ROBOT_HAS = frozenset({"world_id", "base", "env", "qpos", "set_joints", "base_pose", "set_base_pose",
                           "head_camera", "step_observers"})

    def __init__(self, world: Any, robot_map: Any):
        self._world = world
        self.robot_map = robot_map

    def __getattr__(self, name: str) -> Any:
        if name in RobotView.ROBOT_HAS:
            return getattr(self._world, name)
        raise GroundTruthError(f"world.{name} is simulator ground truth, not what the robot has; only skills "
                               "registered with ground_truth=True (oracle-*) get the World")


def simulator_of(world: Any) -> Any:
    """The World behind a `RobotView` (or `world` itself): for the simulator's own bookkeeping of the robot's
    body (skills/robot.py `robot_for`: one Robot per World), never for a skill's decisions."""
    return world._world if isinstance(world, RobotView) else world


@dataclass(frozen=True)
class Sighting:
    """A selected exploration image as the robot has it.

    - `image`: the record without ground truth (`visible` and `bbox` emptied): id, file path (RGB), base
      pose, camera pose (x, y, z, qw, qx, qy, qz; SAPIEN camera frame), `meta["depth"]` (16-bit PNG, mm).
      `meta["seg"]` names the simulator's mask of the image: ground truth, read by `oracle-*` skills only.
    - `pixel`: (u, v) the user or the retriever points at; None: the skill picks the segment itself (for a
      target the plausible object nearest the image centre, for a receptacle the surface there).
    - `intrinsic`: the camera's 3x3 K; None: read from the `exploration.json` beside the images, else the
      live head camera's (the images come from the same camera).
    """

    image: ImageRecord
    pixel: tuple[int, int] | None = None
    intrinsic: tuple[tuple[float, ...], ...] | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"image": self.image.to_dict(), "pixel": list(self.pixel) if self.pixel is not None else None,
                "intrinsic": [list(r) for r in self.intrinsic] if self.intrinsic is not None else None}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Sighting:
        if not isinstance(data, dict) or not isinstance(data.get("image"), dict):
            raise ContractError(f"Sighting: expected {{'image': {{...}}, 'pixel': ...}}, got {data!r:.80}")
        pixel = data.get("pixel")
        if pixel is not None:
            if not (isinstance(pixel, list | tuple) and len(pixel) == 2
                    and all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in pixel)):
                raise ContractError(f"Sighting: pixel must be two non-negative integers (u, v), got {pixel!r}")
            pixel = (int(pixel[0]), int(pixel[1]))
        k = data.get("intrinsic")
        intrinsic = tuple(tuple(float(v) for v in row) for row in k) if k is not None else None
        return cls(ImageRecord.from_dict(data["image"]).without_ground_truth(), pixel, intrinsic)


class Navigator(Protocol):
    def navigate(self, world: RobotView | Any, goal: Pose2D) -> SkillResult:
        """Move the robot base to `goal` (the pose an exploration image was taken from)."""


class Grasper(Protocol):
    def grasp(self, world: RobotView | Any, target: Sighting) -> SkillResult:
        """Grasp and lift the object the sighting shows, from where the navigator left the robot (at the
        image's base pose); end holding it in the carry pose."""


class Placer(Protocol):
    def place(self, world: RobotView | Any, receptacle: Sighting) -> SkillResult:
        """Put the held object on the receptacle the sighting shows; the navigator has already brought the
        robot to the image's base pose (or as near to it as it got: a drive that stopped short is not the end
        of the phase). Whether it truly rests on the right receptacle is scored afterwards
        from ground truth (worlds/scoring.py), not here.
        """


@hookspec
def fetchcarry_navigators() -> list[Provided]:
    """Offer navigators: `Provided(name, factory)` where `factory(config)` returns a `Navigator`."""


@hookspec
def fetchcarry_graspers() -> list[Provided]:
    """Offer graspers: `Provided(name, factory)` where `factory(config)` returns a `Grasper`."""


@hookspec
def fetchcarry_placers() -> list[Provided]:
    """Offer placers: `Provided(name, factory)` where `factory(config)` returns a `Placer`."""
