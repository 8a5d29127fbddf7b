"""Whole episodes on the real simulator through Ray: dataset world, exploration from the dataset, the shipped
`relaxformer` retriever (the default: no training step), oracle selection; then the fast pipeline (teleport
navigation, kinematic-attach grasp, surface placement, a recorded video) and the default one (planar
navigation, the perception grasper and placer, top-10 lists). Both fail when the grasp or the placement fails."""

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
EPISODES = 4  # of four different categories, so that at least three are not the easiest


def test_default_pipeline_carries_the_targets(small_dataset, work_dir, tmp_path):
    """The default plugins end to end, the retriever not bypassed: top-10 lists from the shipped model, the
    oracle user picks in them, the skills see only the selected images and the head camera; success is scored
    from ground truth afterwards. Of four targets at least three are in the top-10 (the shipped model's
    top-10 recall is about 0.8), and all but at most one of the episodes whose target was selected carry it
    onto the receptacle: a grasp or placement that fails everywhere goes red, one miss is the skills' spread
    (grasp about 0.98, place about 0.8 per attempt in the paper protocol), not a defect."""
    from orchestrator.batch import DEFAULT_PLUGINS, read_dataset_episodes
    from worlds.spec import WorldSpec

    assert (DEFAULT_PLUGINS["retriever"], DEFAULT_PLUGINS["navigator"], DEFAULT_PLUGINS["grasper"],
            DEFAULT_PLUGINS["placer"]) == ("relaxformer", "planar", "perception", "perception")
    dataset, _, _ = small_dataset
    data = read_dataset_episodes(dataset, "train", None, 0.097)
    specs = {}

    def category(ep):
        if ep["world_id"] not in specs:
            path = dataset / "worlds" / ep["world_id"] / "world.json"
            specs[ep["world_id"]] = WorldSpec.from_json(path.read_text())
        return specs[ep["world_id"]].object(ep["target"]).category

    episodes, seen = [], set()
    for ep in data["episodes"]:
        if category(ep) in PLAIN and category(ep) not in seen and len(episodes) < EPISODES:
            episodes.append(ep)
            seen.add(category(ep))
    assert len(episodes) == EPISODES, seen
    spec_file = tmp_path / "four.json"
    spec_file.write_text(json.dumps({"episodes": episodes}))
    result = CliRunner().invoke(app, [
        "run", str(spec_file), "--config", f"world.dataset={dataset}", "--config", f"explorer.dataset={dataset}",
        "--k", "10", "--run-dir", work_dir, "--json", "--phase-timeout", "retrieving=1800"])
    assert result.exit_code == 0, result.output
    batch = json.loads(result.stdout.strip().splitlines()[-1])["batch_id"]
    report = json.loads(CliRunner().invoke(app, ["report", batch, "--run-dir", work_dir, "--json"]).stdout)
    assert report["finished"] == EPISODES, report
    found = round(report["target_selected_ok"] * EPISODES)
    assert found >= EPISODES - 1, (seen, report["failures"])
    assert report["grasp_attempts"] == found, (seen, report["failures"])
    assert report["grasp_success"] >= (found - 1) / found, (seen, report["failures"])
    assert report["done"] >= found - 1, (seen, report["failures"])
