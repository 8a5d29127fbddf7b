"""Episode state in Redis: batches, episode records, results and an event stream per batch.

Values are JSON only (never pickle). Each key sits under `<prefix>:v<SCHEMA>:`, and `<prefix>:schema` says
which layout a database holds, so an incompatible fetchcarry refuses to touch it.

Concurrency model: whoever runs an episode first *claims* it, which bumps the episode's attempt number.
Every later write of that run carries its attempt number and a Lua script drops it when a newer attempt
exists (a dead driver's straggler, or a duplicated call, can never overwrite a newer run). The result is
written once, by SET-if-absent inside the same script that marks the episode terminal, so a retried or
duplicated attempt never produces a second result.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlsplit, urlunsplit

import redis
from redis.backoff import ExponentialBackoff
from redis.retry import Retry

from orchestrator.episode import SCHEMA, TERMINAL, EpisodeSpec


class StoreError(RuntimeError):
    """Redis cannot be used: unreachable, wrong password, or a database of another schema."""


class StaleAttempt(RuntimeError):
    """This attempt was superseded (a newer claim exists) or the episode already ended."""


@dataclass(frozen=True)
class Attempt:
    batch_id: str
    episode_id: str
    number: int


def redact(url: str) -> str:
    """The URL with any password replaced, for messages and logs."""
    parts = urlsplit(url)
    if parts.password is None:
        return url
    netloc = f"{parts.username or ''}:***@{parts.hostname}" + (f":{parts.port}" if parts.port else "")
    return urlunsplit(parts._replace(netloc=netloc))


# KEYS: episode hash, events stream. ARGV: record json, phase, event json.
_CLAIM = """
local phase = redis.call('HGET', KEYS[1], 'phase')
if not phase then return -2 end
if phase == 'done' or phase == 'failed' then return -1 end
local n = redis.call('HINCRBY', KEYS[1], 'attempt', 1)
redis.call('XADD', KEYS[2], 'MAXLEN', '~', 100000, '*', 'event', ARGV[1])
return n
"""

# KEYS: episode hash, events stream. ARGV: attempt, record json, phase, event json.
_WRITE = """
if redis.call('HGET', KEYS[1], 'attempt') ~= ARGV[1] then return 0 end
local phase = redis.call('HGET', KEYS[1], 'phase')
if phase == 'done' or phase == 'failed' then return 0 end
redis.call('HSET', KEYS[1], 'record', ARGV[2], 'phase', ARGV[3])
redis.call('XADD', KEYS[2], 'MAXLEN', '~', 100000, '*', 'event', ARGV[4])
return 1
"""

# KEYS: episode hash, result key, events stream, counts hash.
# ARGV: attempt, record json, outcome, result json, event json.
_FINISH = """
if redis.call('EXISTS', KEYS[2]) == 1 then return 0 end
if redis.call('HGET', KEYS[1], 'attempt') ~= ARGV[1] then return -1 end
redis.call('SET', KEYS[2], ARGV[4])
redis.call('HSET', KEYS[1], 'record', ARGV[2], 'phase', ARGV[3])
redis.call('HINCRBY', KEYS[4], ARGV[3], 1)
redis.call('XADD', KEYS[3], 'MAXLEN', '~', 100000, '*', 'event', ARGV[5])
return 1
"""


def _dumps(value: Any) -> str:
    return json.dumps(value, separators=(",", ":"), allow_nan=False)


class Store:
    def __init__(self, client: redis.Redis, prefix: str = "fc", url: str = ""):
        self.r = client
        self.url = url
        self.base = prefix
        self.p = f"{prefix}:v{SCHEMA}"
        self._claim = self.r.register_script(_CLAIM)
        self._write = self.r.register_script(_WRITE)
        self._finish = self.r.register_script(_FINISH)

    @classmethod
    def connect(cls, url: str, prefix: str = "fc", retry_s: float = 10.0) -> Store:
        """Connect and check the schema. Brief outages are retried with exponential backoff for about
        `retry_s` seconds per command; beyond that a StoreError says what failed."""
        # Backoff 0.05, 0.1, ... capped at 1 s: five retries take ~1.5 s, each further one 1 s.
        retries = max(1, 5 + int(retry_s - 1.5))
        try:
            client = redis.Redis.from_url(
                url, decode_responses=True, socket_connect_timeout=2, socket_timeout=30,
                retry=Retry(ExponentialBackoff(cap=1.0, base=0.05), 2),
                retry_on_error=[redis.ConnectionError, redis.TimeoutError])
        except ValueError as exc:
            raise StoreError(f"invalid Redis URL {redact(url)!r}: {exc}") from None
        store = cls(client, prefix, url)
        store.guard(store._check_schema)  # a wrong URL fails in well under a second
        client.set_retry(Retry(ExponentialBackoff(cap=1.0, base=0.05), retries))
        return store

    def guard(self, fn, *args, **kwargs):
        """Run a store call, turning connection and auth failures into one-line StoreErrors."""
        try:
            return fn(*args, **kwargs)
        except redis.AuthenticationError as exc:
            raise StoreError(f"Redis at {redact(self.url)} refused the credentials: {exc}") from None
        except redis.ResponseError as exc:
            if "NOAUTH" in str(exc) or "WRONGPASS" in str(exc):
                raise StoreError(f"Redis at {redact(self.url)} needs a valid password: {exc}") from None
            raise
        except (redis.ConnectionError, redis.TimeoutError) as exc:
            raise StoreError(f"cannot reach Redis at {redact(self.url)}: {exc}") from None

    def _check_schema(self) -> None:
        key = f"{self.base}:schema"
        self.r.set(key, SCHEMA, nx=True)
        found = self.r.get(key)
        if found != str(SCHEMA):
            raise StoreError(f"Redis at {redact(self.url)} holds fetchcarry schema {found} under "
                             f"{self.base!r}; this version uses {SCHEMA}")

    # --- keys -------------------------------------------------------------------------------------
    def _batch(self, b: str) -> str:
        return f"{self.p}:batch:{b}"

    def _ep(self, b: str, e: str) -> str:
        return f"{self.p}:ep:{b}:{e}"

    # --- batches ----------------------------------------------------------------------------------
    def create_batch(self, batch_id: str, specs: list[EpisodeSpec], meta: dict[str, Any],
                     records: list[dict[str, Any]]) -> None:
        """Write a batch and all its episodes in one transaction (all or nothing)."""
        ids = [s.episode_id for s in specs]
        if len(set(ids)) != len(ids):
            raise ValueError(f"batch {batch_id}: duplicate episode ids")
        key = self._batch(batch_id)
        now = time.time()

        def txn(pipe: redis.client.Pipeline) -> None:
            if pipe.exists(key):
                raise ValueError(f"batch {batch_id} already exists")
            pipe.multi()
            pipe.hset(key, mapping={"meta": _dumps({**meta, "created": now, "episodes": len(specs)})})
            pipe.zadd(f"{self.p}:batches", {batch_id: now})
            if ids:
                pipe.rpush(f"{key}:episodes", *ids)
            for spec, record in zip(specs, records, strict=True):
                pipe.hset(self._ep(batch_id, spec.episode_id), mapping={
                    "spec": _dumps(spec.to_dict()), "record": _dumps(record),
                    "phase": record["phase"], "attempt": 0})

        self.guard(self.r.transaction, txn, key)

    def batch_ids(self) -> list[str]:
        return self.guard(self.r.zrange, f"{self.p}:batches", 0, -1)

    def batch_meta(self, batch_id: str) -> dict[str, Any]:
        raw = self.guard(self.r.hget, self._batch(batch_id), "meta")
        if raw is None:
            raise KeyError(batch_id)
        return json.loads(raw)

    def episode_ids(self, batch_id: str) -> list[str]:
        return self.guard(self.r.lrange, f"{self._batch(batch_id)}:episodes", 0, -1)

    def counts(self, batch_id: str) -> dict[str, int]:
        """Terminal outcomes so far (done / failed), kept by the finish script: O(1) for progress bars."""
        raw = self.guard(self.r.hgetall, f"{self._batch(batch_id)}:counts")
        return {k: int(v) for k, v in raw.items()}

    def phases(self, batch_id: str) -> dict[str, str]:
        """Current phase of every episode of the batch (one pipelined round trip)."""
        ids = self.episode_ids(batch_id)
        pipe = self.r.pipeline(transaction=False)
        for e in ids:
            pipe.hget(self._ep(batch_id, e), "phase")
        return dict(zip(ids, self.guard(pipe.execute), strict=True))

    # --- episodes ---------------------------------------------------------------------------------
    def spec(self, batch_id: str, episode_id: str) -> EpisodeSpec:
        raw = self.guard(self.r.hget, self._ep(batch_id, episode_id), "spec")
        if raw is None:
            raise KeyError(f"{batch_id}/{episode_id}")
        return EpisodeSpec.from_dict(json.loads(raw))

    def record(self, batch_id: str, episode_id: str) -> dict[str, Any]:
        raw = self.guard(self.r.hget, self._ep(batch_id, episode_id), "record")
        if raw is None:
            raise KeyError(f"{batch_id}/{episode_id}")
        return json.loads(raw)

    def claim(self, batch_id: str, episode_id: str) -> Attempt | None:
        """Start a new attempt; None when the episode has already ended."""
        event = _dumps({"type": "claimed", "episode": episode_id, "t": time.time()})
        n = self.guard(self._claim, keys=[self._ep(batch_id, episode_id), f"{self._batch(batch_id)}:events"],
                       args=[event])
        if n == -2:
            raise KeyError(f"{batch_id}/{episode_id}")
        return None if n == -1 else Attempt(batch_id, episode_id, int(n))

    def write(self, attempt: Attempt, record: dict[str, Any], event: dict[str, Any]) -> None:
        """Store the record of a running attempt (its `phase` is the phase now running)."""
        ok = self.guard(
            self._write, keys=[self._ep(attempt.batch_id, attempt.episode_id),
                               f"{self._batch(attempt.batch_id)}:events"],
            args=[attempt.number, _dumps(record), record["phase"], _dumps({**event, "t": time.time()})])
        if not ok:
            raise StaleAttempt(f"{attempt.batch_id}/{attempt.episode_id} attempt {attempt.number} superseded")

    def finish(self, attempt: Attempt, record: dict[str, Any], result: dict[str, Any]) -> bool:
        """Write the episode's one result and mark it terminal. False if a result already existed."""
        outcome = record["phase"]
        assert outcome in TERMINAL, outcome
        b, e = attempt.batch_id, attempt.episode_id
        event = {"type": "finished", "episode": e, "outcome": outcome, "t": time.time()}
        n = self.guard(self._finish,
                       keys=[self._ep(b, e), f"{self._ep(b, e)}:result", f"{self._batch(b)}:events",
                             f"{self._batch(b)}:counts"],
                       args=[attempt.number, _dumps(record), outcome, _dumps(result), _dumps(event)])
        if n == -1:
            raise StaleAttempt(f"{b}/{e} attempt {attempt.number} superseded")
        return n == 1

    def result(self, batch_id: str, episode_id: str) -> dict[str, Any] | None:
        raw = self.guard(self.r.get, f"{self._ep(batch_id, episode_id)}:result")
        return None if raw is None else json.loads(raw)

    def results(self, batch_id: str) -> list[dict[str, Any]]:
        ids = self.episode_ids(batch_id)
        pipe = self.r.pipeline(transaction=False)
        for e in ids:
            pipe.get(f"{self._ep(batch_id, e)}:result")
        return [json.loads(raw) for raw in self.guard(pipe.execute) if raw is not None]

    def events(self, batch_id: str, after: str | None = None, count: int = 1000) -> list[tuple[str, dict]]:
        """Events of the batch in order; `after` is the last stream id already seen (exclusive)."""
        start = "-" if after is None else f"({after}"
        rows = self.guard(self.r.xrange, f"{self._batch(batch_id)}:events", start, "+", count=count)
        return [(rid, json.loads(fields["event"])) for rid, fields in rows]

    def keys(self) -> list[str]:
        """Every key this store owns (for audits: the security test checks each holds JSON only)."""
        return sorted(self.guard(lambda: list(self.r.scan_iter(match=f"{self.base}:*", count=1000))))
