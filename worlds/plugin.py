"""The built-in `world` and `explorer` plugins, registered through the `fetchcarry.plugins` entry-point
group exactly like third-party ones (pyproject: `worlds = "worlds.plugin"`).

- world `procedural`: `WorldLoader(config)` (worlds/loader.py); config `dataset` (a dataset dir whose
  `worlds/<id>/world.json` are loaded), `params` (generator knobs for `w<seed>` ids), `camera_size`.
- explorer `waypoints`: `WaypointExplorer(config)`; config `waypoints_per_room`, `headings`, `tilts`,
  `close_views` (per receptacle), or
  `dataset` (read the dataset's stored exploration of the world instead of rendering).

The spec-free explorer `frontier` is registered by skills/plugin.py: it maps as it goes with the `rgbd`
mapper's functions, so it lives with them in skills/ (worlds/ imports nothing from skills/).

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
                               "close_views": 3, "dataset": None})]
