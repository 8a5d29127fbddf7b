"""The built-in skill plugins: navigators `planar` (default) and `teleport`, graspers `mplib` (default) and
`kinematic-attach`, placer `surface`.

Factories import their modules when called, so listing plugins (the CLI, a Ray actor choosing by name)
does not load SAPIEN, mplib or torch.

Configs (all optional):
- `planar`: DriveParams fields (`max_speed`, `max_turn`, `accel`, `pos_tol`, `yaw_tol`, `max_steps`, ...).
- `mplib`: `cache_dir` (prepared URDF cache; default ~/.cache/fetchcarry/mplib or $FETCHCARRY_CACHE/mplib),
  `planning_time` (RRT seconds per plan), `drive` (DriveParams for the stand-off approach when no navigator
  ran before).
- `kinematic-attach`: `cache_dir`, `drive`.
- `surface`: `cache_dir`, `planning_time`, `drive`.
"""

from __future__ import annotations

from plugins import Provided, hookimpl


def _planar(config):
    from skills.navigation import PlanarNavigator

    return PlanarNavigator(config)


def _teleport(config):
    from skills.navigation import TeleportNavigator

    return TeleportNavigator(config)


def _mplib(config):
    from skills.grasping import MplibGrasper

    return MplibGrasper(config)


def _kinematic_attach(config):
    from skills.grasping import KinematicAttachGrasper

    return KinematicAttachGrasper(config)


def _surface(config):
    from skills.placing import SurfacePlacer

    return SurfacePlacer(config)


@hookimpl
def fetchcarry_navigators() -> list[Provided]:
    return [
        Provided("planar", _planar, "A* on the floor plan's occupancy grid, then base velocity control (default)"),
        Provided("teleport", _teleport, "sets the base pose directly: fast evaluation, no driving simulated"),
    ]


@hookimpl
def fetchcarry_graspers() -> list[Provided]:
    return [
        Provided("mplib", _mplib, "mplib-planned top-down grasp, verified by ManiSkill's is_grasping (default)"),
        Provided("kinematic-attach", _kinematic_attach,
                 "arm set to an IK pose at the object, object attached kinematically: fast evaluation only"),
    ]


@hookimpl
def fetchcarry_placers() -> list[Provided]:
    return [Provided("surface", _surface, "lower onto the receptacle's top, release, check it rests there")]
