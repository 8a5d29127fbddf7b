"""The built-in `world` and `explorer` plugins, registered through the `fetchcarry.plugins` entry-point
group exactly like third-party ones (pyproject: `worlds = "worlds.plugin"`).

- world `procedural`: `WorldLoader(config)` (worlds/loader.py); config `dataset` (a dataset dir whose
  `worlds/<id>/world.json` are loaded), `params` (generator knobs for `w<seed>` ids), `camera_size`.
- explorer `waypoints`: `WaypointExplorer(config)`; config `waypoints_per_room`, `headings`, `tilts`,
  `close_views` (per receptacle), or
  `dataset` (read the dataset's stored exploration of the world instead of rendering).
- explorer `frontier`: `FrontierExplorer(config)` (worlds/frontier.py), reads no spec: sweeps from where the
  robot stands, frontiers of the floor grid it maps as it goes, close views of the tops it found; config
  `headings`, `tilts`, `max_sweeps`, `close_views` (per surface), `max_images`, ... or `dataset`.

Imports of the simulator happen inside the factories, so listing plugins stays cheap.
"""

from __future__ import annotations

from plugins import Provided, hookimpl


def _world_loader(config):
    from worlds.loader import WorldLoader  # the simulator is imported on the first load

    return WorldLoader(config)


def _explorer(config):
    from worlds.explore import WaypointExplorer

    return WaypointExplorer(config)


def _frontier(config):
    from worlds.frontier import FrontierExplorer

    return FrontierExplorer(config)


@hookimpl
def fetchcarry_worlds():
    return [Provided("procedural", _world_loader,
                     description="Seeded procedural homes (1-3 rooms, look-alike furniture and objects) in "
                                 "SAPIEN/ManiSkill with Fetch; ids 'w<seed>' or a dataset's worlds",
                     defaults={"dataset": None, "params": {}, "camera_size": 320})]


@hookimpl
def fetchcarry_explorers():
    return [Provided("waypoints", _explorer,
                     description="Fetch head camera at reachable waypoints per room, several headings and "
                                 "tilts, plus close views of every piece of furniture's top; RGB + depth + "
                                 "segmentation, cached per world",
                     defaults={"waypoints_per_room": 3, "headings": 10, "tilts": [0.0, 0.3, 0.6],
                               "close_views": 3, "dataset": None}),
            Provided("frontier", _frontier,
                     description="Reads no spec: head-camera RGB-D sweeps from where the robot stands, then at "
                                 "the frontiers of the floor grid it maps as it goes, then close views of the "
                                 "horizontal surfaces it found; same image records as 'waypoints', cached",
                     defaults={"headings": 10, "tilts": [0.0, 0.3, 0.6], "max_sweeps": 9, "close_views": 3,
                               "max_images": 360, "dataset": None})]
