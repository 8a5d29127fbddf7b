"""Asking a person to choose, through Redis: how the `terminal` and `web` selectors reach a human.

The selector (inside the selection host) posts the SelectionRequest as an *ask* and blocks on a Redis
list; a UI process (`fetchcarry answer` in a terminal, `fetchcarry serve` in a browser) lists the
pending asks of its channel and records the person's choice, which wakes the selector at once (BLPOP).
The first choice wins (a Lua script moves the ask from waiting to answered exactly once); a repeated
choice is acknowledged, a different second one refused, a late one (after the selector's timeout)
answered as expired. Each batch has a random token that the web UI demands with every request.
"""

from __future__ import annotations

import json
import secrets
import time
from dataclasses import dataclass
from typing import Any

from orchestrator.store import Store

_ANSWER = """
local state = redis.call('HGET', KEYS[1], 'state')
if not state then return 'missing' end
if state ~= 'waiting' then return state end
redis.call('HSET', KEYS[1], 'state', 'answered', 'choice', ARGV[1], 'answered', ARGV[2])
redis.call('ZREM', KEYS[2], ARGV[3])
redis.call('DEL', KEYS[3])
redis.call('LPUSH', KEYS[3], '1')
redis.call('EXPIRE', KEYS[3], 3600)
return 'ok'
"""

_EXPIRE = """
if redis.call('HGET', KEYS[1], 'state') ~= 'waiting' then return 0 end
redis.call('HSET', KEYS[1], 'state', 'expired')
redis.call('ZREM', KEYS[2], ARGV[1])
return 1
"""


class AskError(ValueError):
    """A choice that cannot be recorded (unknown ask, image not offered, conflicting second choice)."""


@dataclass(frozen=True)
class Answer:
    status: str  # "recorded", "already recorded", "conflict", "expired", "missing"
    choice: dict[str, Any] | None = None


_attached: tuple[str, str] | None = None  # (url, prefix) of the store this process's selectors use


def attach_store(url: str, prefix: str) -> None:
    """Name the store that person selectors in this process post their asks to (the selection host does,
    with its batch's store)."""
    global _attached
    _attached = (url, prefix)


def attached_asks() -> Asks | None:
    """Asks on the store named by `attach_store`, connected now; None when none was attached."""
    return None if _attached is None else Asks(Store.connect(*_attached))


class Asks:
    def __init__(self, store: Store):
        self.store = store
        self.r = store.r
        self._answer = self.r.register_script(_ANSWER)
        self._expire = self.r.register_script(_EXPIRE)

    def _key(self, batch_id: str, episode_id: str = "") -> str:
        return f"{self.store.p}:ask:{batch_id}" + (f":{episode_id}" if episode_id else "")

    def token(self, batch_id: str) -> str:
        """The batch's UI token, created on first use."""
        key = f"{self._key(batch_id)}:token"
        self.r.set(key, secrets.token_urlsafe(24), nx=True)
        return self.r.get(key)

    def post(self, channel: str, request: dict[str, Any]) -> dict[str, Any] | None:
        """Post an ask; returns the earlier choice when a retried attempt asks again after an answer."""
        b, e = request["batch_id"], request["episode_id"]
        key = self._key(b, e)
        state = self.r.hget(key, "state")
        if state == "answered":
            return json.loads(self.r.hget(key, "choice"))
        if state != "waiting":
            self.r.delete(f"{key}:wake")
            self.r.hset(key, mapping={"request": json.dumps(request), "channel": channel, "state": "waiting",
                                      "posted": time.time()})
            self.r.zadd(f"{self._key(b)}:pending", {e: time.time()})
        self.token(b)
        return None

    def wait(self, batch_id: str, episode_id: str, timeout_s: float) -> dict[str, Any] | None:
        """Block until answered (returns the choice) or `timeout_s` passes (marks the ask expired, None)."""
        key = self._key(batch_id, episode_id)
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if self.r.hget(key, "state") == "answered":
                return json.loads(self.r.hget(key, "choice"))
            if left <= 0:
                break
            self.r.blpop([f"{key}:wake"], timeout=max(0.01, min(left, 5.0)))
        if self._expire(keys=[key, f"{self._key(batch_id)}:pending"], args=[episode_id]):
            return None
        return json.loads(self.r.hget(key, "choice"))  # answered in the last instant

    def pending(self, batch_id: str, channel: str) -> list[dict[str, Any]]:
        """Waiting asks of a channel, oldest first, each {"episode_id", "posted", "request"}."""
        out = []
        for e in self.r.zrange(f"{self._key(batch_id)}:pending", 0, -1):
            fields = self.r.hgetall(self._key(batch_id, e))
            if fields.get("state") == "waiting" and fields.get("channel") == channel:
                out.append({"episode_id": e, "posted": float(fields["posted"]),
                            "request": json.loads(fields["request"])})
        return out

    def pending_count(self, batch_id: str) -> int:
        return self.r.zcard(f"{self._key(batch_id)}:pending")

    def get(self, batch_id: str, episode_id: str) -> dict[str, Any] | None:
        fields = self.r.hgetall(self._key(batch_id, episode_id))
        if not fields:
            return None
        return {"state": fields["state"], "channel": fields["channel"], "posted": float(fields["posted"]),
                "request": json.loads(fields["request"]),
                "choice": json.loads(fields["choice"]) if "choice" in fields else None}

    def answer(self, batch_id: str, episode_id: str, target: str | None, receptacle: str | None) -> Answer:
        """Record a person's choice (None = "none of these"); checks the images were offered."""
        ask = self.get(batch_id, episode_id)
        if ask is None:
            return Answer("missing")
        for mode, chosen in (("target", target), ("receptacle", receptacle)):
            offered = [i for i, _ in ask["request"]["rankings"][mode]["items"]]
            if chosen is not None and chosen not in offered:
                raise AskError(f"image {chosen!r} was not offered as a {mode}")
        choice = {"target": target, "receptacle": receptacle,
                  "person_s": round(time.time() - ask["posted"], 3)}
        key = self._key(batch_id, episode_id)
        status = self._answer(keys=[key, f"{self._key(batch_id)}:pending", f"{key}:wake"],
                              args=[json.dumps(choice), time.time(), episode_id])
        if status == "ok":
            return Answer("recorded", choice)
        if status == "answered":
            earlier = json.loads(self.r.hget(key, "choice"))
            same = (earlier["target"], earlier["receptacle"]) == (target, receptacle)
            return Answer("already recorded" if same else "conflict", earlier)
        return Answer(status)
