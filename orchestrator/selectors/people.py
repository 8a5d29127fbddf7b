"""Selectors that ask a person: `terminal` (answered with `fetchcarry answer BATCH`) and `web` (answered
in the browser page of `fetchcarry serve BATCH`). Both post the request as an ask in the batch's store
(orchestrator/asks.py) and wait, bounded by `timeout_s`, for the choice.

The selection host receives the batch's store from the runner (as a constructor argument, never through
the environment: its URL may hold a password) and attaches it (`orchestrator.asks.attach_store`), so the
person's UI and the waiting selector meet there.
"""

from __future__ import annotations

from typing import Any

from plugins import Provided, hookimpl
from plugins.roles.selection import SelectionRequest, SelectionTimeout
from plugins.types import Selection


class PersonSelector:
    channel = ""

    def __init__(self, config: dict[str, Any]):
        self.timeout_s = float(config.get("timeout_s", 300))
        if not self.timeout_s > 0:
            raise ValueError(f"timeout_s must be positive, got {self.timeout_s}")
        self._asks = None

    def _open(self):
        if self._asks is None:
            from orchestrator.asks import attached_asks

            self._asks = attached_asks()
            if self._asks is None:
                raise RuntimeError(f"the {self.channel} selector needs the batch's store (the batch runner "
                                   "gives it to the selection host)")
        return self._asks

    def select(self, request: SelectionRequest) -> Selection:
        asks = self._open()
        choice = asks.post(self.channel, request.to_dict())
        if choice is None:
            choice = asks.wait(request.batch_id, request.episode_id, self.timeout_s)
        if choice is None:
            raise SelectionTimeout(f"no choice from a person within {self.timeout_s:g} s")
        info = {"person_s": choice["person_s"], "channel": self.channel}
        for mode in ("target", "receptacle"):
            ids = request.rankings[mode].image_ids()
            info[f"{mode}_rank"] = ids.index(choice[mode]) + 1 if choice[mode] in ids else "none"
        return Selection(choice["target"], choice["receptacle"], info)


class TerminalSelector(PersonSelector):
    channel = "terminal"


class WebSelector(PersonSelector):
    channel = "web"


@hookimpl
def fetchcarry_selectors() -> list[Provided]:
    return [
        Provided("terminal", TerminalSelector, "a person answers in a terminal (`fetchcarry answer BATCH`)",
                 defaults={"timeout_s": 300}),
        Provided("web", WebSelector, "a person clicks in a browser (`fetchcarry serve BATCH`)",
                 defaults={"timeout_s": 300}),
    ]
