"""The built-in skill plugins: explorer `frontier` (reads no spec, maps as it goes); mappers `rgbd`
(default) and `oracle-spec`; navigators `planar` (default) and `teleport`; graspers `perception` (default),
`oracle-mplib` and `kinematic-attach`; placers `perception` (default) and `oracle-surface`.

Every skill plans on the robot map the episode's mapper built (plugins/roles/mapping.py): `rgbd` from the
exploration's depth images, `oracle-spec` from the world's spec.

The `perception` skills act on what the robot sees (the selected image, its depth and camera pose, the live
head camera); the oracles read simulator ground truth (which entity the image's mask shows, its true pose)
and are kept to measure the gap (bench/skills.py).

Factories import their modules when called, so listing plugins (the CLI, a Ray actor choosing by name)
does not load SAPIEN, mplib or torch.

Configs (all optional):
- `frontier` (explorer): FrontierConfig fields (skills/frontier.py: `headings`, `tilts`, `max_sweeps`,
  `close_views` per surface, `max_images`, ...) or `dataset` (read the dataset's stored exploration).
- `rgbd` (mapper): RgbdMapConfig fields (skills/mapping_rgbd.py: `stride`, `min_area`, `clutter_height`, ...).
- `planar`: DriveParams fields (`max_speed`, `max_turn`, `accel`, `pos_tol`, `yaw_tol`, `max_steps`, ...).
- `perception` (grasper): `cache_dir` (prepared URDF cache; default ~/.cache/fetchcarry/mplib or
  $FETCHCARRY_CACHE/mplib), `planning_time` (RRT seconds per plan), `drive` (DriveParams for the stand-off
  approach), `match_distance` (metres between where the image shows the object and what is seen there).
- `oracle-mplib`: `cache_dir`, `planning_time`, `drive`.
- `kinematic-attach`: `cache_dir`, `drive`.
- `perception` (placer), `oracle-surface`: `cache_dir`, `planning_time`, `drive`; the `perception`
  placer also `slow_planning_time` (RRT's budget for one more try of the first pose it missed) and
  `selected_view` (default true: the selected receptacle image's points join the live views').
"""

from __future__ import annotations

from plugins import Provided, hookimpl


def _frontier(config):
    from skills.frontier import FrontierExplorer

    return FrontierExplorer(config)


def _planar(config):
    from skills.navigation import PlanarNavigator

    return PlanarNavigator(config)


def _teleport(config):
    from skills.oracle_navigation import TeleportNavigator

    return TeleportNavigator(config)


def _rgbd_mapper(config):
    from skills.mapping_rgbd import RgbdMapper

    return RgbdMapper(config)


def _oracle_spec_mapper(config):
    from skills.mapping_oracle import OracleSpecMapper

    return OracleSpecMapper(config)


def _perception_grasper(config):
    from skills.perception_grasping import PerceptionGrasper

    return PerceptionGrasper(config)


def _oracle_mplib(config):
    from skills.oracle_grasping import MplibGrasper

    return MplibGrasper(config)


def _kinematic_attach(config):
    from skills.oracle_grasping import KinematicAttachGrasper

    return KinematicAttachGrasper(config)


def _perception_placer(config):
    from skills.perception_placing import PerceptionPlacer

    return PerceptionPlacer(config)


def _oracle_surface(config):
    from skills.oracle_placing import SurfacePlacer

    return SurfacePlacer(config)


@hookimpl
def fetchcarry_mappers() -> list[Provided]:
    return [
        Provided("rgbd", _rgbd_mapper, "floor grid, furniture tops and arm obstacles from the exploration's "
                 "depth images and camera poses (default)"),
        Provided("oracle-spec", _oracle_spec_mapper, "the same map read from the world's spec: ground truth, "
                 "a perfect map to compare against", ground_truth=True),
    ]


@hookimpl
def fetchcarry_navigators() -> list[Provided]:
    return [
        Provided("planar", _planar, "A* on the robot map's floor grid, then base velocity control (default)"),
        Provided("teleport", _teleport, "sets the base pose directly: fast evaluation, no driving simulated",
                 ground_truth=True),
    ]


@hookimpl
def fetchcarry_graspers() -> list[Provided]:
    return [
        Provided("perception", _perception_grasper,
                 "finds the selected image's object in a fresh RGB-D view, top-down grasp from its point cloud "
                 "(default)"),
        Provided("oracle-mplib", _oracle_mplib,
                 "oracle: reads simulator ground truth (the object's true pose); mplib-planned top-down grasp",
                 ground_truth=True),
        Provided("kinematic-attach", _kinematic_attach,
                 "oracle: reads simulator ground truth; arm set to an IK pose at the object, object attached "
                 "kinematically: fast evaluation only", ground_truth=True),
    ]


@hookimpl
def fetchcarry_placers() -> list[Provided]:
    return [
        Provided("perception", _perception_placer,
                 "finds the selected image's surface in a fresh RGB-D view, lowers onto a free spot (default)"),
        Provided("oracle-surface", _oracle_surface,
                 "oracle: reads simulator ground truth (receptacle geometry, object poses); lower onto its top",
                 ground_truth=True),
    ]


@hookimpl
def fetchcarry_explorers() -> list[Provided]:
    return [Provided("frontier", _frontier,
                     description="Reads no spec: head-camera RGB-D sweeps from where the robot stands, then at "
                                 "the frontiers of the floor grid it maps as it goes, then close views of the "
                                 "horizontal surfaces it found; same image records as 'waypoints', cached",
                     defaults={"headings": 10, "tilts": [0.0, 0.3, 0.6], "max_sweeps": 9, "close_views": 3,
                               "max_images": 360, "dataset": None})]
