"""A real two-node Ray cluster on loopback (orchestrator/nodes.py): what it listens on, a batch placed over
both nodes by simulator slots, and the worker node's raylet killed with SIGKILL mid-batch."""

from __future__ import annotations

import ipaddress
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from orchestrator.fakes import fake_specs
from orchestrator.nodes import LoopbackCluster
from orchestrator.report import summarize
from tests.factories import assert_exactly_once

ROOT = Path(__file__).resolve().parents[1]
# GCS declares a node dead after health_check_failure_threshold missed checks (≈ 15 s by default): faster here.
FAST_DEATH = {"RAY_health_check_initial_delay_ms": "1000", "RAY_health_check_period_ms": "500",
              "RAY_health_check_timeout_ms": "500", "RAY_health_check_failure_threshold": "3"}


@pytest.fixture
def two_nodes():
    cluster = LoopbackCluster(nodes=2, sim_slots=2, cpus=2, env=FAST_DEATH)
    try:
        cluster.start()
        yield cluster
    finally:
        cluster.stop()
    assert not os.path.exists(cluster.root)
    assert not [p for p in cluster.processes() if p.is_running()]


def _is_loopback(ip: str) -> bool:
    address = ipaddress.ip_address(ip)
    return (getattr(address, "ipv4_mapped", None) or address).is_loopback


def _bound(processes) -> dict[str, list[str]]:
    bound: dict[str, list[str]] = {}
    for proc in processes:
        try:
            for conn in proc.net_connections(kind="inet"):
                if conn.status in (psutil.CONN_LISTEN, psutil.CONN_NONE):
                    bound.setdefault(f"{proc.name()}[{proc.pid}]", []).append(conn.laddr.ip)
        except psutil.Error:
            continue
    return bound


def _spec_file(path: Path, n: int) -> Path:
    specs = fake_specs(n, grasper=("fake", {"sleep_s": 1.5}))
    plugins = {role: c.to_dict() for role, c in specs[0].plugins.items()}
    episodes = [{"id": s.episode_id, "world_id": s.world_id, "instruction": s.instruction, "target": s.target,
                 "receptacle": s.receptacle, "target_phrase": s.target_phrase,
                 "receptacle_phrase": s.receptacle_phrase} for s in specs]
    path.write_text(json.dumps({"schema": 1, "k": 5, "plugins": plugins, "episodes": episodes}))
    return path


