"""Role `verifier`: the Dense Labeler's check of a candidate image — does it show the query's entity?

A component role: `fetchcarry train relaxformer --unlabeled labeler --labeler-verifier NAME` (and
`retrieval.labeler.label_split`) builds it. A verifier sees the retriever's top-k candidates of each query
and accepts the ones that show the mode's entity; accepted images become unlabeled positives for training.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from plugins.markers import hookspec
from plugins.provided import Provided
from plugins.types import ImageRecord, Mode


@dataclass(frozen=True)
class Candidate:
    """One (query, image) pair to check. `instruction` is the dataset's instruction record (it holds
    ground truth: only verifiers named `oracle-*` may read its image lists); `image.path` is absolute and
    `image.visible` / `image.bbox` are empty."""

    instruction: Any
    mode: Mode
    phrase: str
    image: ImageRecord
    score: float


@dataclass(frozen=True)
class Verdict:
    """`accepted`, or why the candidate could not be judged (`error`; then it is not accepted)."""

    accepted: bool
    error: str = ""


class Verifier(Protocol):
    version: str

    def calibrate(self, retriever: Any, dataset: Any, split: str) -> None:
        """Prepare for one dataset split, with the retriever that ranks the candidates (a verifier that
        needs nothing does nothing). Raises ValueError when the split cannot calibrate it."""

    def verify(self, candidates: Sequence[Candidate]) -> list[Verdict]:
        """One `Verdict` per candidate, in order; one candidate's failure is its own `Verdict.error`, never
        an exception for the batch."""


@hookspec
def fetchcarry_verifiers() -> list[Provided]:
    """Offer Dense Labeler verifiers: `Provided(name, factory)` where `factory(config)` returns a `Verifier`."""
