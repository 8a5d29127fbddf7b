"""The one audit of what fetchcarry leaves in Redis, shared by the store and security tests.

"JSON only" means: every value is JSON, except the scalars kept plain by design (phase names, attempt
numbers, counters, ids in lists and sorted sets, timestamps, the UI token), each checked for its own plain
shape. Values are checked exactly as Redis holds them, never re-encoded first: a re-encoded value is
always valid JSON, so such a check could not catch a pickle.
"""

from __future__ import annotations

import json
import math
import re

from orchestrator.episode import PHASES, TERMINAL

PLAIN_ID = re.compile(r"[A-Za-z0-9_.:-]+")
TOKEN = re.compile(r"[A-Za-z0-9_-]{24,}")


def _number(value: str) -> None:
    assert math.isfinite(float(value)), value


def _one_of(*allowed: str):
    def check(value: str) -> None:
        assert value in allowed, value
    return check


def _plain_id(value: str) -> None:
    assert PLAIN_ID.fullmatch(value), value


# Hash fields that are plain by design, and the shape each must have.
PLAIN_FIELDS = {
    "phase": _one_of(*PHASES, *TERMINAL),  # an episode's phase (a Lua script compares it)
    "attempt": lambda v: int(v),  # an episode's attempt number (HINCRBY)
    "state": _one_of("waiting", "answered", "expired"),  # an ask's state
    "channel": _plain_id,  # an ask's selector channel
    "posted": _number,  # an ask's timestamps
    "answered": _number,
}


def audit(store) -> dict[str, int]:
    """Assert that every key of `store` holds JSON or a plain value of the expected shape; return how many
    values of each Redis type were checked (so a caller can tell that a type was there to check)."""
    seen: dict[str, int] = {}
    for key in store.keys():
        kind = store.r.type(key)
        checked = 0
        if kind == "string":
            value = store.r.get(key)
            if key.endswith(":schema"):
                int(value)
            elif key.endswith(":token"):
                assert TOKEN.fullmatch(value), key
            else:
                json.loads(value)
            checked += 1
        elif kind == "hash":
            for field, value in store.r.hgetall(key).items():
                if key.endswith(":counts"):  # outcome -> count (HINCRBY)
                    _one_of(*TERMINAL)(field)
                    int(value)
                elif field in PLAIN_FIELDS:
                    PLAIN_FIELDS[field](value)
                else:
                    json.loads(value)
                checked += 1
        elif kind == "list":
            for value in store.r.lrange(key, 0, -1):
                if key.endswith(":episodes"):  # the batch's episode ids, in order
                    _plain_id(value)
                elif key.endswith(":wake"):  # an ask's wake-up token (BLPOP)
                    assert value == "1", value
                else:
                    json.loads(value)
                checked += 1
        elif kind == "zset":  # members are ids (batches, pending asks), scores timestamps
            for member, score in store.r.zrange(key, 0, -1, withscores=True):
                _plain_id(member)
                assert math.isfinite(score), (key, score)
                checked += 1
        elif kind == "stream":
            for _, fields in store.r.xrange(key):
                assert set(fields) == {"event"}, (key, fields)
                json.loads(fields["event"])
                checked += 1
        else:
            raise AssertionError(f"unexpected Redis type {kind} at {key}")
        seen[kind] = seen.get(kind, 0) + checked
    return seen
