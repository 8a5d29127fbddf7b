"""Whole episodes on the real simulator through Ray: dataset world, exploration from the dataset, the shipped
`relaxformer` retriever (the default: no training step), oracle selection; then the fast pipeline (teleport
navigation, kinematic-attach grasp, surface placement, a recorded video) and the default one (planar
navigation, the perception grasper and placer). Both fail when the grasp or the placement fails."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from orchestrator.cli import app

pytestmark = [pytest.mark.slow, pytest.mark.usefixtures("ray_cluster")]


def test_dataset_episode_end_to_end(small_dataset, work_dir):
    dataset, _, _ = small_dataset
    result = CliRunner().invoke(app, [
        "run", "--dataset", str(dataset), "--split", "train", "--limit", "1", "--workers", "1",
        "--retriever", "relaxformer", "--k", "1000", "--navigator", "teleport", "--grasper", "kinematic-attach",
        "--record", "1", "--run-dir", work_dir, "--json",
        # a loaded 2-core machine can take minutes to featurize the gallery (Ray workers run niced)
        "--phase-timeout", "retrieving=1800"])
    assert result.exit_code == 0, result.output
    batch = json.loads(result.stdout.strip().splitlines()[-1])["batch_id"]
    report = json.loads(CliRunner().invoke(app, ["report", batch, "--run-dir", work_dir, "--json"]).stdout)
    assert report["finished"] == 1 and report["target_in_topk"] == 1.0, report["failures"]
    assert report["grasp_success"] == 1.0 and report["place_success"] == 1.0, report["failures"]
    assert report["success_rate"] == 1.0, report["failures"]
    from orchestrator.session import open_store

    with open_store(Path(work_dir), None) as store:
        (res,) = store.results(batch)
    assert set(res["phases"]) >= {"exploring", "retrieving", "selecting", "navigating", "grasping"}
    assert res["phases"]["exploring"]["output"]["images"] > 50  # the dataset's stored exploration
    assert res["phases"]["navigating"]["output"]["detail"]["navigator"] == "teleport"
    video = Path(res["recording"])
    assert video.suffix == ".mp4" and video.stat().st_size > 2000


PLAIN = ("can", "cup", "toy block", "box", "candle", "mug", "sponge", "apple")  # shapes without a trick


def test_default_pipeline_carries_the_target(small_dataset, work_dir, tmp_path):
    """The default plugins end to end on one episode (a plainly shaped target): the skills see only the
    selected images and the head camera; success is scored from ground truth afterwards."""
    from orchestrator.batch import DEFAULT_PLUGINS, read_dataset_episodes
    from worlds.spec import WorldSpec

    assert (DEFAULT_PLUGINS["navigator"], DEFAULT_PLUGINS["grasper"], DEFAULT_PLUGINS["placer"]) == (
        "planar", "perception", "perception")
    dataset, _, _ = small_dataset
    data = read_dataset_episodes(dataset, "train", None, 0.097)
    specs = {}

    def category(ep):
        if ep["world_id"] not in specs:
            path = dataset / "worlds" / ep["world_id"] / "world.json"
            specs[ep["world_id"]] = WorldSpec.from_json(path.read_text())
        return specs[ep["world_id"]].object(ep["target"]).category

    episode = next(ep for ep in data["episodes"] if category(ep) in PLAIN)
    spec_file = tmp_path / "one.json"
    spec_file.write_text(json.dumps({"episodes": [episode]}))
    result = CliRunner().invoke(app, [
        "run", str(spec_file), "--config", f"world.dataset={dataset}", "--config", f"explorer.dataset={dataset}",
        "--k", "1000", "--run-dir", work_dir, "--json", "--phase-timeout", "retrieving=1800"])
    assert result.exit_code == 0, result.output
    batch = json.loads(result.stdout.strip().splitlines()[-1])["batch_id"]
    report = json.loads(CliRunner().invoke(app, ["report", batch, "--run-dir", work_dir, "--json"]).stdout)
    assert report["grasp_success"] == 1.0, (episode, report["failures"])
    assert report["place_success"] == 1.0 and report["success_rate"] == 1.0, (episode, report["failures"])
