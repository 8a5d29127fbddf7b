"""Role `phraser`: find the mode phrases, the standardized instruction and the noun phrases of instructions.

A component role: a retriever names its phraser in its config (`phraser`, default `rules`, the offline
rule-based extractor of `retrieval/text.py`) and builds it in its own process with `Registry.create`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

from plugins.markers import hookspec
from plugins.provided import Provided


class Phraser(Protocol):
    version: str  # changes whenever the phrases for the same instruction may change

    def parse_many(self, instructions: Sequence[str]) -> list:
        """One parsed instruction per instruction, in order: an object with `instruction` (cleaned),
        `target_phrase`, `receptacle_phrase`, `standardized` ("carry A to B"), `noun_phrases`, `matched`
        and `phrase(mode)` — `retrieval.text.ParsedInstruction`.

        Batched so a remote extractor can run requests side by side. One instruction that cannot be
        parsed (an endpoint error, a malformed answer) never fails the others: a phraser falls back (and
        says so in `ParsedInstruction.source` / `note`) rather than raise. Raises ValueError only for an
        empty instruction.
        """


@hookspec
def fetchcarry_phrasers() -> list[Provided]:
    """Offer phrase extractors: `Provided(name, factory)` where `factory(config)` returns a `Phraser`."""
