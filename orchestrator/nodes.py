"""A Ray cluster of several nodes on one machine, each started with `ray start` and bound to 127.0.0.1 only.

Why: `--ray-address`, placement across nodes and a node's death must be testable without a second
machine, and without anything listening beyond loopback. Plain `ray start --node-ip-address 127.0.0.1`
does not give that on Linux: Ray turns a loopback address into the machine's reachable one (and its
servers then listen on every interface), and the only switch that keeps loopback
(RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0) also refuses to start a worker node. `ray_start` below runs Ray's
own `ray start` with that switch off for every process it spawns (so each of them, and every address
lookup, answers 127.0.0.1) and lets this one process start a worker node anyway.

Each node is `ray start --block` in a child process of the caller, so the caller owns it by PID: `stop`
signals those processes (never `ray stop`, which would hit every cluster on the machine), kills what is
left of their process trees and removes the cluster's folder. Ports are explicit (Ray's GCS default is
Redis's 6379), temp dirs short (AF_UNIX paths), and the cluster has its own token file
(RAY_AUTH_MODE=token, RAY_AUTH_TOKEN_PATH): a driver joins with `client_env()`.

    python -m orchestrator.nodes up --nodes 2 --sim-slots 2   # prints the address and the env to join
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from orchestrator.cluster import SAFE_RAY_ENV, SECRET_ENV, SIM_RESOURCE, ClusterError, apply_safe_env
from plugins.files import SECRET_MODE, atomic_write_text

PORTS_PER_NODE = 48  # 6 fixed ports, the rest for worker processes
PROJECT_ROOT = str(Path(__file__).resolve().parent.parent)


def ray_start(argv: list[str]) -> None:
    """`ray start ARGV`, with every node address and every socket on 127.0.0.1 (see the module docstring)."""
    os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"  # inherited: children look up loopback only
    apply_safe_env()
    import ray.util
    from ray._private import ray_constants, services

    def loopback(address: str | None = None) -> str:
        return "127.0.0.1"

    services.get_node_ip_address = loopback
    ray.util.get_node_ip_address = loopback
    ray_constants.ENABLE_RAY_CLUSTER = True  # in this process only: allows `ray start --address`
    from ray.scripts.scripts import main

    sys.argv = ["ray", "start", *argv]
    main()


@dataclass
class Node:
    name: str
    process: subprocess.Popen
    temp_dir: str
    log: Path
    tree: list = field(default_factory=list)  # psutil handles of the node's processes, as last seen

    def processes(self) -> list:
        """The node's processes: `ray start` and its descendants (GCS, raylet, agents, workers)."""
        import psutil

        try:
            root = psutil.Process(self.process.pid)
            found = [root, *root.children(recursive=True)]
        except psutil.Error:
            found = []
        known = {p.pid for p in found}
        self.tree = found + [p for p in self.tree if p.pid not in known and _running(p)]
        return list(self.tree)

    def raylet(self):
        return next(p for p in self.processes() if _name(p) == "raylet")

    def node_id(self) -> str:
        for arg in self.raylet().cmdline():
            if arg.startswith("--node_id="):
                return arg.split("=", 1)[1]
        raise ClusterError(f"node {self.name}: raylet without --node_id")


