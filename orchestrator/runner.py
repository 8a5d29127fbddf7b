"""Runs a batch's episodes on Ray actors: `workers` world hosts, one retrieval host, one selection host.

The driver runs one asyncio task per world host; each takes the next unfinished episode, claims it in
the store and walks its phases, writing the record at every phase. Faults are handled here, in one place:
- a host process dies (kill -9, OOM): Ray restarts the actor; the episode gets a new attempt that resumes
  after its last durable phase (the store's attempt numbers make the dead attempt's writes void), once
  the host answers again (a shared host is waited for: calls made while it restarts fail at once);
- a phase runs past its timeout: the host is killed (so it is restarted clean) and the episode fails.
  The retrieval and selection hosts serve every worker: a call to one waits at a gate (one call at a time
  for the single-threaded retrieval host, `selection_threads` for the selection host) before its clock
  starts, so waiting behind another worker's hung call costs nothing; and a call killed because another
  worker's timeout killed the shared host is sent again, spending no attempt;
- a plugin raises or breaks its contract: that episode fails with the reason, the batch goes on;
- a node dies (a cluster joined with --ray-address): its world hosts' calls fail like a dead process's;
  each host is restarted on another node where a simulator slot is free, else retired, and its episode
  goes back to the queue for the hosts left (the next attempt resumes it after its last durable phase).

Placement: world hosts take one simulator slot each where nodes declare them (cluster.SIM_RESOURCE),
spread over the nodes; the retrieval host goes where a GPU is, the selection host (and the retrieval host
on a cluster without GPUs) on the driver's node. Every result names the node its episode ran on.
"""

from __future__ import annotations

import asyncio
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import ray
from ray.exceptions import RayActorError, RayTaskError

from orchestrator.cluster import (
    SIM_RESOURCE,
    ClusterError,
    node_alive,
    shared_host_options,
    sim_actor_options,
)
from orchestrator.episode import PHASES, SIM_PHASES, WORK_PHASES, EpisodeSpec, resume_phase
from orchestrator.hosts import RetrievalHost, SelectionHost, WorldHost
from orchestrator.store import Attempt, StaleAttempt, Store
from plugins import Registry
from plugins.roles.selection import SelectionRequest
from plugins.roles.skills import Sighting
from plugins.types import Exploration, ImageRecord, Query, Ranking, Selection

DEFAULT_TIMEOUTS = {"exploring": 900.0, "retrieving": 300.0, "selecting": 900.0, "navigating": 300.0,
                    "grasping": 300.0, "placing": 300.0}
# Passed to every actor explicitly, so that a joined cluster (--ray-address) sees them too. Nothing secret
# goes here: Ray logs runtime environments and shows them in its dashboard and state API. The store's URL
# (which may hold a password) reaches the selection host as a constructor argument instead.
ACTOR_ENV = ("FETCHCARRY_PLUGINS", "FETCHCARRY_TRACE_HOOKS", "VK_ICD_FILENAMES", "HF_HUB_OFFLINE",
             "PYTHONPATH")
HOST_TRACE = "hook-trace.log"  # under the work dir: where hosts write FETCHCARRY_TRACE_HOOKS=1's trace


@dataclass
class RunConfig:
    work_dir: str
    workers: int = 1
    timeouts: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_TIMEOUTS))
    max_attempts: int = 3
    world_host_cpus: float = 0.5
    retrieval_host_cpus: float = 0.25
    selection_threads: int = 8
    retrieval_host_gpus: float = 0.5  # used only where the cluster has a GPU
    host_restart_s: float = 120.0  # a world host that died and does not answer within this is retired


class _PhaseFailed(Exception):
    def __init__(self, reason: str, output: dict[str, Any] | None = None):
        super().__init__(reason)
        self.reason = reason
        self.output = output or {}


class _HostDied(Exception):
    pass


@dataclass
class _Shared:
    """A host every worker calls: the gate its calls pass, its process id, how many times a timeout
    killed it, and whether it answers (cleared from such a kill until Ray has restarted it)."""

    gate: asyncio.Semaphore
    pid: int
    kills: int = 0
    ready: asyncio.Event = field(default_factory=asyncio.Event)


