"""Peak resident memory of each process kind while a benchmark runs: a thread samples this driver and all
its descendants (its own Ray cluster and Redis server only) and groups them by what they are."""

from __future__ import annotations

import os
import threading

import psutil

KINDS = (("ray::WorldHost", "world host"), ("ray::RetrievalHost", "retrieval host"),
         ("ray::SelectionHost", "selection host"), ("raylet", "Ray raylet"), ("gcs_server", "Ray GCS"),
         ("valkey-server", "embedded Redis"))


def _kind(proc: psutil.Process) -> str | None:
    try:
        text = " ".join(proc.cmdline()[:2]) or proc.name()
    except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
        return None
    return next((label for marker, label in KINDS if marker in text), None)


class PeakMemory:
    """`with PeakMemory() as peak: ...` then `peak.mib` maps a process kind to its largest RSS (MiB)."""

    def __init__(self, every_s: float = 0.25):
        self.every_s = every_s
        self.mib: dict[str, float] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def _sample(self) -> None:
        me = psutil.Process(os.getpid())
        seen = [(me, "driver")]
        for child in me.children(recursive=True):
            kind = _kind(child)
            if kind:
                seen.append((child, kind))
        for proc, kind in seen:
            try:
                rss = proc.memory_info().rss / 2**20
            except (psutil.NoSuchProcess, psutil.AccessDenied):
                continue
            self.mib[kind] = max(self.mib.get(kind, 0.0), rss)

    def _loop(self) -> None:
        while not self._stop.wait(self.every_s):
            self._sample()

    def __enter__(self) -> PeakMemory:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
