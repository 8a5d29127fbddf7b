"""Role `selector`: the user (real or simulated) picks the target and receptacle images from the top-K."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

from plugins.markers import hookspec
from plugins.provided import Provided
from plugins.types import MODES, ImageRecord, Ranking, Selection


@dataclass(frozen=True)
class SelectionRequest:
    """Everything a selector may show or use. `target_id` / `receptacle_id` are ground truth: only
    simulated users (e.g. `oracle`) may look at them; `images` holds the records of the ranked images."""

    batch_id: str
    episode_id: str
    instruction: str
    rankings: dict[str, Ranking]
    images: dict[str, ImageRecord]
    target_id: str
    receptacle_id: str
    k: int
    extra: dict[str, Any] = field(default_factory=dict)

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
            target_id=d["target_id"],
            receptacle_id=d["receptacle_id"],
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
