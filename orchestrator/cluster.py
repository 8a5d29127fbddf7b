"""Starting (or joining) the Ray cluster with this machine's loopback-only rules applied by the code.

Ray probes cloud-metadata addresses when a cluster starts unless usage stats are off, the report URL points
at loopback and `~/ray_bootstrap_config.yaml` names a local provider. Every code path that starts Ray goes
through `ray_session`, so `make demo`, the CLI, tests and benchmarks are all safe without extra set-up.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

SAFE_RAY_ENV = {
    "RAY_USAGE_STATS_ENABLED": "0",
    "RAY_USAGE_STATS_REPORT_URL": "http://127.0.0.1:9/",
    "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
    "RAY_DEDUP_LOGS": "0",
}
BOOTSTRAP_FILE = Path.home() / "ray_bootstrap_config.yaml"
# Variables that may hold a secret (the Redis URL's password). Ray's processes inherit the environment of
# the driver that starts them, so these are withheld while a local cluster starts.
SECRET_ENV = ("FETCHCARRY_REDIS_URL",)
# A node's simulator slots: `ray start --resources '{"fetchcarry_sim": N}'` says the node can hold N simulators
# (world hosts, dataset builders). Where no node declares it, placement is by fractional CPUs alone.
SIM_RESOURCE = "fetchcarry_sim"
_URL_PASSWORD = re.compile(r"(://[^:/@\s]*:)[^@\s]+@")


class ClusterError(RuntimeError):
    """Ray could not be started or joined."""


def set_safe_env() -> None:
    """Set the loopback-only Ray variables, keeping any the user set."""
    for key, value in SAFE_RAY_ENV.items():
        os.environ.setdefault(key, value)


def apply_safe_env() -> None:
    """Set the loopback-only Ray variables and write the bootstrap file if missing."""
    set_safe_env()
    if not BOOTSTRAP_FILE.exists():
        BOOTSTRAP_FILE.write_text("provider:\n  type: local\n")


def _force_loopback() -> None:
    """Ray reads RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER once, when its constants are first imported; a process
    that imported Ray before this package would otherwise bind the cluster to the machine's network
    address. The node address is looked up through this constant at start, so setting it here suffices."""
    from ray._private import ray_constants

    ray_constants.ENABLE_RAY_CLUSTER = False


@dataclass(frozen=True)
class RaySession:
    address: str
    started: bool  # True when this process started the cluster (and so stops it)
    temp_dir: str | None = None  # Ray's folder of a cluster started here; removed when it stops


@contextlib.contextmanager
def ray_session(num_cpus: float | None = None, address: str | None = None,
                object_store_mb: int = 256) -> Iterator[RaySession]:
    """Start a private local cluster (default) or join `address`; stop only what was started here.

    A fresh cluster is forced with address="local": plain `ray.init()` would silently join any cluster
    already running on the machine. The temp dir is short because Ray's AF_UNIX paths must fit 107 bytes;
    this process made it, so this process removes it (logs included) once the cluster has stopped.
    """
    apply_safe_env()
    _ensure_render_env()
    import ray
    from ray.exceptions import AuthenticationError

    if not address:
        _force_loopback()

    if ray.is_initialized():  # e.g. a test session's shared cluster: reuse it, leave it running
        yield RaySession(address=ray.get_runtime_context().gcs_address, started=False)
        return
    temp_dir = None
    try:
        if address:
            _token_auth_if_available()
            with _secrets_withheld():
                ray.init(address=address, log_to_driver=False, namespace="fetchcarry")
        else:
            temp_dir = tempfile.mkdtemp(prefix="fcray", dir="/tmp")
            with _secrets_withheld():
                ray.init(address="local", num_cpus=num_cpus or os.cpu_count(), include_dashboard=False,
                         object_store_memory=object_store_mb * 2**20, log_to_driver=False,
                         _temp_dir=temp_dir, _node_ip_address="127.0.0.1", namespace="fetchcarry")
    except (ConnectionError, ValueError, RuntimeError, AuthenticationError) as exc:
        if ray.is_initialized():
            ray.shutdown()
        _remove_tree(temp_dir)
        hint = ""
        if address and (isinstance(exc, AuthenticationError) or "auth" in str(exc).lower()
                        or os.environ.get("RAY_AUTH_MODE", "").lower() != "token"):
            hint = (" (a cluster with token authentication, Ray's default, wants its token: copy it to "
                    "~/.ray/auth_token or name its file in "
                    "RAY_AUTH_TOKEN_PATH, with RAY_AUTH_MODE=token)")
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ClusterError(f"cannot {'join Ray at ' + address if address else 'start Ray'}: {first}{hint}") \
            from None
    try:
        yield RaySession(address=ray.get_runtime_context().gcs_address, started=not address, temp_dir=temp_dir)
    finally:
        processes = _cluster_processes(temp_dir)
        ray.shutdown()  # stops the processes this driver started; only disconnects from a joined cluster
        _outlive(processes)
        _remove_tree(temp_dir)


def _token_auth_if_available() -> None:
    """Join with token authentication when a token is at hand. Ray 2.60 clusters started with `ray start`
    want a token by default, but a driver given an explicit address only sends one with RAY_AUTH_MODE=token;
    Ray does this same check itself only for a cluster it finds on its own (address "auto")."""
    if os.environ.get("RAY_AUTH_MODE"):
        return
    from ray._private.authentication.authentication_token_setup import (
        maybe_enable_token_auth_if_token_available,
    )

    maybe_enable_token_auth_if_token_available(warn_if_disabled=False)


@contextlib.contextmanager
def _secrets_withheld() -> Iterator[None]:
    """Start or join Ray without secrets: the secret-bearing variables are kept out of the environment its
    processes inherit, and passwords in URLs are masked in the driver's command line, which Ray records
    as the job's entrypoint (shown by `ray list jobs` and the dashboard) — `--redis-url` may hold one."""
    from ray._private import utils

    held = {k: os.environ.pop(k) for k in SECRET_ENV if k in os.environ}
    entrypoint = utils.get_entrypoint_name
    utils.get_entrypoint_name = lambda: _URL_PASSWORD.sub(r"\1***@", entrypoint())
    try:
        yield
    finally:
        utils.get_entrypoint_name = entrypoint
        os.environ.update(held)


