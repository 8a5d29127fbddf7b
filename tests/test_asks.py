"""Asks: the Redis handshake between a waiting person-selector and a UI."""

from __future__ import annotations

import threading
import time

import pytest

from orchestrator.asks import AskError, Asks


def _request(episode="e0"):
    return {"batch_id": "b1", "episode_id": episode, "instruction": "bring the mug",
            "rankings": {"target": {"mode": "target", "items": [["i1", 0.9], ["i2", 0.5]]},
                         "receptacle": {"mode": "receptacle", "items": [["i3", 0.8]]}},
            "images": {}, "target_id": "mug", "receptacle_id": "table", "k": 2}


def test_answer_wakes_the_waiter_within_a_second(store):
    asks = Asks(store)
    assert asks.post("web", _request()) is None
    assert [a["episode_id"] for a in asks.pending("b1", "web")] == ["e0"]
    assert asks.pending("b1", "terminal") == []
    got = {}

    def waiter():
        got["choice"] = asks.wait("b1", "e0", timeout_s=10)
        got["at"] = time.monotonic()

    thread = threading.Thread(target=waiter)
    thread.start()
    time.sleep(0.3)
    clicked = time.monotonic()
    assert asks.answer("b1", "e0", "i2", None).status == "recorded"
    thread.join(5)
    assert got["choice"]["target"] == "i2" and got["choice"]["receptacle"] is None
    assert got["at"] - clicked < 1.0
    assert asks.pending("b1", "web") == []


def test_repeated_conflicting_and_late_choices(store):
    asks = Asks(store)
    asks.post("web", _request("e1"))
    assert asks.answer("b1", "e1", "i1", "i3").status == "recorded"
    assert asks.answer("b1", "e1", "i1", "i3").status == "already recorded"
    assert asks.answer("b1", "e1", "i2", "i3").status == "conflict"
    asks.post("web", _request("e2"))
    assert asks.wait("b1", "e2", timeout_s=0.2) is None  # timed out: expired
    assert asks.answer("b1", "e2", "i1", "i3").status == "expired"
    assert asks.answer("b1", "nope", "i1", "i3").status == "missing"
    with pytest.raises(AskError, match="not offered as a target"):
        asks.answer("b1", "e1", "../../etc/passwd", None)


def test_retried_attempt_gets_the_earlier_answer(store):
    asks = Asks(store)
    asks.post("terminal", _request("e3"))
    asks.answer("b1", "e3", "i1", "i3")
    assert asks.post("terminal", _request("e3"))["target"] == "i1"


def test_token_is_stable_per_batch(store):
    asks = Asks(store)
    assert asks.token("b1") == asks.token("b1") != asks.token("b2")
    assert len(asks.token("b1")) >= 24
