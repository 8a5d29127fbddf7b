"""Starting a private Ray cluster: no leftovers on disk, no secrets in the environment Ray's processes
inherit nor in the job's recorded entrypoint."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Runs in a process of its own: the test session's shared cluster would be reused, not started.
CHILD = """
import json, os, time, psutil, ray
from orchestrator.cluster import ray_session
with ray_session(num_cpus=1) as session:
    @ray.remote(num_cpus=0.1)
    def worker_env():
        return os.environ.get("FETCHCARRY_REDIS_URL")
    seen = {"worker": ray.get(worker_env.remote()), "temp_dir": session.temp_dir,
            "existed": os.path.isdir(session.temp_dir), "leaks": []}
    for proc in psutil.Process().children(recursive=True):
        if "SECRET-PW" in proc.environ().get("FETCHCARRY_REDIS_URL", ""):
            seen["leaks"].append(proc.name())
    seen["entrypoints"] = [job["Entrypoint"] for job in ray._private.state.jobs()]
seen["driver_after"] = os.environ.get("FETCHCARRY_REDIS_URL")
time.sleep(2)  # a process that outlived the session would recreate folders in its temp dir by now
seen["recreated"] = os.path.exists(session.temp_dir)
seen["lingering"] = []
for proc in psutil.process_iter():
    try:
        if any(session.temp_dir in arg for arg in proc.cmdline()):
            seen["lingering"].append(proc.name())
    except psutil.Error:
        pass
print(json.dumps(seen))
"""


def test_private_cluster_leaves_no_temp_dir_and_inherits_no_secret():
    url = "redis://:SECRET-PW@127.0.0.1:1/0"
    out = subprocess.run([sys.executable, "-c", CHILD, "--redis-url", url], capture_output=True, text=True,
                         timeout=180, cwd=str(ROOT), env={**os.environ, "FETCHCARRY_REDIS_URL": url})
    assert out.returncode == 0, out.stderr[-2000:]
    seen = json.loads(out.stdout.strip().splitlines()[-1])
    assert seen["existed"] and seen["temp_dir"].startswith("/tmp/fcray")
    assert not seen["recreated"] and not os.path.exists(seen["temp_dir"]), "Ray's temp dir outlived its session"
    assert seen["lingering"] == []
    assert seen["worker"] is None and seen["leaks"] == []
    # Ray records the driver's command line as the job's entrypoint; `ray list jobs` and dashboards show it
    assert len(seen["entrypoints"]) == 1 and "--redis-url redis://:***@127.0.0.1:1/0" in seen["entrypoints"][0]
    assert seen["driver_after"] == url  # withheld from Ray only, not taken from the driver
