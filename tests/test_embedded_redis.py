"""The embedded server: append-only persistence across restarts, sharing, adoption of a verified orphan,
stopping by handle."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import pytest

from orchestrator.batch import create_batch
from orchestrator.embedded_redis import EmbeddedRedis, _alive
from orchestrator.fakes import fake_specs
from orchestrator.store import Store
from plugins import Registry


def test_batch_survives_a_restart(work_dir):
    first = EmbeddedRedis(work_dir)
    batch = create_batch(Store.connect(first.start()), Registry(), fake_specs(3), {})
    first.stop()
    assert not first.info_path.exists()
    second = EmbeddedRedis(work_dir)
    try:
        assert Store.connect(second.start()).episode_ids(batch) == ["e000", "e001", "e002"]
    finally:
        second.stop()


def test_batch_survives_kill_9_of_the_server(work_dir):
    server = EmbeddedRedis(work_dir)
    batch = create_batch(Store.connect(server.start()), Registry(), fake_specs(2), {})
    pid = json.loads(server.info_path.read_text())["server_pid"]
    time.sleep(1.5)  # appendfsync everysec
    os.kill(pid, signal.SIGKILL)
    server._server._process.wait()
    server._server._process = None
    again = EmbeddedRedis(work_dir)
    try:
        assert Store.connect(again.start()).episode_ids(batch) == ["e000", "e001"]
    finally:
        again.stop()


def test_second_process_shares_and_orphan_is_adopted(work_dir):
    owner = EmbeddedRedis(work_dir)
    url = owner.start()
    guest = EmbeddedRedis(work_dir)
    assert guest.start() == url
    guest.stop()  # a guest never stops the owner's server
    assert Store.connect(url).batch_ids() == []
    # The owner dies without cleaning up: a later process adopts the server and stops it by PID.
    info = json.loads(owner.info_path.read_text())
    info["owner_pid"] = 2**22 + 12345  # a PID that is not running
    owner.info_path.write_text(json.dumps(info))
    heir = EmbeddedRedis(work_dir)
    assert heir.start() == url
    heir.stop()
    owner._server._process.wait(timeout=5)
    assert not _alive(info["server_pid"]) or owner._server._process.poll() is not None
    owner._server._process = None


@pytest.mark.parametrize("forged", ["pid-only", "pid-and-identity"])
def test_recorded_pid_of_an_unrelated_process_is_never_killed(work_dir, forged):
    """The owner died and the recorded server PID now belongs to someone else's process (here a `sleep`
    this test started): the heir connects, but signals nothing. "pid-only": only the PID changed;
    "pid-and-identity": the file also carries that process's own command line and start time, so only
    the server's own report of its PID tells them apart."""
    import psutil

    owner = EmbeddedRedis(work_dir)
    url = owner.start()
    bystander = subprocess.Popen(["sleep", "60"])
    try:
        info = json.loads(owner.info_path.read_text())
        info.update(owner_pid=2**22 + 12345, server_pid=bystander.pid)
        if forged == "pid-and-identity":
            proc = psutil.Process(bystander.pid)
            info.update(server_cmdline=proc.cmdline(), server_started=proc.create_time())
        owner.info_path.write_text(json.dumps(info))
        heir = EmbeddedRedis(work_dir)
        assert heir.start() == url
        heir.stop()
        time.sleep(0.2)
        assert bystander.poll() is None, "an unrelated process was signalled"
        assert Store.connect(url).batch_ids() == []  # and the real server was left alone too
    finally:
        bystander.kill()
        bystander.wait()
        owner.stop()


def test_unwritable_run_dir_is_a_store_error(tmp_path):
    from orchestrator.session import open_store
    from orchestrator.store import StoreError

    blocked = tmp_path / "file"
    blocked.write_text("not a folder")
    with pytest.raises((StoreError, OSError)):
        with open_store(blocked, None):
            pass