def _cluster_processes(temp_dir: str | None) -> list:
    """The processes of the cluster this driver started: its children whose command line names the
    cluster's temp dir (GCS, raylet, monitors), and their descendants (workers, agents)."""
    if temp_dir is None:
        return []
    import psutil

    found = []
    for child in psutil.Process().children():
        try:
            if any(temp_dir in arg for arg in child.cmdline()):
                found += [child, *child.children(recursive=True)]
        except psutil.Error:
            continue
    return found


def _outlive(processes: list, timeout_s: float = 10.0) -> None:
    """Wait for the cluster's processes to end. ray.shutdown() stops its daemons, but workers and agents
    exit on their own a moment later, and one still running can recreate folders under the temp dir
    after it was removed. Stragglers are killed: this driver started every one of them (psutil's handles
    check the start time, so a reused PID is never hit)."""
    import psutil

    _, alive = psutil.wait_procs(processes, timeout=timeout_s)
    for proc in alive:
        with contextlib.suppress(psutil.Error):
            proc.kill()
    psutil.wait_procs(alive, timeout=2.0)


def _remove_tree(path: str | None) -> None:
    """Remove Ray's temp dir (a few tries: a file may appear while the tree is walked)."""
    if path is None:
        return
    for _ in range(20):
        shutil.rmtree(path, ignore_errors=True)
        if not os.path.exists(path):
            return
        time.sleep(0.1)


def project_on_pythonpath(root: str) -> None:
    """Put the project root on PYTHONPATH: Ray workers inherit the driver's environment, so they import
    this checkout's packages."""
    paths = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    if root not in paths:
        os.environ["PYTHONPATH"] = os.pathsep.join([root, *paths])


def worker_shares(workers: int) -> tuple[float, int]:
    """(CPUs per actor, torch/render threads per actor) for `workers` actors on the connected cluster.

    Fractional CPUs sized to what the cluster has free: whole-CPU actors on a small (or shared, e.g. a test
    session's) cluster would wait forever for a CPU another actor holds."""
    import ray

    free = float(ray.available_resources().get("CPU", 1.0))
    return max(0.01, min(1.0, free / (2 * workers))), max(1, (os.cpu_count() or 1) // workers)


def sim_actor_options(actors: int) -> dict[str, Any]:
    """Ray options for `actors` actors that each hold a simulator (world hosts, dataset builders).

    Where nodes declare simulator slots (SIM_RESOURCE), each actor takes one and they are spread over the
    nodes, so a node never holds more simulators than it said it can; too few slots in the whole cluster
    is an error now rather than actors that wait forever. Where none does (a plain or private cluster),
    nothing is added: placement stays by fractional CPUs, as on one machine."""
    import ray

    slots = float(ray.cluster_resources().get(SIM_RESOURCE, 0.0))
    if not slots:
        return {}
    if actors > slots:
        raise ClusterError(f"{actors} simulator workers need {actors} slots, but the cluster's nodes declare "
                           f"{slots:g} ({SIM_RESOURCE}); use fewer workers or add nodes")
    return {"resources": {SIM_RESOURCE: 1}, "scheduling_strategy": "SPREAD"}


def spread_options() -> dict[str, Any]:
    """Ray options that spread a pool of worker actors over the cluster's nodes. Ray's default packs the
    driver's node first (until half its CPUs are taken), and fractional-CPU workers would all fit there."""
    return {"scheduling_strategy": "SPREAD"}


def shared_host_options(gpus: float = 0.0, cpus: float = 0.0) -> dict[str, Any]:
    """Ray options for a host every worker calls (retrieval, selection): on a GPU where the cluster has
    one and `gpus` asks for it, else on the driver's node, the node the batch's driver, store traffic and
    people's pages are closest to, and the one node whose death ends the batch anyway. Firmly where that
    node has the `cpus` the host needs: a soft affinity let Ray put the selection host (0 CPUs) on another
    node now and then (1 run in 10 of the two-node test), and that node's death then failed episodes
    running on the driver's. Softly where it has not (a head node started with no CPUs): anywhere."""
    import ray
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    if gpus and ray.cluster_resources().get("GPU", 0.0) >= gpus:
        return {"num_gpus": gpus}
    here = ray.get_runtime_context().get_node_id()
    fits = any(n["NodeID"] == here and n["Resources"].get("CPU", 0.0) >= cpus for n in ray.nodes())
    return {"scheduling_strategy": NodeAffinitySchedulingStrategy(here, soft=not fits)}


def node_alive(node_id: str) -> bool:
    import ray

    return any(n["NodeID"] == node_id and n["Alive"] for n in ray.nodes())


def _ensure_render_env() -> None:
    """Let actors find the project's software Vulkan, if the worlds package provides one."""
    try:
        from worlds.vulkan import ensure_vulkan_env
    except ImportError:
        return
    ensure_vulkan_env()
