"""Selectors that need no person: `oracle` (a simulated user who knows the truth) and `top1` (no user).

`oracle` is how the paper's "with user" numbers are reproduced in batch: it picks, per mode, the
highest-ranked image in the top-K that truly shows the entity (simulator visibility), or none.
`top1` takes rank 1 of each list, like fully automatic systems (NLMap).
"""

from __future__ import annotations

from typing import Any

from plugins import Provided, hookimpl
from plugins.roles.selection import SelectionRequest
from plugins.types import Selection


class OracleSelector:
    def __init__(self, config: dict[str, Any]):
        self.min_pixels = int(config.get("min_visible_pixels", 1))

    def select(self, request: SelectionRequest) -> Selection:
        chosen: dict[str, str | None] = {}
        info: dict[str, Any] = {}
        for mode, entity in (("target", request.target_id), ("receptacle", request.receptacle_id)):
            ids = request.rankings[mode].image_ids()[: request.k]
            hit = next((i for i in ids if request.images[i].shows(entity, self.min_pixels)), None)
            chosen[mode] = hit
            info[f"{mode}_rank"] = ids.index(hit) + 1 if hit is not None else "not in top-K"
        return Selection(chosen["target"], chosen["receptacle"], info)


class Top1Selector:
    def __init__(self, config: dict[str, Any]):
        pass

    def select(self, request: SelectionRequest) -> Selection:
        first = {m: (r.image_ids() or [None])[0] for m, r in request.rankings.items()}
        return Selection(first.get("target"), first.get("receptacle"), {"target_rank": 1, "receptacle_rank": 1})


@hookimpl
def fetchcarry_selectors() -> list[Provided]:
    return [
        Provided("oracle", OracleSelector, "simulated user: best-ranked image in the top-K that shows the "
                 "object (ground-truth visibility)", defaults={"min_visible_pixels": 1}),
        Provided("top1", Top1Selector, "no user: rank 1 of each list"),
    ]
