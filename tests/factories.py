"""Helpers for orchestrator tests: the exactly-once check of a batch's results, and small hand-made datasets.
(Episode specs on the fake plugins are orchestrator/fakes.py's `fake_specs`.)"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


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
