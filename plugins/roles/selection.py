"""Role `selector`: the user (real or simulated) picks the target and receptacle images from the top-K.

Ground truth reaches only selectors that declare they read it (`Provided(..., ground_truth=True)`, e.g.
`oracle`, a simulated user): the runner sends every other selector (a person's UI, an automatic choice) the
request `without_ground_truth()`, and the selection host refuses a request that breaks this.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Protocol

from plugins.markers import hookspec
from plugins.provided import Provided
from plugins.types import MODES, ImageRecord, Ranking, Selection


@dataclass(frozen=True)
class SelectionRequest:
    """Everything a selector may show or use. `images` holds the records of the ranked images.

    `target_id` / `receptacle_id` and the images' `visible` / `bbox` are ground truth: set only for a
    selector whose entry declares `ground_truth` (a simulated user such as `oracle`); None and empty for
    every other one, and None for an episode without ids whatever the selector."""

    batch_id: str
    episode_id: str
    instruction: str
    rankings: dict[str, Ranking]
    images: dict[str, ImageRecord]
    target_id: str | None
    receptacle_id: str | None
    k: int
    extra: dict[str, Any] = field(default_factory=dict)

    def without_ground_truth(self) -> SelectionRequest:
        """The request as a person or an automatic selector may see it: no ids, no visibility or boxes."""
        return dataclasses.replace(self, target_id=None, receptacle_id=None,
                                   images={i: im.without_ground_truth() for i, im in self.images.items()})

    def has_ground_truth(self) -> bool:
        return self.target_id is not None or self.receptacle_id is not None or any(
            im.visible or im.bbox for im in self.images.values())

    def to_dict(self) -> dict[str, Any]:
        return {
            "batch_id": self.batch_id,
            "episode_id": self.episode_id,
            "instruction": self.instruction,
            "rankings": {m: r.to_dict() for m, r in self.rankings.items()},
            "images": {i: im.to_dict() for i, im in self.images.items()},
            "target_id": self.target_id,
            "receptacle_id": self.receptacle_id,
            "k": self.k,
            "extra": self.extra,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SelectionRequest:
        return cls(
            batch_id=d["batch_id"],
            episode_id=d["episode_id"],
            instruction=d["instruction"],
            rankings={m: Ranking.from_dict(r) for m, r in d["rankings"].items() if m in MODES},
            images={i: ImageRecord.from_dict(im) for i, im in d["images"].items()},
            target_id=d.get("target_id"),
            receptacle_id=d.get("receptacle_id"),
            k=int(d["k"]),
            extra=d.get("extra", {}),
        )


class Selector(Protocol):
    def select(self, request: SelectionRequest) -> Selection:
        """Return the chosen image id per mode, or None where no shown image is right.

        The chosen ids must come from the request's rankings. A selector that waits for a person must
        give up after its configured timeout by raising `SelectionTimeout`.
        """


class SelectionTimeout(TimeoutError):
    """No choice arrived in time."""


@hookspec
def fetchcarry_selectors() -> list[Provided]:
    """Offer selectors: `Provided(name, factory)` where `factory(config)` returns a `Selector`."""
