"""Role `captioner`: one caption per numbered mark of a set-of-mark overlay (the paper's dense captions).

A component role: the `captions` image stream (`retrieval/encoders/captions.py`) names its captioner in
the feature spec (`FeatureSpec.captions`), paints each image's segments with numbered marks 1..N and asks
the captioner for N captions, which the project's text encoder embeds into region caption tokens.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from plugins.markers import hookspec
from plugins.provided import Provided

if TYPE_CHECKING:  # the contracts package stays free of numpy at import time
    import numpy as np


@dataclass(frozen=True)
class Captions:
    """The captions of one overlay, mark k's at index k − 1, or why there are none (`error`)."""

    texts: tuple[str, ...] = ()
    error: str = ""


class Captioner(Protocol):
    version: str  # changes whenever the captions for the same overlay may change (model, prompt)

    def caption(self, overlays: Sequence[tuple[np.ndarray, int]]) -> list[Captions]:
        """For each (overlay uint8 H×W×3 with marks 1..n drawn on it, n), exactly n captions, in order.
        One overlay's failure is its own `Captions.error`, never an exception for the batch."""


@hookspec
def fetchcarry_captioners() -> list[Provided]:
    """Offer region captioners: `Provided(name, factory)` where `factory(config)` returns a `Captioner`."""