class LoopbackCluster:
    """A head and `nodes - 1` worker nodes, each with `sim_slots` of the simulator resource.

    `env` adds variables to every node (e.g. RAY_health_check_period_ms for a faster death check)."""

    def __init__(self, nodes: int = 2, sim_slots: int = 2, cpus: int = 1, object_store_mb: int = 100,
                 env: dict[str, str] | None = None, start_timeout_s: float = 90.0):
        self.size, self.sim_slots, self.cpus = nodes, sim_slots, cpus
        self.object_store_mb, self.start_timeout_s = object_store_mb, start_timeout_s
        self.root = tempfile.mkdtemp(prefix="fcn", dir="/tmp")
        self.token_file = Path(self.root) / "auth_token"
        atomic_write_text(self.token_file, secrets.token_hex(32), mode=SECRET_MODE)
        self.env = {k: v for k, v in os.environ.items() if k not in SECRET_ENV}
        self.env.update(SAFE_RAY_ENV)
        self.env.update(self.client_env())
        self.env["PYTHONPATH"] = os.pathsep.join(
            p for p in (PROJECT_ROOT, os.environ.get("PYTHONPATH")) if p)
        self.env.update(env or {})
        self.ports = _free_block(1 + nodes * PORTS_PER_NODE)
        self.address = f"127.0.0.1:{self.ports[0]}"
        self.nodes: list[Node] = []

    def client_env(self) -> dict[str, str]:
        """What a driver (or `ray status`) needs to join: token mode and the token's file."""
        return {"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN_PATH": str(self.token_file)}

    def start(self) -> LoopbackCluster:
        try:
            for index in range(self.size):
                self.nodes.append(self._start_node(index))
        except BaseException:
            self.stop()
            raise
        return self

    def _start_node(self, index: int) -> Node:
        base = 1 + index * PORTS_PER_NODE
        p = self.ports[base:base + PORTS_PER_NODE]
        name = "head" if index == 0 else f"worker{index}"
        temp_dir = os.path.join(self.root, name[0] + str(index))
        args = ["--node-ip-address", "127.0.0.1", "--node-name", name, "--temp-dir", temp_dir, "--block",
                "--num-cpus", str(self.cpus), "--resources", json.dumps({SIM_RESOURCE: self.sim_slots}),
                "--object-store-memory", str(self.object_store_mb * 2**20), "--disable-usage-stats",
                "--node-manager-port", str(p[0]), "--object-manager-port", str(p[1]),
                "--dashboard-agent-listen-port", str(p[2]), "--dashboard-agent-grpc-port", str(p[3]),
                "--metrics-export-port", str(p[4]), "--runtime-env-agent-port", str(p[5]),
                "--min-worker-port", str(p[6]), "--max-worker-port", str(p[-1])]
        args += ["--head", "--port", str(self.ports[0]), "--include-dashboard", "false"] if index == 0 \
            else ["--address", self.address]
        log = Path(self.root) / f"{name}.log"
        with open(log, "w") as out:
            process = subprocess.Popen([sys.executable, "-m", "orchestrator.nodes", "ray-start", *args],
                                       env=self.env, stdout=out, stderr=subprocess.STDOUT, cwd=PROJECT_ROOT)
        node = Node(name, process, temp_dir, log)
        deadline = time.monotonic() + self.start_timeout_s
        while "Ray runtime started." not in log.read_text():  # printed once the node has registered
            if process.poll() is not None or time.monotonic() > deadline:
                raise ClusterError(f"node {name} did not start: {log.read_text()[-1500:]}")
            time.sleep(0.2)
        node.processes()
        return node

    def processes(self) -> list:
        return [p for node in self.nodes for p in node.processes()]

    def kill_raylet(self, index: int) -> int:
        """SIGKILL node `index`'s raylet, as a machine that dies would: its `ray start --block` sees it and
        ends the rest of the node. Returns the raylet's PID."""
        raylet = self.nodes[index].raylet()
        raylet.send_signal(signal.SIGKILL)
        return raylet.pid

    def stop(self, grace_s: float = 20.0) -> None:
        """Stop worker nodes first, then the head; kill what outlives `grace_s`; remove the folder."""
        import psutil

        for node in reversed(self.nodes):
            tree = node.processes()
            if node.process.poll() is None:
                node.process.send_signal(signal.SIGTERM)
            with contextlib.suppress(subprocess.TimeoutExpired):
                node.process.wait(timeout=grace_s)
            _, alive = psutil.wait_procs([p for p in tree if p.pid != node.process.pid], timeout=5)
            for proc in alive + ([psutil.Process(node.process.pid)] if node.process.poll() is None else []):
                with contextlib.suppress(psutil.Error):
                    proc.kill()  # handles made while the process ran: a reused PID is never hit
            with contextlib.suppress(subprocess.TimeoutExpired):
                node.process.wait(timeout=5)
        self.nodes = []
        shutil.rmtree(self.root, ignore_errors=True)

    def __enter__(self) -> LoopbackCluster:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def _running(proc) -> bool:
    import psutil

    try:
        return proc.is_running() and proc.status() != psutil.STATUS_ZOMBIE
    except psutil.Error:
        return False


def _name(proc) -> str:
    import psutil

    try:
        return proc.name()
    except psutil.Error:
        return ""


def _free_block(n: int, tries: int = 50) -> list[int]:
    """`n` consecutive ports that are free on 127.0.0.1, below the kernel's ephemeral range."""
    for _ in range(tries):
        start = random.randrange(20000, 32000 - n)
        sockets = []
        try:
            for port in range(start, start + n):
                s = socket.socket()
                sockets.append(s)
                s.bind(("127.0.0.1", port))
            return list(range(start, start + n))
        except OSError:
            continue
        finally:
            for s in sockets:
                s.close()
    raise ClusterError(f"no {n} consecutive free ports on 127.0.0.1")


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["ray-start"]:
        ray_start(argv[1:])
        return
    parser = argparse.ArgumentParser(prog="python -m orchestrator.nodes",
                                     description="A loopback-only Ray cluster of several nodes on this machine.")
    sub = parser.add_subparsers(dest="command", required=True)
    up = sub.add_parser("up", help="start it, print how to join, stop it on Ctrl-C")
    up.add_argument("--nodes", type=int, default=2)
    up.add_argument("--sim-slots", type=int, default=2, help=f"{SIM_RESOURCE} per node")
    up.add_argument("--cpus", type=int, default=1, help="CPUs per node")
    args = parser.parse_args(argv)
    if args.nodes < 1 or args.sim_slots < 0 or args.cpus < 1:
        parser.error("--nodes and --cpus must be >= 1, --sim-slots >= 0")
    cluster = LoopbackCluster(args.nodes, args.sim_slots, args.cpus)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    try:
        cluster.start()
        exports = " ".join(f"{k}={v}" for k, v in cluster.client_env().items())
        print(f"{args.nodes} nodes up; join with:\n  {exports} fetchcarry run SPEC --ray-address "
              f"{cluster.address}\nCtrl-C stops them.", flush=True)
        while all(node.process.poll() is None for node in cluster.nodes):
            time.sleep(1)
        print("a node ended; stopping the others", file=sys.stderr)
    except KeyboardInterrupt:
        pass
    finally:
        cluster.stop()


if __name__ == "__main__":
    main()
