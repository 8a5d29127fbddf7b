"""Rule-based, offline phrase extraction for fetch-and-carry instructions.

RelaX-Former's text side uses, besides the raw instruction, the phrase of the current mode (the target
object or the receptacle), a standardized instruction ("Carry A to B") and the noun phrases. Ranking with
the whole instruction instead of the mode's phrase lets the receptacle pull a target ranking off (≈0.25 of
R@5 in the feasibility notes), so this module extracts them with rules that cover the sentence shapes our
instruction generators and people use:

- one clause:   "Bring X to Y", "Move X onto Y", "Put X on Y", "Place X inside Y", "Take X over to Y"
- two clauses:  "Take X and put it on Y", "Grab X, then leave it on Y", "Pick up X and place it in Y"
- passive:      "X should go on Y", "X needs to be put in Y"
- wishes:       "I need X on Y"
- with politeness around them: "Could you ...?", "Please ...", "I want you to ...", "Go get ...",
  "... for me".

Lowercased output. When no rule applies, `parse` still returns: the whole (cleaned) instruction as the
target phrase, an empty receptacle phrase and `matched=False`, so callers can fall back explicitly.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from plugins.types import MODES, Mode

_LEAD = re.compile(
    r"^(?:(?:please|kindly|hey|hi|ok|okay|robot|now|so)\b[,\s]*"
    r"|(?:could|can|would|will) you(?: please| kindly)?\s+"
    r"|i (?:want|need|would like|'d like)(?: you)? to\s+"
    r"|(?:go|come)(?: and)?\s+(?=(?:get|grab|fetch|bring|take|pick)\b)"
    r"|i'd like you to\s+)+"
)
_TRAIL = re.compile(r"(?:[,\s]+(?:please|for me|thanks|thank you|if you can|if possible|now))+$")
_VERB1 = (r"i need|i want|i would like|i'd like|"
          r"pick up|pick|bring|take|carry|move|put|place|grab|get|fetch|transfer|set|drop|deliver|relocate|"
          r"leave|lay|shift|return|position|stick|toss|throw|store|stash|hand")
_VERB2 = (r"put|place|set|leave|drop|bring|take|carry|move|lay|stick|deliver|position|store|stash|keep|rest|"
          r"deposit|return|toss|throw")
_PRONOUN = r"(?:it|them|that|this|those|these|the object|the item|the thing)"
_PARTICLE = r"(?:\s+(?:down|away|back|over|up))?"
# Destination markers: "strong" ones ("to", "onto") almost always start the receptacle; "placement" ones
# ("on", "in") may also belong to the target's description, so the last one wins; "relational" ones only
# as a last resort ("put the mug next to the sink").
_COMPOUND_TO = r"(?:(?:next|close|adjacent|up|closer|near)\s+to|to the (?:left|right) of)"
_STRONG = r"(?:onto|into|on to|in to|towards|toward|to)"
_PLACEMENT = r"(?:on top of|on|in|inside of|inside|within|atop|upon)"
_RELATIONAL = r"(?:next to|beside|near|by|under|underneath|below|behind|in front of|at|over|close to)"
_COMPOUND_TO, _STRONG, _PLACEMENT, _RELATIONAL = (
    p.replace(" ", r"\s+") for p in (_COMPOUND_TO, _STRONG, _PLACEMENT, _RELATIONAL))  # any spacing
_ANY_PREP = rf"(?:{_STRONG}|{_PLACEMENT}|{_RELATIONAL})"
_NOT_A_RECEPTACLE = re.compile(
    r"^(?:the\s+)?(?:(?:top|bottom)(?:\s+of\b|$)|left|right|middle|center|centre|corner|side|"
    r"(?:living |dining |bed|bath|laundry |guest )?room|kitchen|bedroom|bathroom|hallway|hall|office|"
    r"study|garage|house|home)\b"
)

_TWO_CLAUSE = re.compile(
    rf"^(?:{_VERB1})\s+(?P<x>.+?){_PARTICLE}\s*,?\s+(?:and\s+(?:then\s+)?|then\s+)"
    rf"(?:{_VERB2})\s+{_PRONOUN}{_PARTICLE}\s+(?P<prep>{_ANY_PREP})\s+(?P<y>.+)$"
)
_ONE_CLAUSE = re.compile(rf"^(?:{_VERB1})\s+(?P<rest>.+)$")
_PASSIVE = re.compile(
    rf"^(?P<x>.+?)\s+(?:should|must|needs to|has to|need to|have to|ought to)\s+"
    rf"(?:go|be (?:put|placed|moved|brought|taken|carried|set|left)){_PARTICLE}\s+"
    rf"(?P<prep>{_ANY_PREP})\s+(?P<y>.+)$"
)
_NP_SPLIT = re.compile(
    rf"\s+(?:and\s+)?(?:(?:that|which) (?:is|are|sits|stands|lies)\s+)?"
    rf"(?:{_COMPOUND_TO}|{_ANY_PREP}|from|of|with|that is|which is|near)\s+|\s+and\s+"
)
_STRIP_X = re.compile(r"(?:\s+(?:down|away|back|over|up|out))+$")
_STRIP_Y = re.compile(r"^(?:the top of|top of|the inside of)\s+")


@dataclass(frozen=True)
class ParsedInstruction:
    """What the text side needs from one instruction."""

    instruction: str
    target_phrase: str
    receptacle_phrase: str
    standardized: str
    noun_phrases: tuple[str, ...] = field(default_factory=tuple)
    matched: bool = True

    def phrase(self, mode: Mode) -> str:
        """The mode-specific phrase, falling back to the whole instruction when that phrase is empty."""
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}")
        phrase = self.target_phrase if mode == "target" else self.receptacle_phrase
        return phrase or self.instruction


def clean(instruction: str) -> str:
    """Lowercase, single spaces, no end punctuation, no politeness around the command."""
    text = " ".join(instruction.strip().lower().replace("’", "'").split())
    text = text.rstrip(" .!?;")
    for _ in range(3):
        text = _TRAIL.sub("", _LEAD.sub("", text)).strip(" ,.!?")
    return text


def _spans(pattern: str, text: str) -> list[re.Match]:
    return list(re.finditer(rf"\s+(?P<prep>{pattern})\s+", text))


def _split_destination(rest: str) -> tuple[str, str] | None:
    """Split "X <prep> Y" into (X, Y) by the rules in the module docstring."""
    compound = [m.span() for m in re.finditer(rf"\s+{_COMPOUND_TO}\s+", rest)]

    def inside_compound(m: re.Match) -> bool:
        return any(a <= m.start() < b for a, b in compound)

    strong = [m for m in _spans(_STRONG, rest) if not inside_compound(m) and m.start() > 0]
    if strong:
        m = strong[0]
        return rest[:m.start()], rest[m.end():]
    placement = [m for m in _spans(_PLACEMENT, rest)
                 if m.start() > 0 and not _NOT_A_RECEPTACLE.match(rest[m.end():])]
    if placement:
        m = placement[-1]
        return rest[:m.start()], rest[m.end():]
    relational = [m for m in _spans(_RELATIONAL, rest) if m.start() > 0]
    if relational:
        m = relational[0]
        return rest[:m.start()], rest[m.end():]
    return None


def noun_phrases(phrase: str) -> list[str]:
    """Noun phrases of a phrase, split at prepositions and relative clauses: "the red mug on the wooden
    table" → ["the red mug", "the wooden table"]."""
    parts = [p.strip(" ,") for p in _NP_SPLIT.split(f" {phrase} ".replace(" ", "  "))]
    out = []
    for p in (" ".join(x.split()) for x in parts):
        p = _STRIP_Y.sub("", p)
        if p and p not in out and not re.fullmatch(r"(?:it|them|the|a|an|and|top|front)", p):
            out.append(p)
    return out


def standardize(target: str, receptacle: str) -> str:
    """The canonical instruction RelaX-Former adds to the text side."""
    return f"carry {target} to {receptacle}" if receptacle else f"carry {target}"


def parse(instruction: str) -> ParsedInstruction:
    """Target phrase, receptacle phrase, standardized instruction and noun phrases of `instruction`."""
    text = clean(instruction)
    if not text:
        raise ValueError("empty instruction")
    x = y = None
    if m := _TWO_CLAUSE.match(text):
        x, y = m["x"], m["y"]
    elif (m := _PASSIVE.match(text)) and not _ONE_CLAUSE.match(text):
        x, y = m["x"], m["y"]
    elif m := _ONE_CLAUSE.match(text):
        split = _split_destination(m["rest"])
        if split:
            x, y = split
    if x is None or y is None:
        return ParsedInstruction(text, text, "", standardize(text, ""), tuple(noun_phrases(text)), False)
    x = _STRIP_X.sub("", x).strip(" ,")
    y = _STRIP_Y.sub("", y).strip(" ,")
    nps = noun_phrases(x) + [p for p in noun_phrases(y) if p not in noun_phrases(x)]
    return ParsedInstruction(text, x, y, standardize(x, y), tuple(nps), True)
