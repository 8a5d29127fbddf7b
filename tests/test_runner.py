"""The Ray runner on test-double plugins: phases, paper rules, faults, exactly-once results."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from orchestrator.batch import create_batch
from orchestrator.fakes import fake_specs
from orchestrator.report import summarize
from orchestrator.runner import BatchRunner, RunConfig
from plugins import Registry
from tests.factories import assert_exactly_once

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
        detail = r["phases"]["grasping"]["output"]["detail"]
        assert detail.pop("outcome")["held"] == r["world_outcome"]["moved"][0]["object"]  # the world's account
        assert detail == {"lifted": True, "height": 0.25, "path": [0.0, 0.0]}
        sel = r["phases"]["selecting"]["output"]
        assert sel["target_ok"] and sel["target_rank"] == 1


def test_no_target_image_ends_at_selecting_and_no_receptacle_image_at_placing(
        embedded_redis_url, store_factory, work_dir):
    """The oracle finds no image of an entity in the top-K: it chooses none ("none of these"), which ends the
    episode before the grasp (target) or before the placement (receptacle)."""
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


def test_a_wrong_image_chosen_is_grasped_or_placed_on_and_scored_by_the_world(
        embedded_redis_url, store_factory, work_dir):
    """Ground truth does not stop an episode: a selector's wrong target image leads to a grasp of what it
    shows, which the world scores "wrong object" and the robot carries on to the receptacle; a wrong
    receptacle image to a placement there, scored "wrong receptacle". Neither is an attempt of the paper's
    grasp / place columns."""
    store = store_factory(embedded_redis_url)
    first, second = fake_specs(2, selector="top1")  # e000: obj0 to rec0, e001: obj1 to rec1
    specs = [dataclasses.replace(first, target_phrase="obj1"),  # top1 takes an image of obj1, not of obj0
             dataclasses.replace(second, receptacle_phrase="rec2")]
    batch, counts = _run(store, specs, work_dir)
    assert counts == {"failed": 2}
    wrong_target, wrong_receptacle = (store.result(batch, e) for e in ("e000", "e001"))
    selected = wrong_target["phases"]["selecting"]
    assert selected["outcome"] == "ok" and selected["output"]["target_ok"] is False
    grasped = wrong_target["phases"]["grasping"]  # the robot believes it holds what it was shown: it goes on
    assert grasped["outcome"] == "ok" and grasped["output"]["detail"]["verdict"] == "wrong object"
    assert grasped["output"]["detail"]["scored"] == {"taken": ["obj1"]}
    assert wrong_target["failure"] == {"phase": "placing", "reason": "wrong object"}  # the look-alike, carried
    assert wrong_receptacle["phases"]["selecting"]["output"]["receptacle_ok"] is False
    assert wrong_receptacle["phases"]["grasping"]["outcome"] == "ok"
    assert wrong_receptacle["failure"] == {"phase": "placing", "reason": "wrong receptacle"}
    assert wrong_receptacle["world_outcome"]["summary"] == "obj1 carried onto rec2"
    summary = summarize(store.results(batch), 2)
    assert (summary["grasp_attempts"], summary["grasp_success"]) == (1, 1.0)  # e001's: its target was right
    assert (summary["place_attempts"], summary["place_success"]) == (0, None)
    assert summary["grasps_after_wrong_target"] == summary["places_after_wrong_receptacle"] == 1
    assert summary["success_rate"] == 0.0 and summary["target_selected_ok"] == 0.5


def test_selectors_that_read_no_ground_truth_get_no_ids_or_visibility(embedded_redis_url, store_factory, work_dir):
    """Only a selector whose entry declares `ground_truth` (oracle, the `slow` double) is sent the episode's
    ids and the images' visibility; the `recording` double (like top1, web, terminal) gets neither."""
    store = store_factory(embedded_redis_url)
    out = Path(work_dir) / "request.json"
    batch, counts = _run(store, fake_specs(1, selector=("recording", {"out": str(out)})), work_dir, workers=1)
    assert counts == {"done": 1}, store.result(batch, "e000")["failure"]
    request = json.loads(out.read_text())
    assert request["target_id"] is None and request["receptacle_id"] is None
    assert request["images"] and all(im["visible"] == {} and im["bbox"] == {} for im in request["images"].values())
    # the runner still scores the choice afterwards from the ground truth it kept
    assert store.result(batch, "e000")["phases"]["selecting"]["output"]["target_ok"] is True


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


def test_top1_with_a_score_floor_ends_an_episode_at_selection_with_its_reason(
        embedded_redis_url, store_factory, work_dir):
    """`top1`'s `min_score`: a best target score under it chooses nothing, and the episode ends at selection
    saying why (no grasp of whatever ranked first); without it the same episode goes on."""
    store = store_factory(embedded_redis_url)
    floor, = fake_specs(1, selector=("top1", {"min_score": 1e9}))
    batch, counts = _run(store, [floor], work_dir)
    assert counts == {"failed": 1}
    result = store.result(batch, "e000")
    assert result["failure"]["phase"] == "selecting"
    assert "under min_score 1e+09" in result["failure"]["reason"], result["failure"]
    assert "grasping" not in result["phases"]
    unset, = fake_specs(1, selector="top1")
    batch, counts = _run(store, [unset], work_dir)
    assert "grasping" in store.result(batch, "e000")["phases"]


@pytest.mark.parametrize("config", [{"min_score": "high"}, {"min_score": True}, {"floor": 1}])
def test_top1_refuses_a_bad_config(config):
    from orchestrator.selectors.top1 import Top1Selector
    from plugins import PluginError

    with pytest.raises(PluginError, match="selector top1"):
        Top1Selector(config)
