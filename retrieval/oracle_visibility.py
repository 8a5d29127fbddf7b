"""Verifier `oracle-visibility`: a simulated annotator for the Dense Labeler (retrieval/labeler.py) that
reads the simulator's visibility (each instruction's ground-truth image lists); an upper bound. Kept apart
from the verifiers that read no ground truth.
"""

from __future__ import annotations

from collections.abc import Sequence

from plugins.roles.retrieval import Retriever
from plugins.roles.verification import Candidate, Verdict
from plugins.types import ImageRecord, Mode
from retrieval.data import Dataset, Instruction


def visibility_verifier(instruction: Instruction, mode: Mode, image: ImageRecord, score: float = 0.0) -> bool:
    """Oracle: a simulated annotator that accepts an image iff the simulator says the mode's entity is
    visible in it (the instruction's ground-truth image list)."""
    return image.image_id in instruction.images(mode)


class OracleVisibilityVerifier:
    """The `oracle-visibility` verifier plugin (`visibility_verifier`): an upper bound, reads ground truth."""

    version = "oracle-visibility-1"

    def calibrate(self, retriever: Retriever, dataset: Dataset, split: str) -> None:
        """Needs nothing."""

    def verify(self, candidates: Sequence[Candidate]) -> list[Verdict]:
        return [Verdict(visibility_verifier(c.instruction, c.mode, c.image)) for c in candidates]
