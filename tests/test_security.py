"""Security checks: JSON only in Redis, no unsafe deserialisation in the code, loopback by default.

"JSON only" means: every value is JSON, except scalars by design (phase names, attempt numbers,
counters, episode ids in a batch's id list, the UI token), each checked for its own plain shape."""

from __future__ import annotations

import inspect
import json
import re
from pathlib import Path

import pytest

from orchestrator.asks import Asks
from orchestrator.batch import create_batch
from orchestrator.runner import BatchRunner, RunConfig
from plugins import Registry
from tests.factories import fake_specs

ROOT = Path(__file__).resolve().parents[1]
NUMERIC_FIELDS = {"phase", "attempt", "state", "channel", "posted", "answered"}  # plain scalars by design


def _values(store, key):
    kind = store.r.type(key)
    if kind == "string":
        return [store.r.get(key)]
    if kind == "hash":
        return [v for f, v in store.r.hgetall(key).items() if f not in NUMERIC_FIELDS]
    if kind == "list":
        return store.r.lrange(key, 0, -1)
    if kind == "zset":
        return []  # members are ids, scores are numbers
    if kind == "stream":
        return [f["event"] for _, f in store.r.xrange(key)]
    raise AssertionError(f"unexpected Redis type {kind} at {key}")


@pytest.mark.usefixtures("ray_cluster")
def test_every_key_of_a_finished_batch_holds_json(embedded_redis_url, store_factory, work_dir):
    store = store_factory(embedded_redis_url)
    specs = fake_specs(3)
    batch = create_batch(store, Registry(), specs, {})
    BatchRunner(store, batch, RunConfig(work_dir=work_dir, workers=2)).run()
    asks = Asks(store)  # an ask and its token, as the person selectors leave them
    asks.post("web", {"batch_id": batch, "episode_id": "e000", "instruction": "x", "k": 1,
                      "rankings": {"target": {"mode": "target", "items": []},
                                   "receptacle": {"mode": "receptacle", "items": []}}, "images": {}})
    keys = store.keys()
    assert len(keys) >= 8
    for key in keys:
        for value in _values(store, key):
            if key.endswith((":counts", ":schema", ":wake")):
                int(value)
            elif key.endswith(":token"):
                assert re.fullmatch(r"[A-Za-z0-9_-]{24,}", value)
            elif key.endswith(":episodes"):  # the batch's episode ids, in order
                assert re.fullmatch(r"[A-Za-z0-9_.:-]+", value)
            else:
                json.loads(value)  # raises on anything that is not JSON (a pickle, say)


def _python_sources():
    for folder in ("orchestrator", "plugins", "retrieval", "skills", "worlds"):
        yield from (ROOT / folder).rglob("*.py")


def test_no_pickle_and_safe_checkpoint_loading():
    for path in _python_sources():
        text = path.read_text()
        assert not re.search(r"^\s*(import pickle|from pickle|import cloudpickle)", text, re.M), path
        assert "pickle.load" not in text, path
        for call in re.findall(r"torch\.load\([^)]*\)", text):
            assert "weights_only=True" in call, f"{path}: {call}"


def test_servers_bind_loopback_by_default():
    from orchestrator import cli

    assert inspect.signature(cli.serve).parameters["host"].default == "127.0.0.1"
    from orchestrator.embedded_redis import EmbeddedRedis

    assert "127.0.0.1" in inspect.getsource(EmbeddedRedis.start)
