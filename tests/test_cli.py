"""The CLI through typer's CliRunner: batch run/status/report/resume, plugins list, user errors."""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
from typer.testing import CliRunner

from orchestrator.cli import app
from orchestrator.fakes import fake_specs, write_spec_file

runner = CliRunner()


def _spec_file(path: Path, n: int = 4, **plugins) -> Path:
    return write_spec_file(path, fake_specs(n, **plugins))


def _invoke(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


@pytest.mark.usefixtures("ray_cluster")
def test_run_status_report_on_embedded_redis(tmp_path, work_dir):
    spec = _spec_file(tmp_path / "batch.json")
    result = _invoke("run", str(spec), "--workers", "2", "--run-dir", work_dir, "--json")
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout.strip().splitlines()[-1])
    assert out["counts"] == {"done": 4}
    batch = out["batch_id"]

    status = json.loads(_invoke("status", batch, "--run-dir", work_dir, "--json").stdout)
    assert status["phases"] == {"done": 4}

    report = json.loads(_invoke("report", batch, "--run-dir", work_dir, "--json").stdout)
    assert report["success_rate"] == 1.0 and report["grasp_success"] == 1.0 and report["episodes"] == 4
    assert report["provenance"]["selector"]["name"] == "oracle"
    assert Path(report["chart"]).stat().st_size > 5000  # the PNG bar chart
    table = _invoke("report", batch, "--run-dir", work_dir)
    assert "overall success (of episodes)" in table.stdout and "100.0%" in table.stdout

    again = _invoke("resume", batch, "--run-dir", work_dir, "--json")  # nothing left to do
    assert json.loads(again.stdout.strip().splitlines()[-1])["counts"] == {"done": 4}
    assert not (Path(work_dir) / "redis" / "server.json").exists()  # embedded server stopped


FAKE_FLAGS = ("--world", "fake", "--explorer", "fake", "--mapper", "fake", "--retriever", "phrase",
              "--navigator", "fake", "--grasper", "fake", "--placer", "fake")


@pytest.mark.usefixtures("ray_cluster")
def test_an_instruction_alone_runs_end_to_end_and_the_report_says_what_moved(work_dir):
    """No target or receptacle ids: the episode runs as any other (the retriever extracts its phrases from the
    instruction), nothing scores it, and the report tells from the world what the robot carried where."""
    result = _invoke("run", "--world-id", "w0", "--instruction", "put obj1 on rec2", *FAKE_FLAGS,
                     "--selector", "top1", "--run-dir", work_dir, "--json")
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout.strip().splitlines()[-1])
    assert out["counts"] == {"done": 1}
    report = json.loads(_invoke("report", out["batch_id"], "--run-dir", work_dir, "--json").stdout)
    assert report["unscored"] == 1 and report["scored_episodes"] == 0 and report["success_rate"] is None
    assert report["outcomes"] == {"e0000": "obj1 carried onto rec2"}
    assert report["target_in_topk"] is None and report["grasp_attempts"] == 0
    table = _invoke("report", out["batch_id"], "--run-dir", work_dir).stdout
    assert "unscored e0000: obj1 carried onto rec2" in table
    (res,) = _results_offline(work_dir, out["batch_id"])
    assert res["scored"] is False and res["success"] is None and res["outcome"] == "done"
    assert res["world_outcome"]["moved"] == [{"object": "obj1", "from": "", "onto": "rec2"}]


def test_plugins_list_shows_builtins_and_test_plugins():
    result = _invoke("plugins", "list", "--json")
    entries = json.loads(result.stdout)
    found = {(e["role"], e["name"]): e for e in entries}
    assert found[("selector", "oracle")]["source"] == "fetchcarry (entry point selectors)"
    assert found[("grasper", "hang")]["source"] == "module tests.doubles"
    assert found[("grasper", "hang")]["version"] == "0.0-test"
    assert "oracle" in found[("segmenter", "oracle-masks")]["description"] and ("segmenter", "rgbd") in found


