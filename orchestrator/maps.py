"""Robot maps on disk: each world's map stored beside its exploration, rebuilt when stale or unreadable.

A map is built once per world, exploration and mapper (seconds for `rgbd`) and read back by every later
episode of that world, in any process. The file is JSON (plugins/roles/mapping.py `RobotMap.to_dict`), named
by the mapper and its config, and holds a key of what it was built from: the map schema, the mapper's name,
version and config, and every image's id and camera pose. A file whose key differs (a new exploration, a
new mapper version), that does not parse, or that is not a map, is rebuilt and replaced (written to a temp
file, then renamed: a host killed mid-write leaves the old file or none, never half of one).

Mappers whose `stored` attribute is False (`oracle-spec`: read from the spec in milliseconds, with exact
floor grids that the file would not hold) are built every time.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from plugins import config_hash
from plugins.files import atomic_write_text
from plugins.roles.mapping import SCHEMA, RobotMap
from plugins.types import ContractError, Exploration

DEFAULT_MAPPER = "rgbd"  # for episode records stored before the mapper role existed


def map_key(name: str, version: str, config: dict[str, Any], exploration: Exploration) -> str:
    blob = json.dumps({"schema": SCHEMA, "mapper": name, "version": version, "config": config,
                       "images": [[r.image_id, list(r.camera_pose)] for r in exploration.images]},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def read_map(path: Path, key: str) -> RobotMap | None:
    """The map stored at `path` if it is a readable map built for `key`, else None."""
    try:
        data = json.loads(Path(path).read_text())
        if data.get("key") != key:
            return None
        return RobotMap.from_dict(data)
    except (OSError, ValueError, AttributeError, ContractError):
        return None


def load_or_build(mapper: Any, name: str, config: dict[str, Any], exploration: Exploration, world: Any,
                  folder: Path) -> RobotMap:
    """The world's map: the stored one where it is current, else `mapper.build(exploration, world)`, stored."""
    if not getattr(mapper, "stored", True):
        return _checked(mapper.build(exploration, world), name)
    key = map_key(name, str(getattr(mapper, "version", "1")), config, exploration)
    path = Path(folder) / f"{name}-{config_hash(config)}.json"
    found = read_map(path, key)
    if found is not None:
        return found
    built = _checked(mapper.build(exploration, world), name)
    atomic_write_text(path, json.dumps({**built.to_dict(), "key": key}))
    return built


def _checked(value: Any, name: str) -> RobotMap:
    if not isinstance(value, RobotMap):
        raise ContractError(f"mapper {name!r} returned {type(value).__name__}, expected RobotMap")
    return value
