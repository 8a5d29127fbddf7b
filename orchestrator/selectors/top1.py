"""Selector `top1`: no user, rank 1 of each list, like fully automatic systems (NLMap). It reads no ground
truth: it sees only the rankings, as a robot without a person would."""

from __future__ import annotations

from typing import Any

from plugins.roles.selection import SelectionRequest
from plugins.types import Selection


class Top1Selector:
    def __init__(self, config: dict[str, Any]):
        pass

    def select(self, request: SelectionRequest) -> Selection:
        first = {m: (r.image_ids() or [None])[0] for m, r in request.rankings.items()}
        return Selection(first.get("target"), first.get("receptacle"), {"target_rank": 1, "receptacle_rank": 1})
