"""Selectors that need no person, registered here: `oracle` (a simulated user who knows the truth; its code
is in orchestrator/selectors/oracle.py, apart from everything that reads no ground truth) and `top1` (no
user: rank 1 of each list, like fully automatic systems such as NLMap; orchestrator/selectors/top1.py).

Only `oracle` declares that it reads ground truth (`ground_truth=True`): it alone is sent the episode's ids
and the images' visibility (plugins/roles/selection.py).
"""

from __future__ import annotations

from typing import Any

from plugins import Provided, hookimpl


def _oracle(config: dict[str, Any]):
    from orchestrator.selectors.oracle import OracleSelector

    return OracleSelector(config)


def _top1(config: dict[str, Any]):
    from orchestrator.selectors.top1 import Top1Selector

    return Top1Selector(config)


@hookimpl
def fetchcarry_selectors() -> list[Provided]:
    return [
        Provided("oracle", _oracle, "simulated user: best-ranked image in the top-K that shows the "
                 "object (ground-truth visibility)", defaults={"min_visible_pixels": 1}, ground_truth=True),
        Provided("top1", _top1, "no user: rank 1 of each list (none where the best target score is under "
                 "min_score, if set)", defaults={"min_score": None}),
    ]
