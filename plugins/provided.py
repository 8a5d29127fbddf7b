"""What a plugin hands back from a registration hook: a named factory for one role."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class Provided:
    """One implementation a plugin offers for a role.

    `factory(config)` builds the implementation from a JSON-able config dict. Factories rather than
    instances, because implementations are built inside each Ray actor (plugin managers and most
    implementations do not pickle) and may be costly (models, simulators).

    `ground_truth`: the implementation reads simulator ground truth, as a simulated user or an oracle
    skill does. The runner gives a selector the episode's target and receptacle ids and the images'
    visibility only when its entry says so (plugins/roles/selection.py), and an episode without ids
    (unscored) cannot use such a selector; the world host gives a skill or mapper the World only when its
    entry says so, else a `RobotView` (plugins/roles/skills.py).
    """

    name: str
    factory: Callable[[dict[str, Any]], Any]
    description: str = ""
    version: str | None = None  # None: the version of the distribution that registered the plugin
    defaults: dict[str, Any] = field(default_factory=dict)
    required: tuple[str, ...] = ()  # config keys a user must give (checked before a batch starts)
    ground_truth: bool = False
