"""Selector `top1`: no user, rank 1 of each list, like fully automatic systems (NLMap). It reads no ground
truth: it sees only the rankings, as a robot without a person would.

`min_score` (off by default): where the best target image scores under it, no image is chosen and the
episode ends at selection with that reason, as a person would say "none of these". Retrieval scores are
not calibrated for absence: on the shipped model the best score of an instruction naming a category the
home lacks overlaps that of a real one (area under the curve about 0.75), so any threshold drops real
instructions too. It is a knob for a user who prefers doing nothing to fetching a look-alike, not a default.
"""

from __future__ import annotations

import math
from typing import Any

from plugins import PluginError
from plugins.roles.selection import SelectionRequest
from plugins.types import Selection


class Top1Selector:
    def __init__(self, config: dict[str, Any]):
        unknown = sorted(set(config) - {"min_score"})
        if unknown:
            raise PluginError(f"selector top1: unknown config {', '.join(unknown)}; known: min_score")
        value = config.get("min_score")
        if value is not None and (isinstance(value, bool) or not isinstance(value, int | float)
                                  or not math.isfinite(value)):
            raise PluginError(f"selector top1: min_score must be a number or null, got {value!r}")
        self.min_score = None if value is None else float(value)

    def select(self, request: SelectionRequest) -> Selection:
        first = {m: (r.image_ids() or [None])[0] for m, r in request.rankings.items()}
        info: dict[str, Any] = {"target_rank": 1, "receptacle_rank": 1}
        target = request.rankings.get("target")
        best = target.items[0].score if target is not None and target.items else None
        if self.min_score is not None and best is not None and best < self.min_score:
            info["reason"] = (f"no image matches the instruction well enough: the best target score "
                              f"{best:.3f} is under min_score {self.min_score:g}")
            return Selection(None, None, info)
        return Selection(first.get("target"), first.get("receptacle"), info)
