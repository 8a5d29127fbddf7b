"""Role `retriever`: rank a world's exploration images for an instruction, once per mode."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

from plugins.markers import hookspec
from plugins.provided import Provided
from plugins.types import ImageRecord, Query, Ranking


class Retriever(Protocol):
    def rank(self, queries: Sequence[Query], images: Sequence[ImageRecord], k: int) -> list[Ranking]:
        """Return one `Ranking` per query, in query order, each the best `k` images (fewer if there are
        fewer images), best first, with finite scores.

        Queries come batched (an instruction's two modes, or many instructions over one gallery) so a
        model can encode the gallery once. Must not read `ImageRecord.visible` (that is ground truth).
        Raises `RetrievalError` for input it cannot rank (empty instruction, no images, bad features).
        """


class RetrievalError(ValueError):
    """The query or gallery cannot be ranked."""


@hookspec
def fetchcarry_retrievers() -> list[Provided]:
    """Offer retrievers: `Provided(name, factory)` where `factory(config)` returns a `Retriever`."""