def _runtime_env(work_dir: str) -> dict[str, Any]:
    env = {k: os.environ[k] for k in ACTOR_ENV if k in os.environ}
    if env.get("FETCHCARRY_TRACE_HOOKS") == "1":
        # An actor's stderr goes to Ray's log files (log_to_driver=False): hosts trace into a file instead.
        trace = Path(work_dir) / HOST_TRACE
        trace.parent.mkdir(parents=True, exist_ok=True)
        env["FETCHCARRY_TRACE_HOOKS"] = str(trace)
        print(f"hook calls of the hosts: {trace}", file=sys.stderr, flush=True)
    return {"env_vars": env}


def _cause(exc: RayTaskError) -> str:
    cause = exc.cause if getattr(exc, "cause", None) is not None else exc
    return f"{type(cause).__name__}: {cause}".splitlines()[0][:500]


class BatchRunner:
    def __init__(self, store: Store, batch_id: str, config: RunConfig,
                 on_finish: Callable[[str, str], None] | None = None, registry: Registry | None = None):
        self.store = store
        self.batch_id = batch_id
        self.cfg = config
        self.on_finish = on_finish or (lambda episode_id, outcome: None)
        self._registry = registry
        self.world_hosts: list[Any] = []
        self.shared: dict[int, _Shared] = {}  # id(actor handle) -> its gate, for the shared hosts
        self.startup_s = 0.0  # time to start the hosts, apart from episode work (benchmarks subtract it)

    def reads_ground_truth(self, selector: str) -> bool:
        """Whether the selector's entry declares it reads ground truth (`Provided.ground_truth`): only then
        does its request carry the episode's ids and the images' visibility."""
        if self._registry is None:
            self._registry = Registry()  # this process's plugins: the same entry points and modules as the hosts'
        return self._registry.get("selector", selector).provided.ground_truth

    # --- actors -----------------------------------------------------------------------------------
    def _world_host_cpus(self, placement: dict[str, Any]) -> float:
        """CPUs per world host. Placed by fractional CPUs alone (no simulator slots), every host must fit
        beside the retrieval host in the CPUs free now, or the last one waits forever for a CPU (4 workers
        at 0.5 CPU + 0.25 for retrieval on a 2-CPU machine): the share is lowered to fit."""
        cpus = self.cfg.world_host_cpus
        if placement:
            return cpus
        free = float(ray.available_resources().get("CPU", 0.0)) - self.cfg.retrieval_host_cpus
        if free <= 0:
            return cpus
        return max(0.01, min(cpus, math.floor(1000 * free / self.cfg.workers) / 1000))

    def _start_hosts(self) -> None:
        env = _runtime_env(self.cfg.work_dir)
        placement = sim_actor_options(self.cfg.workers)
        self.by_slots = bool(placement)
        world_cls = ray.remote(WorldHost).options(
            num_cpus=self._world_host_cpus(placement), max_restarts=-1, max_task_retries=0, runtime_env=env,
            **placement)
        self.world_hosts = [world_cls.remote(self.cfg.work_dir) for _ in range(self.cfg.workers)]
        self.retrieval_host = ray.remote(RetrievalHost).options(
            num_cpus=self.cfg.retrieval_host_cpus, max_restarts=-1, max_task_retries=0,
            runtime_env=env, **shared_host_options(self.cfg.retrieval_host_gpus, self.cfg.retrieval_host_cpus)).remote()
        self.selection_host = ray.remote(SelectionHost).options(
            num_cpus=0, max_restarts=-1, max_task_retries=0, max_concurrency=self.cfg.selection_threads,
            runtime_env=env, **shared_host_options()).remote(self.store.url, self.store.base)
        # Wait until every host answers, so a host that cannot start fails here, before any episode.
        *nodes, self._retrieval_pid, self._selection_pid = ray.get(
            [h.where.remote() for h in self.world_hosts] + [h.pid.remote() for h in (self.retrieval_host,
                                                                                    self.selection_host)])
        self.host_nodes = list(nodes)

    def _stop_hosts(self) -> None:
        for actor in [*self.world_hosts, self.retrieval_host, self.selection_host]:
            ray.kill(actor, no_restart=True)

    # --- batch ------------------------------------------------------------------------------------
    def run(self) -> dict[str, int]:
        """Run every unfinished episode of the batch; return the batch's terminal counts."""
        t0 = time.perf_counter()
        self._start_hosts()
        self.startup_s = time.perf_counter() - t0
        try:
            asyncio.run(self._run())
        finally:
            self._stop_hosts()
        return self.store.counts(self.batch_id)

    async def _run(self) -> None:
        self.shared = {id(self.retrieval_host): _Shared(asyncio.Semaphore(1), self._retrieval_pid),
                       id(self.selection_host): _Shared(asyncio.Semaphore(self.cfg.selection_threads),
                                                        self._selection_pid)}
        for shared in self.shared.values():
            shared.ready.set()
        queue: asyncio.Queue[str] = asyncio.Queue()
        for episode_id, phase in self.store.phases(self.batch_id).items():
            if phase not in ("done", "failed"):
                queue.put_nowait(episode_id)
        busy = [0]

        async def worker(index: int) -> None:
            while True:
                if queue.empty():
                    if not busy[0]:
                        return
                    await asyncio.sleep(0.2)  # a host in trouble may hand its episode back
                    continue
                episode_id = queue.get_nowait()
                busy[0] += 1
                try:
                    kept = await self._episode(index, episode_id)
                finally:
                    busy[0] -= 1
                if not kept:  # this host was retired: its episode is back in the queue for the others
                    queue.put_nowait(episode_id)
                    return

        await asyncio.gather(*(worker(i) for i in range(len(self.world_hosts))))
        if not queue.empty():
            raise ClusterError(f"every world host was lost (their nodes died) with {queue.qsize()} episode(s) "
                               f"unfinished; `fetchcarry resume {self.batch_id}` once nodes are back")

    async def _host_node(self, index: int) -> dict[str, Any] | None:
        """The node of world host `index` once it answers, or None when it is retired: it did not answer
        within `host_restart_s`, or it cannot come back: its node is dead and no simulator slot is free
        anywhere for its restart (seen for 5 s running, so a restart under way is not mistaken for one)."""
        host = self.world_hosts[index]
        end = time.monotonic() + self.cfg.host_restart_s
        stuck_since = None
        while time.monotonic() < end:
            try:
                node = await asyncio.wait_for(host.where.remote(), timeout=1.0)
                self.host_nodes[index] = node
                return node
            except (RayActorError, TimeoutError):
                pass
            stuck = self.by_slots and not node_alive(self.host_nodes[index]["id"]) \
                and ray.available_resources().get(SIM_RESOURCE, 0.0) < 1
            stuck_since = (stuck_since or time.monotonic()) if stuck else None
            if stuck_since is not None and time.monotonic() - stuck_since > 5.0:
                break
            await asyncio.sleep(0.25)
        ray.kill(host, no_restart=True)
        print(f"world host {index} retired: no answer since its node {self.host_nodes[index]['id'][:12]} "
              "or its process died", file=sys.stderr, flush=True)
        return None

    async def _episode(self, host_index: int, episode_id: str) -> bool:
        """Run one episode on world host `host_index`; False when that host was retired before it ended."""
        last_error = ""
        for _ in range(self.cfg.max_attempts):
            node = await self._host_node(host_index)
            if node is None:
                return False
            attempt = self.store.claim(self.batch_id, episode_id)
            if attempt is None:
                return True
            try:
                outcome = await _Attempt(self, self.world_hosts[host_index], attempt, node).run()
                self.on_finish(episode_id, outcome)
                return True
            except _HostDied as exc:
                last_error = str(exc)
            except StaleAttempt:
                return True  # another runner took the episode over; its result stands
        attempt = self.store.claim(self.batch_id, episode_id)
        if attempt is not None:
            run = _Attempt(self, self.world_hosts[host_index], attempt, self.host_nodes[host_index])
            run.fail(run.record["phase"],
                     f"gave up after {self.cfg.max_attempts} attempts; last: {last_error}")
            self.on_finish(episode_id, "failed")
        return True


