"""The benchmarks stay runnable: every bench module imports and takes the `smoke` size, a figure that could not
be measured prints as missing, one broken module never hides the others, every figure has a goal rule, and
`python -m bench --smoke` exits 0 with the table and the JSON (issue #42)."""

from __future__ import annotations

import importlib
import inspect
import json
import os
import subprocess
import sys
import types
from pathlib import Path

import pytest

from bench import __main__ as harness
from bench.figures import FAILED, Figure, markdown, save
from bench.goals import goal_for

ROOT = Path(__file__).resolve().parents[1]


def test_every_bench_module_imports_and_takes_the_smoke_size():
    benchmarks = []
    for name in harness.modules():
        module = importlib.import_module(f"bench.{name}")
        if hasattr(module, "run"):
            assert "smoke" in inspect.signature(module.run).parameters, f"bench.{name}.run has no smoke size"
            benchmarks.append(name)
    assert {"ranking", "success", "episodes", "orchestration"} <= set(benchmarks)


def test_a_missing_figure_prints_and_saves(tmp_path):
    figures = [Figure("ranking", "latency incl. text, 100 images", 12.5, "ms", "a"),
               Figure("ranking", "latency incl. text, 10000 images", None, "ms", "b", missing="no MiniLM here"),
               Figure("success", "overall success", float("nan"), "ratio", "no episode ran"),
               Figure("success", "grasp success (of attempts)", "n/a", "ratio", "c")]
    table = markdown(figures)
    assert "| 12.5 ms | ≤ 20 ms | met |" in table
    assert "missing" in table and "no MiniLM here" in table and "nothing to measure it on" in table
    save(figures, tmp_path / "bench.json")
    saved = json.loads((tmp_path / "bench.json").read_text())["figures"]
    assert [f["value"] for f in saved] == [12.5, None, None, None]
    assert saved[0]["goal"] == 20 and saved[0]["better"] == "lower" and saved[0]["met"] is True
    assert Figure("ranking", "latency incl. text, 100 images", 25.0, "ms", "").met() is False


def test_one_broken_module_keeps_the_others(tmp_path, monkeypatch, capsys):
    good = types.SimpleNamespace(run=lambda quick=False, smoke=False: [Figure("ranking", "x", 1.0, "ms", "")])

    def broken(quick=False, smoke=False):
        raise IndexError("list index out of range")

    modules = {"bench.aaa": types.SimpleNamespace(run=broken), "bench.zzz": good}
    monkeypatch.setattr(harness, "modules", lambda: ["aaa", "zzz"])
    monkeypatch.setattr(harness.importlib, "import_module", lambda name: modules[name])
    out = tmp_path / "bench.json"
    assert harness.main(["--smoke", "--out", str(out)]) == 1
    table = capsys.readouterr().out
    assert FAILED in table and "IndexError: list index out of range" in table and "| zzz |" not in table
    assert f"| aaa | {FAILED} | missing | — | missing |" in table
    saved = json.loads(out.read_text())
    assert saved["failed"] == ["aaa"] and [f["bench"] for f in saved["figures"]] == ["aaa", "ranking"]


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_every_benchmark_runs_at_its_smoke_size(tmp_path):
    """All benchmarks at their tiniest sizes through `python -m bench --smoke`, in their own processes (each
    starts its own Ray cluster): exit 0, no failed module, every figure with a value or a reason, and a goal
    rule for every figure (bench/goals.py)."""
    out = tmp_path / "bench.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-m", "bench", "--smoke", "--out", str(out)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=880)
    assert proc.returncode == 0, proc.stderr[-4000:]
    saved = json.loads(out.read_text())
    assert saved["failed"] == [] and saved["size"] == "smoke"
    assert {f["bench"] for f in saved["figures"]} >= {"ranking", "success", "episodes", "orchestration"}
    for f in saved["figures"]:
        assert f["value"] is not None or f["missing"], f
        assert goal_for(f["bench"], f["name"]) is not None, f"no goal rule for {f['bench']}: {f['name']}"
    assert "| goal | met |" in proc.stdout