def _cli(args: list[str], env: dict[str, str], **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "orchestrator.cli", *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _node_of(record: dict) -> str | None:
    entry = record["phases"].get(record["phase"]) or {}
    return entry.get("node")


@pytest.mark.slow
def test_batch_over_two_nodes_survives_the_worker_nodes_raylet_killed(two_nodes, embedded_redis_url,
                                                                      store_factory, work_dir):
    head, worker = (node.node_id() for node in two_nodes.nodes)
    bound = _bound(two_nodes.processes())
    assert bound and all(_is_loopback(ip) for ips in bound.values() for ip in ips), bound

    n = 16
    store = store_factory(embedded_redis_url)
    env = {**os.environ, **two_nodes.client_env(), "FETCHCARRY_STORE_PREFIX": store.base}
    driver = _cli(["run", str(_spec_file(Path(work_dir) / "spec.json", n)), "--workers", "3",
                   "--ray-address", two_nodes.address, "--redis-url", embedded_redis_url, "--run-dir", work_dir,
                   "--json", "--phase-timeout", "grasping=60"], env)
    try:
        deadline = time.monotonic() + 90
        batch = None
        while batch is None and time.monotonic() < deadline and driver.poll() is None:
            batch = next(iter(store.batch_ids()), None)
            time.sleep(0.1)
        assert batch, driver.stderr.read() if driver.poll() is not None else "no batch"
        in_flight: set[str] = set()
        before: dict[str, dict] = {}
        while time.monotonic() < deadline and driver.poll() is None:
            before = {r["episode_id"]: r for r in store.results(batch)}
            ran_on = {r["node"]["id"] for r in before.values()}
            # Grasping takes 1.5 s here; one that began less than 0.3 s ago is mostly still going when the
            # worker processes end, ≈ 0.4 s after their raylet: the kill then interrupts an episode mid-phase.
            records = {e: store.record(batch, e) for e, p in store.phases(batch).items() if p == "grasping"}
            in_flight = {e for e, rec in records.items() if _node_of(rec) == worker
                         and time.time() - rec["phases"]["grasping"]["started"] < 0.3}
            if {head, worker} <= ran_on and in_flight:
                break
            time.sleep(0.05)
        assert driver.poll() is None and in_flight, "the batch ended before both nodes had run episodes"
        two_nodes.kill_raylet(1)
        killed_at = time.monotonic()
        out, err = driver.communicate(timeout=150)
    finally:
        if driver.poll() is None:
            driver.kill()
            driver.wait()
    assert driver.returncode == 0, err[-3000:]
    failed = {r["episode_id"]: (store.record(batch, r["episode_id"]).get("failure"),
                                {p: (e.get("node"), e.get("reason")) for p, e in r["phases"].items()})
              for r in store.results(batch) if r["outcome"] != "done"}
    failed["nodes"] = {"head": head, "worker": worker}
    assert json.loads(out.strip().splitlines()[-1])["counts"] == {"done": n}, (failed, err[-3000:])
    results = {r["episode_id"]: r for r in assert_exactly_once(store, batch, n)}  # 0 lost, 0 duplicated
    print(f"batch finished {time.monotonic() - killed_at:.1f} s after the kill; grasping on the worker node: "
          f"{sorted(in_flight)}; {[line for line in err.splitlines() if 'retired' in line]}")
    assert {r["node"]["id"] for r in before.values()} == {head, worker}
    # Interrupted on the worker node: finished on the head, resumed, not rerun. Which ones were is read from
    # the results, not from `in_flight`: a worker process can outlive its raylet long enough (1.2 s and more
    # on a loaded machine) to finish the grasp it was in.
    interrupted = {e: r for e, r in results.items() if r["attempt"] >= 2}
    assert interrupted, results
    for result in interrupted.values():
        assert result["node"]["id"] == head and result["phases"]["grasping"]["node"] == head, result
    assert any(r["phases"]["selecting"]["node"] == worker for r in interrupted.values()), interrupted
    for episode_id, result in before.items():
        assert results[episode_id] == result  # a result, once written, never changed

    report = _cli(["report", batch, "--json", "--redis-url", embedded_redis_url, "--run-dir", work_dir], env)
    out, err = report.communicate(timeout=60)
    assert report.returncode == 0, err
    summary = json.loads(out)
    assert set(summary["nodes"]) == {head, worker}
    assert summary["nodes"][head]["name"] == "head" and summary["nodes"][head]["ip"] == "127.0.0.1"
    assert sum(v["episodes"] for v in summary["nodes"].values()) == n
    assert summary["episode_nodes"] == {e: r["node"]["id"] for e, r in results.items()}


# The dataset builders' fan-out, in a driver of its own (this test session's shared cluster would be reused,
# not joined). The builder stands in for `build_world` (which needs the simulator): it says where it ran.
BUILD_DRIVER = """
import json, sys, time
import ray
from orchestrator.dataset_build import ray_runner

class WhereBuilder:
    def __init__(self, render_threads=0):
        pass

    def build(self, seed, world_id, out_dir, config):
        time.sleep(0.3)
        return {"world_id": world_id, "node": ray.get_runtime_context().get_node_id()}

jobs = [(i, f"w{i:06d}", "/nonexistent", {}) for i in range(8)]
print(json.dumps(list(ray_runner(4, sys.argv[1], actor_class=WhereBuilder)(jobs))))
"""


@pytest.mark.slow
def test_dataset_builders_spread_over_the_nodes_by_simulator_slots(two_nodes):
    head, worker = (node.node_id() for node in two_nodes.nodes)
    out = subprocess.run([sys.executable, "-c", BUILD_DRIVER, two_nodes.address], capture_output=True, text=True,
                         timeout=120, cwd=ROOT, env={**os.environ, **two_nodes.client_env()})
    assert out.returncode == 0, out.stderr[-3000:]
    summaries = json.loads(out.stdout.strip().splitlines()[-1])
    assert sorted(s["world_id"] for s in summaries) == [f"w{i:06d}" for i in range(8)]
    assert {s["node"] for s in summaries} == {head, worker}
    # four builders on 2 + 2 slots: more would be an error, not builders that wait forever
    too_many = subprocess.run([sys.executable, "-c", BUILD_DRIVER.replace("ray_runner(4", "ray_runner(5"),
                               two_nodes.address], capture_output=True, text=True, timeout=120, cwd=ROOT,
                              env={**os.environ, **two_nodes.client_env()})
    assert too_many.returncode != 0 and "5 simulator workers need 5 slots" in too_many.stderr


def test_report_counts_episodes_by_node():
    results = [{"episode_id": f"e{i}", "outcome": "done" if i else "failed", "phases": {},
                "node": {"id": "n1" if i < 2 else "n2", "ip": "127.0.0.1", "name": ""}} for i in range(3)]
    summary = summarize(results + [{"episode_id": "old", "outcome": "done", "phases": {}}], 4)
    assert summary["nodes"] == {"n1": {"ip": "127.0.0.1", "name": "", "episodes": 2, "done": 1},
                                "n2": {"ip": "127.0.0.1", "name": "", "episodes": 1, "done": 1},
                                "": {"ip": "", "name": "", "episodes": 1, "done": 1}}
    assert summary["episode_nodes"] == {"e0": "n1", "e1": "n1", "e2": "n2", "old": ""}
