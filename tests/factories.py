"""Episode specs for orchestrator tests, built on the test-double plugins of tests/doubles.py, and small
hand-made datasets."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from orchestrator.episode import EpisodeSpec, PluginChoice


def fake_plugins(**overrides: Any) -> dict[str, PluginChoice]:
    """All roles on the fake plugins; `grasper="hang"` or `grasper=("fake", {"spin_s": 1})` overrides."""
    names = {"world": "fake", "explorer": "fake", "mapper": "fake", "retriever": "phrase", "selector": "oracle",
             "navigator": "fake", "grasper": "fake", "placer": "fake"}
    choices = {}
    for role, name in names.items():
        given = overrides.get(role, name)
        name, config = (given, {}) if isinstance(given, str) else given
        choices[role] = PluginChoice(name, config)
    return choices


def fake_specs(n: int, worlds: int = 2, k: int = 5, **plugin_overrides: Any) -> list[EpisodeSpec]:
    plugins = fake_plugins(**plugin_overrides)
    return [EpisodeSpec(episode_id=f"e{i:03d}", world_id=f"w{i % worlds}",
                        instruction=f"bring obj{i % 4} to rec{i % 3}", target=f"obj{i % 4}",
                        receptacle=f"rec{i % 3}", plugins=plugins, k=k, target_phrase=f"obj{i % 4}",
                        receptacle_phrase=f"rec{i % 3}") for i in range(n)]


def assert_exactly_once(store, batch_id: str, n: int) -> list[dict[str, Any]]:
    """0 lost, 0 duplicated: every episode has one result and exactly one 'finished' event."""
    results = store.results(batch_id)
    assert sorted(r["episode_id"] for r in results) == sorted(store.episode_ids(batch_id))
    finished = [e["episode"] for _, e in store.events(batch_id, count=100000) if e["type"] == "finished"]
    assert len(finished) == len(set(finished)) == n
    return results


def write_dataset(root: Path, world: dict[str, Any], instructions: list[dict[str, Any]]) -> Path:
    """A complete one-world dataset (test split) with an empty exploration, as `dataset build` lays it out;
    `world` is a world spec dict, its `world_id` the world's folder."""
    w = root / "worlds" / world["world_id"]
    w.mkdir(parents=True)
    (root / "manifest.json").write_text(json.dumps({"schema": 1, "kind": "fetchcarry-dataset", "splits": {
        "train": [], "val": [], "test": [world["world_id"]]}}))
    (w / "world.json").write_text(json.dumps(world))
    (w / "exploration.json").write_text(json.dumps({"world_id": world["world_id"], "images": []}))
    (w / "instructions.json").write_text(json.dumps({"schema": 1, "instructions": instructions}))
    (w / ".complete").write_text("{}")
    return w


def write_spec_file(path: Path, specs: list[EpisodeSpec]) -> Path:
    """`specs` as the JSON spec file `fetchcarry run` reads (the plugins of the first spec for all)."""
    data = {"schema": 1, "k": 5,
            "plugins": {role: c.to_dict() for role, c in specs[0].plugins.items()},
            "episodes": [{"id": s.episode_id, "world_id": s.world_id, "instruction": s.instruction,
                          "target": s.target, "receptacle": s.receptacle, "target_phrase": s.target_phrase,
                          "receptacle_phrase": s.receptacle_phrase} for s in specs]}
    path.write_text(json.dumps(data))
    return path
