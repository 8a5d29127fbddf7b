"""`dataset features`: fill a dataset's feature cache over Ray workers, one world per task.

Why: image features (one EfficientNet-Lite0 pass per image plus mask pooling) are the main cost of
training and evaluation, and one torch process barely uses a second core here (NOTES: 18 vs 19 images/s);
a second process does. Each worker is an actor holding one `Featurizer` (weights loaded once); a world is
the unit of work. The cache is keyed by content and encoder version and written file by file atomically,
so a killed build resumes where it stopped (already cached images cost a hash) and `train relaxformer` /
`eval retrieval` later find every image cached. `workers=0` runs in this process. On a cluster
(`--ray-address`) the extractors are spread over the nodes; the dataset and the cache must be the same
folders on every node (a shared file system), which is also what makes resuming independent of the node.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

PROJECT_ROOT = str(Path(__file__).resolve().parent.parent)


class _Extractor:
    """One featurizer per actor; `world` is idempotent (cached images are served from the cache)."""

    def __init__(self, spec: dict[str, Any], cache: str, threads: int = 1):
        import torch

        from retrieval.features import FeatureSpec, Featurizer

        torch.set_num_threads(threads)
        self.featurizer = Featurizer(FeatureSpec.from_dict({**spec, "threads": threads}), cache=cache)

    def world(self, dataset: str, world_id: str) -> dict[str, Any]:
        from retrieval.data import Dataset
        from retrieval.packs import world_features

        t0 = time.perf_counter()
        world = Dataset(dataset).world(world_id)
        records = list(world.images)
        cache = self.featurizer.cache
        hits, misses = cache.hits, cache.misses
        packed = cache.pack_hits
        world_features(self.featurizer, world)  # also writes the world's pack for fast training loads
        cached = len(records) if cache.pack_hits > packed else cache.hits - hits
        return {"world_id": world_id, "images": len(records), "computed": cache.misses - misses,
                "cached": cached, "seconds": time.perf_counter() - t0}


def extract(dataset: str | Path, world_ids: list[str], spec: dict[str, Any], cache: str | Path, workers: int,
            address: str | None = None) -> Iterator[dict[str, Any]]:
    """Per-world summaries as worlds finish."""
    if workers <= 0:
        one = _Extractor(spec, str(cache), threads=max(1, os.cpu_count() or 1))
        for wid in world_ids:
            yield one.world(str(dataset), wid)
        return
    import ray

    from orchestrator.cluster import project_on_pythonpath, ray_session, spread_options, worker_shares

    project_on_pythonpath(PROJECT_ROOT)
    with ray_session(num_cpus=None, address=address):
        share, threads = worker_shares(workers)
        # a node that dies takes its extractors: each restarts on another node and its world is retried
        actor = ray.remote(num_cpus=share, max_restarts=1, max_task_retries=2, **spread_options())(_Extractor)
        actors = [actor.remote(spec, str(cache), threads) for _ in range(min(workers, len(world_ids)))]
        queue, pending = list(world_ids), {}
        while queue or pending:
            for a in actors:
                if queue and a not in pending.values():
                    pending[a.world.remote(str(dataset), queue.pop(0))] = a
            done, _ = ray.wait(list(pending), num_returns=1)
            pending.pop(done[0])
            yield ray.get(done[0])


def run(dataset: str | Path, world_ids: list[str], spec: dict[str, Any], cache: str | Path, workers: int,
        progress: Callable[[dict[str, Any]], None] | None = None, address: str | None = None) -> dict[str, Any]:
    """Extract every world; totals and images per second."""
    t0 = time.perf_counter()
    totals = {"worlds": 0, "images": 0, "computed": 0, "cached": 0}
    for summary in extract(dataset, world_ids, spec, cache, workers, address):
        totals["worlds"] += 1
        for k in ("images", "computed", "cached"):
            totals[k] += summary[k]
        if progress:
            progress(summary)
    seconds = time.perf_counter() - t0
    return {**totals, "seconds": seconds, "computed_per_second": totals["computed"] / seconds if seconds else 0.0}
