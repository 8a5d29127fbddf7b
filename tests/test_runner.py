"""The Ray runner on test-double plugins: phases, paper rules, faults, exactly-once results."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import pytest

from orchestrator.batch import create_batch
from orchestrator.runner import BatchRunner, RunConfig
from plugins import Registry
from tests.factories import assert_exactly_once, fake_specs

pytestmark = pytest.mark.usefixtures("ray_cluster")


def _run(store, specs, work_dir, workers=2, **cfg):
    batch = create_batch(store, Registry(), specs, {})
    counts = BatchRunner(store, batch, RunConfig(work_dir=work_dir, workers=workers, **cfg)).run()
    return batch, counts



def test_episodes_walk_every_phase(embedded_redis_url, store_factory, work_dir):
    store = store_factory(embedded_redis_url)
    batch, counts = _run(store, fake_specs(6), work_dir)
    assert counts == {"done": 6}
    results = assert_exactly_once(store, batch, 6)
    for r in results:
        assert list(r["phases"]) == ["exploring", "retrieving", "selecting", "navigating", "grasping", "placing"]
        assert all(p["outcome"] == "ok" and p["wall_s"] >= 0 for p in r["phases"].values())
        assert r["provenance"]["retriever"]["name"] == "phrase"
        assert r["provenance"]["retriever"]["version"] == "0.0-test"
        assert r["phases"]["grasping"]["output"]["detail"] == {"lifted": True, "height": 0.25, "path": [0.0, 0.0]}
        sel = r["phases"]["selecting"]["output"]
        assert sel["target_ok"] and sel["target_rank"] == 1


def test_wrong_selection_fails_at_selecting_and_receptacle_miss_fails_at_placing(
        embedded_redis_url, store_factory, work_dir):
    store = store_factory(embedded_redis_url)
    specs = fake_specs(2)
    # Phrases that match no entity: the phrase retriever ranks arbitrary images first.
    specs[0] = type(specs[0])(**{**specs[0].__dict__, "target_phrase": "nothing", "k": 1,
                                 "target": "obj9"})
    specs[1] = type(specs[1])(**{**specs[1].__dict__, "receptacle_phrase": "nothing", "k": 1,
                                 "receptacle": "rec9"})
    batch, counts = _run(store, specs, work_dir)
    assert counts == {"failed": 2}
    first, second = (store.result(batch, e) for e in ("e000", "e001"))
    assert first["failure"] == {"phase": "selecting", "reason": "no target image selected"}
    assert "grasping" not in first["phases"]
    assert second["failure"]["phase"] == "placing"
    assert second["phases"]["grasping"]["outcome"] == "ok"  # grasp is still attempted, as in the paper


def test_plugin_that_raises_fails_its_episode_and_the_batch_goes_on(embedded_redis_url, store_factory, work_dir):
    store = store_factory(embedded_redis_url)
    specs = fake_specs(2, retriever="raising") + fake_specs(3)[2:]
    specs[-1] = type(specs[-1])(**{**specs[-1].__dict__, "episode_id": "ok"})
    batch, counts = _run(store, specs, work_dir)
    assert counts == {"failed": 2, "done": 1}
    failure = store.result(batch, "e000")["failure"]
    assert failure["phase"] == "retrieving" and "exploded on purpose" in failure["reason"]


def test_malformed_plugin_output_fails_with_contract_error(embedded_redis_url, store_factory, work_dir):
    store = store_factory(embedded_redis_url)
    batch, counts = _run(store, fake_specs(1, retriever="malformed"), work_dir, workers=1)
    failure = store.result(batch, "e000")["failure"]
    assert counts == {"failed": 1}
    assert failure["phase"] == "retrieving" and "ContractError" in failure["reason"]


def test_skill_failure_is_recorded(embedded_redis_url, store_factory, work_dir):
    store = store_factory(embedded_redis_url)
    batch, _ = _run(store, fake_specs(1, grasper="fail"), work_dir, workers=1)
    assert store.result(batch, "e000")["failure"] == {"phase": "grasping", "reason": "object slipped"}


@pytest.mark.slow
def test_hanging_plugin_hits_phase_timeout_and_host_recovers(embedded_redis_url, store_factory, work_dir):
    store = store_factory(embedded_redis_url)
    specs = fake_specs(1, grasper="hang") + [
        type(s)(**{**s.__dict__, "episode_id": f"after{i}"}) for i, s in enumerate(fake_specs(2))]
    timeouts = {"exploring": 60, "retrieving": 60, "selecting": 60, "navigating": 60, "grasping": 2,
                "placing": 60}
    batch, counts = _run(store, specs, work_dir, workers=1, timeouts=timeouts)
    assert counts == {"failed": 1, "done": 2}
    assert store.result(batch, "e000")["failure"] == {"phase": "grasping", "reason": "timed out after 2 s"}


@pytest.mark.slow
def test_world_host_crash_resumes_from_last_durable_phase(embedded_redis_url, store_factory, work_dir):
    store = store_factory(embedded_redis_url)
    marker = Path(work_dir) / "crashed"
    batch, counts = _run(store, fake_specs(3, grasper=("crash-once", {"marker": str(marker)})), work_dir)
    assert marker.exists() and counts == {"done": 3}
    results = assert_exactly_once(store, batch, 3)
    crashed = [r for r in results if r["attempt"] > 1]
    assert len(crashed) == 1
    # The new attempt kept exploring/retrieving/selecting from the first attempt and reran the sim phases.
    record = store.record(batch, crashed[0]["episode_id"])
    assert record["phases"]["selecting"]["attempt"] == 1
    assert record["phases"]["navigating"]["attempt"] == crashed[0]["attempt"]


@pytest.mark.slow
def test_kill_9_world_host_mid_grasp_loses_and_duplicates_nothing(embedded_redis_url, store_factory, work_dir):
    store = store_factory(embedded_redis_url)
    pid_dir = Path(work_dir) / "pids"
    pid_dir.mkdir()
    specs = fake_specs(8, grasper=("fake", {"spin_s": 0.4, "pid_dir": str(pid_dir)}))
    batch = create_batch(store, Registry(), specs, {})
    killed: list[int] = []

    def killer() -> None:
        deadline = time.time() + 60
        while time.time() < deadline and len(killed) < 2:
            grasping = [e for e, p in store.phases(batch).items() if p == "grasping"]
            pids = [int(p.stem) for p in pid_dir.glob("*.pid")]
            if grasping and pids and pids[0] not in killed:
                os.kill(pids[0], signal.SIGKILL)
                killed.append(pids[0])
                (pid_dir / f"{pids[0]}.pid").unlink()
            time.sleep(0.05)

    thread = threading.Thread(target=killer)
    thread.start()
    counts = BatchRunner(store, batch, RunConfig(work_dir=work_dir, workers=2)).run()
    thread.join()
    assert len(killed) == 2
    assert counts == {"done": 8}
    results = assert_exactly_once(store, batch, 8)
    assert sum(r["attempt"] > 1 for r in results) >= 1


@pytest.mark.slow
def test_more_world_hosts_than_half_cpus_all_start(embedded_redis_url, store_factory, work_dir):
    """4 workers on the 2-CPU session cluster: at 0.5 CPU each plus the retrieval host's 0.25, the fourth
    world host would wait forever for a CPU; the runner lowers the share so that all of them start."""
    store = store_factory(embedded_redis_url)
    result: dict = {}
    thread = threading.Thread(target=lambda: result.update(
        counts=_run(store, fake_specs(8), work_dir, workers=4)[1]), daemon=True)
    thread.start()
    thread.join(timeout=90)
    assert result.get("counts") == {"done": 8}, "the batch did not finish: a world host never started"
