"""A whole episode on the real simulator through Ray: dataset world, exploration from the dataset, the shipped
`relaxformer` retriever (the default: no training step), oracle selection, teleport navigation,
kinematic-attach grasp, surface placement, a recorded video."""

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
    from orchestrator.session import open_store

    with open_store(Path(work_dir), None) as store:
        (res,) = store.results(batch)
    assert set(res["phases"]) >= {"exploring", "retrieving", "selecting", "navigating", "grasping"}
    assert res["phases"]["exploring"]["output"]["images"] > 50  # the dataset's stored exploration
    assert res["phases"]["navigating"]["output"]["detail"]["navigator"] == "teleport"
    video = Path(res["recording"])
    assert video.suffix == ".mp4" and video.stat().st_size > 2000
