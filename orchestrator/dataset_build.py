"""`dataset build` over Ray workers: the per-world work is `worlds.dataset.build_world`; this module only fans
it out. Only orchestrator/ knows Ray.

Each worker is an actor holding one simulator (env creation and shader compilation are paid once per
worker, not per world). Actors take a fraction of a CPU so that W workers fit on a 2-core machine; results
arrive as they finish (the progress bar moves per world). `workers=0` runs in this process.

On a cluster (`--ray-address`) the builders are spread over the nodes, one simulator slot each where
nodes declare them (cluster.SIM_RESOURCE); `out_dir` must then be the same folder on every node (a shared
file system). Resuming does not depend on where a world was built: a world is complete once its folder has
`.complete`, written last.

Ray workers inherit the driver's environment: VK_ICD_FILENAMES is set by `ray_session` (through
worlds.vulkan.ensure_vulkan_env) and the project root is put on PYTHONPATH here, so workers import this
checkout's packages.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

from orchestrator.cluster import project_on_pythonpath
from worlds.dataset import BuildConfig, Runner, build_dataset, build_world, sequential_runner

PROJECT_ROOT = str(Path(__file__).resolve().parent.parent)


MAX_ATTEMPTS = 3  # per world, counting only attempts whose worker process died


def ray_runner(workers: int, address: str | None = None, actor_class: type | None = None) -> Runner:
    """A runner that builds worlds on `workers` Ray actors (a private local cluster unless `address`).

    A worker that dies (killed, out of memory, a crashing driver) is replaced and its world requeued, up to
    MAX_ATTEMPTS per world; the half-built world is in a temp dir, which the retry discards. An exception
    raised by the build itself is a bug or a bad config and ends the build (it is resumable)."""
    actor_class = actor_class or _Builder

    def run(jobs: list[tuple[int, str, str, dict]]) -> Iterator[dict]:
        project_on_pythonpath(PROJECT_ROOT)
        import ray
        from ray.exceptions import RayActorError

        from orchestrator.cluster import SIM_RESOURCE, ray_session, sim_actor_options, spread_options, worker_shares

        with ray_session(num_cpus=None, address=address):
            share, threads = worker_shares(workers)
            count = min(workers, len(jobs))
            placement = sim_actor_options(count) or spread_options()
            builder = ray.remote(num_cpus=share, max_restarts=0, **placement)(actor_class)
            idle = [builder.remote(threads) for _ in range(count)]
            pending: dict = {}  # object ref -> (actor, job)
            queue = list(jobs)
            attempts: dict[str, int] = {}
            while queue or pending:
                while queue and idle:
                    actor, job = idle.pop(), queue.pop(0)
                    attempts[job[1]] = attempts.get(job[1], 0) + 1
                    pending[actor.build.remote(*job)] = (actor, job)
                done, _ = ray.wait(list(pending), num_returns=1)
                actor, job = pending.pop(done[0])
                try:
                    summary = ray.get(done[0])
                except RayActorError:
                    ray.kill(actor, no_restart=True)
                    if attempts[job[1]] >= MAX_ATTEMPTS:
                        raise
                    queue.insert(0, job)
                    # No replacement where it could never be placed (its node died with its slots): the
                    # builders left take the queue. The last one is always replaced.
                    if "resources" not in placement or not (idle or pending) \
                            or ray.available_resources().get(SIM_RESOURCE, 0.0) >= 1:
                        idle.append(builder.remote(threads))
                    continue
                idle.append(actor)
                yield summary

    return run


class _Builder:
    """One simulator per actor; `build` is idempotent (a complete world is skipped), so a retried task is
    harmless."""

    def __init__(self, render_threads: int = 0):
        # lavapipe starts one render thread per core in every process: with W workers on C cores, give
        # each C // W (one process alone rendered 256x256 faster with 2 threads than with 1 here).
        if render_threads > 0:
            os.environ.setdefault("LP_NUM_THREADS", str(render_threads))

    def build(self, seed: int, world_id: str, out_dir: str, config: dict) -> dict:
        return build_world(seed, world_id, out_dir, config)


def build(n: int, out_dir: str, config: BuildConfig, workers: int, progress=None,
          address: str | None = None) -> dict:
    runner = sequential_runner if workers <= 0 else ray_runner(workers, address)
    return build_dataset(n, out_dir, config, runner=runner, progress=progress)