class _Attempt:
    """One attempt at one episode: walks the phases from where the record says to resume."""

    def __init__(self, runner: BatchRunner, host: Any, attempt: Attempt, node: dict[str, Any]):
        self.runner = runner
        self.node = {k: node.get(k, "") for k in ("id", "ip", "name")}  # where the world host runs
        self.store = runner.store
        self.host = host
        self.attempt = attempt
        self.spec: EpisodeSpec = self.store.spec(attempt.batch_id, attempt.episode_id)
        self.record = self.store.record(attempt.batch_id, attempt.episode_id)
        self.exploration: dict[str, Any] | None = None
        self.recording = False

    async def _call(self, phase: str, actor: Any, method: str, *args: Any) -> Any:
        """Call `actor.method(*args)` under the phase's timeout; a hung actor is killed (Ray restarts it).
        On a shared host, through its gate, and again when another worker's timeout killed the host."""
        shared = self.runner.shared.get(id(actor))
        if shared is None:
            return await self._call_once(phase, actor, method, args, None)
        while True:
            async with shared.gate:
                await shared.ready.wait()
                kills, pid = shared.kills, shared.pid
                try:
                    return await self._call_once(phase, actor, method, args, shared)
                except _HostDied:
                    if shared.kills == kills:  # the host died by itself (its node, OOM): this attempt is over
                        await self._back(actor, shared, pid)
                        raise

    async def _back(self, actor: Any, shared: _Shared, pid: int) -> None:
        """Return once a shared host that died by itself answers again. Ray restarts it, but calls made
        meanwhile fail at once ("the actor is restarting"): without this wait, the next attempts at an
        episode were spent in that window, a second or more when the host's node died, and the episode
        failed with its attempts used up while the host came back."""
        if shared.pid != pid:  # another worker already saw it back
            return
        if not shared.ready.is_set():  # another worker is waiting for it
            await shared.ready.wait()
            return
        shared.ready.clear()
        await self._restarted(actor, shared, self.runner.cfg.host_restart_s)

    async def _call_once(self, phase: str, actor: Any, method: str, args: tuple, shared: _Shared | None) -> Any:
        ref = getattr(actor, method).remote(*args)
        try:
            return await asyncio.wait_for(ref, timeout=self.runner.cfg.timeouts[phase])
        # RayTaskError first: Ray makes it a subclass of the plugin's own exception, which may be a
        # TimeoutError (a selector's SelectionTimeout) that must not read as this phase's timeout.
        except RayTaskError as exc:
            raise _PhaseFailed(_cause(exc)) from None
        except RayActorError as exc:
            raise _HostDied(f"host died during {phase}: {str(exc).splitlines()[0][:300]}") from None
        except TimeoutError:
            if shared is not None:
                shared.kills += 1  # before the kill: the calls it ends must see why they ended
                shared.ready.clear()
            ray.kill(actor, no_restart=False)
            if shared is not None:
                await self._restarted(actor, shared, self.runner.cfg.host_restart_s)
            raise _PhaseFailed(f"timed out after {self.runner.cfg.timeouts[phase]:g} s") from None

    @staticmethod
    async def _restarted(actor: Any, shared: _Shared, within_s: float) -> None:
        """Wait until a shared host killed here answers from its new process. Until then a call could
        still reach the dying one (Ray learns of the death a moment after the kill) and fail for nothing.
        Waits as long as a world host may take to restart, not the phase's timeout: on a loaded machine a
        new process can take longer than a short timeout to import its plugins, and a call let through
        before it answers fails and spends an attempt."""
        end = time.monotonic() + within_s
        while time.monotonic() < end:
            try:
                pid = await asyncio.wait_for(actor.pid.remote(), timeout=max(0.1, end - time.monotonic()))
                if pid != shared.pid:
                    shared.pid = pid
                    break
            except (RayActorError, TimeoutError):
                pass
            await asyncio.sleep(0.1)
        shared.ready.set()

    async def run(self) -> str:
        start = resume_phase(self.record)
        spec = self.spec.to_dict()
        for phase in WORK_PHASES[WORK_PHASES.index(start):] if start != "done" else ():
            self.record["phase"] = phase
            entry = {"started": time.time(), "attempt": self.attempt.number, "node": self.node["id"]}
            self.record["phases"][phase] = entry
            self.store.write(self.attempt, self.record, {"type": "phase", "episode": self.spec.episode_id,
                                                         "phase": phase})
            t0 = time.perf_counter()
            try:
                output = await _PHASE_STEPS[phase](self, spec)
            except _PhaseFailed as failure:
                entry.update(outcome="failed", wall_s=time.perf_counter() - t0, reason=failure.reason,
                             output=failure.output)
                await self._stop_recording()
                return self.fail(phase, failure.reason)
            entry.update(outcome="ok", wall_s=time.perf_counter() - t0, output=output)
        await self._stop_recording()
        self.record["phase"] = "done"
        self._finish()
        return "done"

    def fail(self, phase: str, reason: str) -> str:
        self.record["phase"] = "failed"
        self.record["failure"] = {"phase": phase, "reason": reason}
        self._finish()
        return "failed"

    async def _stop_recording(self) -> None:
        if self.recording:
            self.recording = False
            try:
                self.record["recording"] = await self._call("placing", self.host, "stop_recording")
            except (_PhaseFailed, _HostDied) as exc:  # a lost video must not change the episode's outcome
                self.record["recording_error"] = str(exc)

    def _finish(self) -> None:
        meta = self.store.batch_meta(self.attempt.batch_id)
        result = {
            "episode_id": self.spec.episode_id,
            "world_id": self.spec.world_id,
            "outcome": self.record["phase"],
            "failure": self.record.get("failure"),
            "attempt": self.attempt.number,
            "phases": {p: {k: v for k, v in e.items() if k in ("outcome", "wall_s", "reason", "output", "node")}
                       for p, e in self.record["phases"].items()},
            "provenance": meta.get("provenance", {}),
            "recording": self.record.get("recording"),
            "node": self.node,  # the node of the attempt that finished it (phases name theirs: "node")
            # without ids nothing judges the episode: no success either way, and the world's account instead
            "scored": self.spec.scored,
            "success": (self.record["phase"] == "done") if self.spec.scored else None,
            "world_outcome": self._world_outcome(),
        }
        self.store.finish(self.attempt, self.record, result)

    def _world_outcome(self) -> dict[str, Any] | None:
        """What the world said the episode did (`outcome` in the last simulator phase's detail, from
        `world.describe_outcome`), or None where no skill ran in this attempt or the world cannot tell."""
        for phase in reversed(SIM_PHASES):
            entry = self.record["phases"].get(phase) or {}
            if entry.get("attempt") != self.attempt.number:  # a dead attempt's world state is gone
                continue
            output = entry.get("output") or {}
            outcome = (output.get("detail") or {}).get("outcome")
            if outcome is not None:
                return outcome
        return None

    # --- phases -----------------------------------------------------------------------------------
    async def _exploration(self, spec: dict[str, Any]) -> dict[str, Any]:
        if self.exploration is None:  # a resumed attempt re-reads the explorer's cache
            self.exploration = await self._call("exploring", self.host, "explore", spec)
        return self.exploration

    async def explore(self, spec: dict[str, Any]) -> dict[str, Any]:
        exploration = await self._exploration(spec)
        return {"images": len(exploration["images"])}

    async def retrieve(self, spec: dict[str, Any]) -> dict[str, Any]:
        # the retrieval host gets the images as the robot knows them: no visibility or boxes
        exploration = Exploration.from_dict(await self._exploration(spec)).without_ground_truth().to_dict()
        queries = [Query(self.spec.instruction, "target", self.spec.target_phrase).to_dict(),
                   Query(self.spec.instruction, "receptacle", self.spec.receptacle_phrase).to_dict()]
        choice = self.spec.plugins["retriever"].to_dict()
        rankings = await self._call("retrieving", self.runner.retrieval_host, "rank",
                                     choice, queries, exploration, self.spec.k)
        return {"rankings": {r["mode"]: r for r in rankings}}

    async def select(self, spec: dict[str, Any]) -> dict[str, Any]:
        """The selector's choice decides the episode's course; ground truth only scores it afterwards.

        The request carries the episode's ids and the images' visibility only for a selector that declares
        it reads ground truth (`oracle`); every other one gets it `without_ground_truth()`. The episode goes
        on with whatever image was chosen: only no target image at all ("none of these") ends it here. The
        `*_in_topk`, `*_ok` fields are the evaluation's after-the-fact verdicts (None for an episode
        without ids): a wrong target image leads to a grasp that the world scores ("wrong object")."""
        exploration = Exploration.from_dict(await self._exploration(spec)).by_id()
        rankings = {m: Ranking.from_dict(r)
                    for m, r in self.record["phases"]["retrieving"]["output"]["rankings"].items()}
        shown = {i for r in rankings.values() for i in r.image_ids()}
        request = SelectionRequest(
            batch_id=self.attempt.batch_id, episode_id=self.spec.episode_id, instruction=self.spec.instruction,
            rankings=rankings, images={i: exploration[i] for i in shown}, target_id=self.spec.target,
            receptacle_id=self.spec.receptacle, k=self.spec.k)
        choice = self.spec.plugins["selector"].to_dict()
        if not self.runner.reads_ground_truth(choice["name"]):
            request = request.without_ground_truth()
        selection = Selection.from_dict(await self._call(
            "selecting", self.runner.selection_host, "select", choice, request.to_dict()))
        output = {"selection": selection.to_dict(), "scored": self.spec.scored}
        for mode, entity, chosen in (("target", self.spec.target, selection.target_image),
                                     ("receptacle", self.spec.receptacle, selection.receptacle_image)):
            ids = rankings[mode].image_ids()
            output[f"{mode}_rank"] = ids.index(chosen) + 1 if chosen is not None else None
            output[f"{mode}_image"] = exploration[chosen].to_dict() if chosen is not None else None
            if entity is None:  # unscored: nothing to judge the choice by
                output[f"{mode}_in_topk"] = output[f"{mode}_ok"] = None
                continue
            output[f"{mode}_in_topk"] = any(
                exploration[i].shows(entity, self.spec.min_visible_pixels) for i in ids)
            output[f"{mode}_ok"] = chosen is not None and exploration[chosen].shows(
                entity, self.spec.min_visible_pixels)
        if selection.target_image is None:
            raise _PhaseFailed(str(selection.info.get("reason") or "no target image selected"), output)
        return output

    def _chosen(self, mode: str) -> ImageRecord:
        return ImageRecord.from_dict(self.record["phases"]["selecting"]["output"][f"{mode}_image"])

    def _sighting(self, mode: str) -> dict[str, Any]:
        """What the skills get of the selected image: the record without ground truth, and the pixel the
        user pointed at (plugins/roles/skills.py)."""
        selection = Selection.from_dict(self.record["phases"]["selecting"]["output"]["selection"])
        pixel = selection.target_pixel if mode == "target" else selection.receptacle_pixel
        return Sighting(self._chosen(mode).without_ground_truth(), pixel).to_dict()

    async def navigate(self, spec: dict[str, Any]) -> dict[str, Any]:
        goal = self._chosen("target").base_pose.to_dict()
        record_to = None
        if self.spec.record:
            record_to = str(Path(self.runner.cfg.work_dir) / "recordings" / self.attempt.batch_id
                            / f"{self.spec.episode_id}.mp4")
            self.recording = True
        return self._skill(await self._call("navigating", self.host, "navigate", spec, goal, True, record_to))

    async def grasp(self, spec: dict[str, Any]) -> dict[str, Any]:
        return self._skill(await self._call("grasping", self.host, "grasp", spec, self._sighting("target")))

    async def place(self, spec: dict[str, Any]) -> dict[str, Any]:
        """Place on what the chosen receptacle image shows; a wrong one is the world's to score afterwards.
        No receptacle image selected ("none of these") ends the episode here, after the grasp."""
        if self.record["phases"]["selecting"]["output"]["receptacle_image"] is None:
            raise _PhaseFailed("no receptacle image selected")
        approach = self._chosen("receptacle").base_pose.to_dict()
        return self._skill(await self._call("placing", self.host, "place", spec, approach,
                                            self._sighting("receptacle")))

    @staticmethod
    def _skill(result: dict[str, Any]) -> dict[str, Any]:
        if not result["success"]:
            raise _PhaseFailed(result.get("reason") or "skill failed", result)
        return result


_PHASE_STEPS = {"exploring": _Attempt.explore, "retrieving": _Attempt.retrieve, "selecting": _Attempt.select,
                "navigating": _Attempt.navigate, "grasping": _Attempt.grasp, "placing": _Attempt.place}
assert tuple(_PHASE_STEPS) == WORK_PHASES and set(SIM_PHASES) <= set(PHASES)