@pytest.mark.parametrize("args, message", [
    (["--selector", "nosuch"], "unknown selector 'nosuch'; available: hang, oracle, recording, slow, terminal, top1, "
                               "web"),
    (["--workers", "0"], "--workers must be a positive integer, got 0"),
    (["--k", "-1"], "--k must be a positive integer, got -1"),
    (["--phase-timeout", "flying=3"], "--phase-timeout: unknown phase 'flying'"),
    (["--redis-url", "redis://127.0.0.1:1/0"], "cannot reach Redis at redis://127.0.0.1:1/0"),
    (["--redis-url", "redis://:hunter2@127.0.0.1:1/0"], "cannot reach Redis at redis://:***@127.0.0.1:1/0"),
])
def test_user_mistakes_are_one_line_errors(tmp_path, work_dir, args, message):
    spec = _spec_file(tmp_path / "batch.json", 1)
    result = runner.invoke(app, ["run", str(spec), "--run-dir", work_dir, *args])
    assert result.exit_code == 2
    assert message in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.output
    assert "hunter2" not in result.output


@pytest.mark.parametrize("content, message", [
    (None, "does not exist"),
    ("{not json", "is not valid JSON"),
    ('{"episodes": []}', "the batch has no episodes"),
    ('{"episodes": [{"world_id": "w0"}]}', "episodes[0] lacks 'instruction'"),
    ('{"episodes": [{"world_id": "w0", "instruction": "   ", "target": "a", "receptacle": "b"}]}',
     "instruction is empty"),
    ('{"schema": 7, "episodes": []}', "has schema 7"),
])
def test_bad_spec_files(tmp_path, work_dir, content, message):
    path = tmp_path / "spec.json"
    if content is not None:
        path.write_text(content)
    result = runner.invoke(app, ["run", str(path), "--run-dir", work_dir])
    assert result.exit_code == 2 and message in result.stderr and "Traceback" not in result.output


def test_unknown_batch(work_dir):
    result = runner.invoke(app, ["report", "nope", "--run-dir", work_dir])
    assert result.exit_code == 2 and "unknown batch 'nope'" in result.stderr


@pytest.mark.slow
def test_kill_driver_then_resume_reruns_nothing_finished(tmp_path, work_dir):
    """kill -9 the CLI mid-batch (its Ray cluster dies with it), then `resume` finishes the batch from the
    embedded store it left behind; episodes finished before the kill keep their single result."""
    spec = _spec_file(tmp_path / "batch.json", 8, grasper=("fake", {"spin_s": 0.5}))
    env = {**os.environ}
    cmd = [sys.executable, "-m", "orchestrator.cli", "run", str(spec), "--run-dir", work_dir, "--workers", "1"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    info = Path(work_dir) / "redis" / "server.json"
    from orchestrator.store import Store

    deadline = time.time() + 120
    store = None
    while time.time() < deadline:
        if store is None and info.exists():
            store = Store.connect(json.loads(info.read_text())["url"])
        if store and store.batch_ids() and store.counts(store.batch_ids()[0]).get("done", 0) >= 2:
            break
        time.sleep(0.2)
    assert store is not None, proc.communicate(timeout=5)
    children = psutil.Process(proc.pid).children(recursive=True)  # its Ray cluster and Redis server
    # A killed driver cannot remove its Ray temp dir (a clean exit does): the test removes what it caused.
    ray_dirs = {d for c in children for arg in c.cmdline() for d in re.findall(r"/tmp/fcray[^/\s'\"]+", arg)}
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    batch = store.batch_ids()[0]
    before = {r["episode_id"]: r for r in store.results(batch)}
    assert 2 <= len(before) < 8

    result = runner.invoke(app, ["resume", batch, "--run-dir", work_dir, "--json"])
    assert result.exit_code == 0, result.output
    counts = json.loads(result.stdout.strip().splitlines()[-1])["counts"]
    assert counts == {"done": 8}
    after = {r["episode_id"]: r for r in _results_offline(work_dir, batch)}
    assert len(after) == 8
    for episode_id, result_before in before.items():
        assert after[episode_id] == result_before  # not rerun
    # Ray agents of the killed driver outlive it; stop them by PID (resume stopped the Redis it adopted).
    for child in children:
        with contextlib.suppress(psutil.NoSuchProcess):
            child.kill()
    psutil.wait_procs(children, timeout=10)
    assert len(ray_dirs) == 1, ray_dirs
    for folder in ray_dirs:
        shutil.rmtree(folder, ignore_errors=True)


def _results_offline(work_dir: str, batch: str):
    from orchestrator.session import open_store

    with open_store(Path(work_dir), None) as store:
        return store.results(batch)
