"""`dataset build` over Ray workers: the per-world work is `worlds.dataset.build_world`; this module only fans
it out. Only orchestrator/ knows Ray.

Each worker is an actor holding one simulator (env creation and shader compilation are paid once per
worker, not per world). Actors take a fraction of a CPU so that W workers fit on a 2-core machine; results
arrive as they finish (the progress bar moves per world). `workers=0` runs in this process.

Ray workers inherit the driver's environment: VK_ICD_FILENAMES is set by `ray_session` (through
worlds.vulkan.ensure_vulkan_env) and the project root is put on PYTHONPATH here, so workers import this
checkout's packages.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

from worlds.dataset import BuildConfig, Runner, build_dataset, build_world, sequential_runner

PROJECT_ROOT = str(Path(__file__).resolve().parent.parent)


def ray_runner(workers: int, address: str | None = None) -> Runner:
    """A runner that builds worlds on `workers` Ray actors (a private local cluster unless `address`)."""

    def run(jobs: list[tuple[int, str, str, dict]]) -> Iterator[dict]:
        paths = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
        if PROJECT_ROOT not in paths:
            os.environ["PYTHONPATH"] = os.pathsep.join([PROJECT_ROOT, *paths])
        import ray

        from orchestrator.cluster import ray_session

        with ray_session(num_cpus=None, address=address):
            # Fractional CPUs sized to what the cluster has free: whole-CPU actors on a small (or shared,
            # e.g. a test session's) cluster would wait forever for a CPU another actor holds.
            free = float(ray.available_resources().get("CPU", 1.0))
            share = max(0.01, min(1.0, free / (2 * workers)))
            builder = ray.remote(num_cpus=share)(_Builder)
            actors = [builder.remote() for _ in range(workers)]
            pending: dict = {}
            queue = list(jobs)
            idle = list(actors)
            while queue or pending:
                while queue and idle:
                    actor = idle.pop()
                    pending[actor.build.remote(*queue.pop(0))] = actor
                done, _ = ray.wait(list(pending), num_returns=1)
                actor = pending.pop(done[0])
                idle.append(actor)
                yield ray.get(done[0])

    return run


class _Builder:
    """One simulator per actor; `build` is idempotent (a complete world is skipped), so a retried task is
    harmless."""

    def __init__(self):
        # Each worker is meant to keep one core busy; lavapipe would otherwise start a render thread per
        # core in every worker (single-process render speed measured the same with 1 thread).
        os.environ.setdefault("LP_NUM_THREADS", "1")

    def build(self, seed: int, world_id: str, out_dir: str, config: dict) -> dict:
        return build_world(seed, world_id, out_dir, config)


def build(n: int, out_dir: str, config: BuildConfig, workers: int, progress=None) -> dict:
    runner = sequential_runner if workers <= 0 else ray_runner(workers)
    return build_dataset(n, out_dir, config, runner=runner, progress=progress)
