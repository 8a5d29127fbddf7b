"""Role `segmenter`: cut an exploration image into class- and identity-agnostic segments.

A segmenter is not chosen per episode: the retriever that uses it names it in its own config (its
features were computed with it), and builds it inside its own process with `Registry.create`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

from plugins.markers import hookspec
from plugins.provided import Provided
from plugins.types import ImageRecord

if TYPE_CHECKING:  # the contracts package stays free of numpy at import time
    import numpy as np


class Segmenter(Protocol):
    version: str  # changes whenever the output for the same input may change (feature caches key on it)

    def segment(self, rgb: np.ndarray, depth: np.ndarray | None, record: ImageRecord) -> np.ndarray:
        """Label the pixels of one image: `rgb` uint8 H×W×3, `depth` uint16 H×W in millimetres
        (0 = nothing) or None where the image has no depth, `record` the image's record.

        Returns int32 H×W: 0 = background / unsegmented, 1..N = segments. Labels carry no identity and no
        class: their order is a function of the segment geometry only (e.g. by top-left pixel), so the
        same object gets different labels in different images. Must not read `record.visible` or
        `record.bbox`. Raises `SegmentationError` for input it cannot segment.
        """


class SegmentationError(ValueError):
    """The image cannot be segmented (wrong shape or dtype, missing depth or mask file)."""


@hookspec
def fetchcarry_segmenters() -> list[Provided]:
    """Offer segmenters: `Provided(name, factory)` where `factory(config)` returns a `Segmenter`."""
