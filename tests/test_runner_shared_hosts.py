"""A shared host (retrieval, selection) that died by itself: the episodes calling it wait until it answers
again before their next attempt, instead of spending their attempts while Ray restarts it. No Ray cluster:
the host is a stand-in whose calls fail the way a restarting actor's do."""

from __future__ import annotations

import asyncio
import time
from types import SimpleNamespace

import pytest
from ray.exceptions import RayActorError

from orchestrator.runner import RunConfig, _Attempt, _HostDied, _Shared


class _Method:
    def __init__(self, fn):
        self.fn = fn

    def remote(self, *args):
        return self.fn(*args)


class RestartingHost:
    """Its process died: every call fails at once ("the actor is restarting") until it is back, `down_s`
    later, in a new process (pid 2)."""

    def __init__(self, down_s: float):
        self.back_at = time.monotonic() + down_s
        self.select = _Method(self._select)
        self.pid = _Method(self._pid)

    def _up(self) -> None:
        if time.monotonic() < self.back_at:
            raise RayActorError()

    async def _select(self, *args):
        self._up()
        return "selected"

    async def _pid(self):
        self._up()
        return 2


def _attempt(host: RestartingHost) -> tuple[_Attempt, _Shared]:
    shared = _Shared(asyncio.Semaphore(4), pid=1)
    shared.ready.set()
    attempt = _Attempt.__new__(_Attempt)
    attempt.runner = SimpleNamespace(shared={id(host): shared},
                                     cfg=RunConfig(work_dir="", timeouts={"selecting": 5.0}, host_restart_s=10.0))
    return attempt, shared


async def _died_then_next_attempt(attempt: _Attempt, host: RestartingHost) -> str:
    with pytest.raises(_HostDied):  # this attempt is over (what it had asked may or may not have run)
        await attempt._call("selecting", host, "select")
    return await attempt._call("selecting", host, "select")  # the next attempt finds the host back


@pytest.mark.parametrize("callers", [1, 3])
def test_the_next_attempt_waits_for_a_shared_host_that_died(callers):
    host = RestartingHost(down_s=1.0)
    attempt, shared = _attempt(host)

    async def run():
        return await asyncio.gather(*(_died_then_next_attempt(attempt, host) for _ in range(callers)))

    assert asyncio.run(run()) == ["selected"] * callers
    assert shared.pid == 2 and shared.ready.is_set()
