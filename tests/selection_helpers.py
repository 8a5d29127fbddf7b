"""Running a batch in a background thread while a test plays the person."""

from __future__ import annotations

import threading

from orchestrator.batch import create_batch
from orchestrator.runner import BatchRunner, RunConfig
from plugins import Registry


class BackgroundBatch:
    def __init__(self, store, specs, work_dir, workers=1):
        self.store = store
        self.batch_id = create_batch(store, Registry(), specs, {})
        self.counts = None
        self.runner = BatchRunner(store, self.batch_id, RunConfig(work_dir=work_dir, workers=workers))
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        self.counts = self.runner.run()

    def join(self, timeout=120):
        self.thread.join(timeout)
        assert not self.thread.is_alive(), "batch did not finish"
        return self.counts
