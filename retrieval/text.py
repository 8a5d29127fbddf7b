"""Rule-based, offline phrase extraction for fetch-and-carry instructions.

RelaX-Former's text side uses, besides the raw instruction, the phrase of the current mode (the target
object or the receptacle), a standardized instruction ("Carry A to B") and the noun phrases. Ranking with
the whole instruction instead of the mode's phrase lets the receptacle pull a target ranking off (≈0.25 of
R@5 in the feasibility notes), so this module extracts them with rules meant for free wording, not for one
generator's templates:

- one clause:   "Bring X to Y", "Move X onto Y", "Put X on Y", "Place X inside Y", "Drop off X at Y"
- two clauses:  "Take X and put it on Y", "Grab X, then leave it on Y", "Pick X up and place it in Y"
- passive and modal: "X should go on Y", "X needs to be put in Y", "X belongs on Y", "Could X be moved to Y?"
- wishes:       "I need X on Y", "I'd like X moved to Y", "Make sure X ends up on Y"
- a pronoun after an earlier mention: "See X? Move it to Y.", "I left X on Z, could you carry it to Y?",
  "X: put it on Y", "The can by the sink, put it on the counter"
- politeness and discourse around them ("Could you ...?", "Would you mind ...ing", "Hey robot,", "Please",
  "when you get a chance", "for me", "thanks", reasons in another sentence), lower or upper case, missing
  articles, light chat spellings ("u", "plz").

How the destination is found in "X <prep> Y": a strong marker ("to", "onto", "into") starts the receptacle
unless it is part of a relation ("next to", "to the left of", "the door to the kitchen"); else the last
placement marker ("on", "in", "on top of") that is not a room or a side ("in the kitchen", "on the left");
else the first relational one ("next to", "beside", "by", "at"). Sentences are tried in order and, within
one, each clause start (after a comma, "but", a colon); the first that parses (and is not negated, "books
don't belong on the bed") wins.

Lowercased output. When no rule applies, `parse` still returns: the whole (cleaned) instruction as the
target phrase, an empty receptacle phrase and `matched=False`, so callers can fall back explicitly.
`head_noun` and `token_f1` score extracted phrases (tests/test_retrieval_text_handwritten.py).
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass, field

from plugins.types import MODES, Mode


def _sp(pattern: str) -> str:
    """A pattern with any spacing between its words."""
    return pattern.replace(" ", r"\s+")


_ADVERB = (r"(?:carefully|gently|quickly|slowly|calmly|neatly|safely|quietly|promptly|swiftly|delicately|"
           r"cautiously|immediately|just|simply|kindly|steadily|also|then|now|please|actually|maybe)")
_LEAD = re.compile(_sp(
    r"^(?:(?:please|pls|plz|kindly|hey|hi|hello|yo|ok|okay|alright|right|robot|buddy|now|so|well|um|uh|oh|"
    r"and|also|actually|just|first|next|then|listen|sorry|excuse me|hang on|again)\b[,\s]*"
    r"|(?:good (?:morning|evening|afternoon)|hi there|hey there)\b[,\s]*"
    r"|(?:could|can|would|will) you(?: please| kindly| possibly| just| maybe)*\s+(?:mind\s+|be able to\s+)?"
    r"|would you mind\s+|mind\s+(?=\w+ing\b)|do you think you could\s+|would it be possible to\s+"
    r"|is it possible for you to\s+|(?:do you|could you|can you) (?:see|spot|notice)\s+"
    r"|i(?: want| need| would like|'d like| am asking|'m asking| wanted)(?: you)? to\s+"
    r"|(?:it would be|it'd be) (?:great|nice|lovely|helpful|wonderful) if you (?:could|can|would)\s+"
    r"|i(?:'d| would) (?:love|appreciate|like) it if you(?: could| can| would)?\s+"
    r"|i(?:'d| would) be (?:grateful|glad|happy) if you(?: could| can| would)?\s+"
    r"|(?:do me a (?:\w+ )?favou?r|be a dear|be a star) and\s+|help me(?: out)? by\s+|go ahead and\s+"
    r"|feel free to\s+|would it be (?:too much|ok|okay|alright) (?:to ask )?(?:for )?(?:you )?to\s+"
    r"|i (?:think|guess|believe|suppose|reckon)(?: that)?\s+|maybe\s+|perhaps\s+"
    r"|try to\s+|time to\s+|let's\s+|let us\s+|how about\s+|why don't you\s+|why not\s+|hurry(?: and)?\s+"
    r"|(?:swing|pop|run|nip|head) (?:by|over|round)(?: and)?\s+"
    r"|(?:go|come)(?: and)?\s+(?=(?:get|grab|fetch|bring|take|pick|find|collect|retrieve)\b)"
    rf"|{_ADVERB}\s+(?=\w)|\w+ly\s+(?=(?:put|place|set|bring|take|carry|move|lay|drop|pick|grab)\b))+"
))
_TIME = (r"(?:right now|now|today|tonight|tomorrow|later|soon|instead|too|again|as well|this (?:time|morning|afternoon|"
         r"evening)|right away|straight away|asap|one more time|in a bit|quickly|carefully|gently|slowly|neatly|"
         r"safely|quietly|promptly|please|pls|plz|thanks|thank you|cheers|for me|if you can|if possible|"
         r"if you would|if you could|whenever|ok|okay)")
_TRAIL = re.compile(_sp(rf"(?:[,\s]+{_TIME})+$"))
_CUT = re.compile(_sp(  # where a destination phrase ends: a new clause or an adverbial of time or manner
    r"\s*,|\s+(?:when|whenever|if|before|after|while|once|as soon as|so that|so|because|since|unless|until|"
    r"but|without|during|ahead of|instead of|rather than|for|though|although)\b"
    r"|\s+and\s+(?=(?:then|leave|put|set|come|return|go|it|i|we|thanks|thank|make|don't|please|also|be|"
    r"turn|wait|let|tell|bring|take)\b)"
    r"|\s+(?:at|by|around|on|in|within)\s+(?=(?:some point|your convenience|the earliest|the latest|"
    r"once|noon|midday|midnight|six|seven|eight|nine|ten|\d|this (?:evening|afternoon|morning)|"
    r"tonight|tomorrow|a (?:bit|minute|moment|while|second)|an hour|the (?:evening|morning|afternoon)|"
    r"half past|the next)\b)"
    rf"|\s+(?:{_TIME})\s*$|\s+(?:by|at|around|before|after|until|in|on)\s*$|\s+as a favou?r\b"
))
_NEGATED = re.compile(r"\b(?:not|don't|doesn't|do not|does not|never|shouldn't|mustn't|isn't|aren't|no longer)\b")

_VERBS = ("pick", "bring", "take", "carry", "move", "put", "place", "grab", "get", "fetch", "transfer", "set",
          "drop", "deliver", "relocate", "leave", "lay", "shift", "return", "position", "stick", "toss",
          "throw", "store", "stash", "hand", "pop", "ferry", "haul", "lug", "tote", "remove", "collect",
          "retrieve", "find", "rest", "slide", "clear", "stand", "hang", "send", "deposit", "keep", "load",
          "plonk", "shove", "drag", "transport", "convey", "bring back", "take back")


def _ing(verb: str) -> str:
    first, *rest = verb.split()
    if first.endswith("e") and first not in ("see",):
        g = first[:-1] + "ing"
    elif re.fullmatch(r"[^aeiou]*[aeiou][bdgmnprt]", first) and first not in ("return", "deliver", "collect"):
        g = first + first[-1] + "ing"
    else:
        g = first + "ing"
    return " ".join([g, *rest])


_VERB1 = (r"(?:i need|i want|i would like|i'd like|i wanted|i'd love|i'd prefer|i would prefer|i prefer|"
          r"make sure|ensure|see that|"
          r"pick up|" + "|".join(sorted({*_VERBS, *map(_ing, _VERBS)}, key=len, reverse=True)) + r")")
_VERB2 = (r"(?:" + "|".join(sorted({*_VERBS, *map(_ing, _VERBS)} - {"find", "remove", "collect", "retrieve",
                                                                      "clear", "pick"}, key=len, reverse=True))
          + r")")
_PRONOUN = r"(?:it|them|that|this|those|these|the object|the item|the thing|that one|this one|one)"
_PARTICLE = r"(?:\s+(?:down|away|back|over|up|off|out|along|across|round|around))?"
_PARTICLES = r"(?:down|away|back|over|up|off|out|along|across|round|around)"
# Destination markers: "strong" ones ("to", "onto") almost always start the receptacle; "placement" ones
# ("on", "in") may also belong to the target's description, so the last one wins; "relational" ones only
# as a last resort ("put the mug next to the sink").
_COMPOUND_TO = _sp(r"(?:(?:next|close|adjacent|up|closer|near|right next|just next)\s+to|"
                   r"(?:just\s+)?to the (?:left|right)(?: hand side)? of|(?:door|doorway|entrance|way) to)")
_STRONG = _sp(r"(?:onto|into|on to|in to|towards|toward|to)")
_PLACEMENT = _sp(r"(?:on top of|on|in|inside of|inside|within|atop|upon)")
_RELATIONAL = _sp(r"(?:next to|beside|near|by|under|underneath|below|behind|in front of|at|over|close to|"
                  r"alongside|above|against)")
_ANY_PREP = rf"(?:{_STRONG}|{_PLACEMENT}|{_RELATIONAL})"
_ROOMS = (r"(?:(?:living|dining|sitting|family|laundry|utility|guest|spare|bath|bed|play|store|box|tv|"
          r"front|back|other|same)\s*room|kitchen(?: area)?|bedroom|bathroom|washroom|hallway|hall|corridor|"
          r"office|home office|study|garage|house|home|lounge|den|dining area|laundry|landing|attic|basement|"
          r"upstairs|downstairs)")
_NOT_A_RECEPTACLE = re.compile(_sp(
    r"^(?:the\s+|my\s+|our\s+)?(?:(?:top|bottom)(?:\s+of\b|$)|left|right|middle|center|centre|corner|side|"
    rf"{_ROOMS}(?:$|\s+(?:with|where|next|by|near|and)\b)|room with\b|other room\b)"
))

_TWO_CLAUSE = re.compile(
    rf"^{_VERB1}(?:\s+{_PARTICLES})?\s+(?P<x>.+?){_PARTICLE}"
    r"(?:\s*,\s*(?:and\s+)?(?:then\s+)?|\s+and\s+(?:then\s+)?|\s+then\s+)"
    rf"(?:{_ADVERB}\s+)?{_VERB2}\s+{_PRONOUN}{_PARTICLE}{_PARTICLE}\s+(?P<prep>{_ANY_PREP})\s+(?P<y>.+)$"
)
_ONE_CLAUSE = re.compile(rf"^{_VERB1}(?:\s+{_PARTICLES}(?=\s+(?:the|a|an|my|that|this|your|our)\b))?"
                         rf"\s+(?P<rest>.+)$")
_MODAL = (r"(?:should|must|needs to|need to|has to|have to|ought to|can|could|will|would|may|might|is to|"
          r"are to|is going to|got to|has got to)(?:\s+(?:really|probably|definitely|just|actually|also|ideally|"
          r"rather|now))?")
_PARTICIPLE = (r"(?:put|placed|moved|brought|taken|carried|set|left|kept|stored|returned|relocated|"
               r"transferred|delivered|shifted|dropped|laid|stashed|popped|hung)")
_PASSIVE = re.compile(_sp(
    rf"^(?P<x>[^,]+?)\s+"
    rf"(?:{_MODAL}\s+(?:go|be|stay|sit|live|end up|be {_PARTICIPLE})|goes|belongs|belong|go|"
    rf"(?:is|are) (?:supposed|meant) to (?:go|be)|(?:is|are) to be {_PARTICIPLE})"
    rf"{_PARTICLE}\s+(?P<prep>{_ANY_PREP})\s+(?P<y>.+)$"
))
_TO_BE = re.compile(_sp(  # the rest of "i'd prefer X to be on Y", "i want X to go in Y"
    rf"^(?P<x>.+?)\s+to\s+(?:be|go|stay|end up|sit)(?:\s+{_PARTICIPLE})?{_PARTICLE}\s+(?P<prep>{_ANY_PREP})\s+"
    rf"(?P<y>.+)$"
))
# "put it in the box on the shelf": a pronoun takes no modifier, so the destination starts right after it
_PRONOUN_FIRST = re.compile(_sp(rf"^(?P<x>{_PRONOUN}){_PARTICLE}\s+(?P<prep>{_ANY_PREP})\s+(?P<y>.+)$"))
_VERBLESS = re.compile(_sp(rf"^(?P<x>[^,]+?)(?:\s*,)?\s+(?:{_STRONG})\s+(?P<y>.+)$"))  # "mug to the sink"
_MODAL_QUESTION = re.compile(_sp(  # "could the mug go on the shelf", "can the can be moved to the table"
    rf"^(?:could|can|would|will|should|shall|may|might)\s+(?P<x>[^,]+)\s+(?:go|be {_PARTICIPLE}|be)"
    rf"{_PARTICLE}\s+(?P<prep>{_ANY_PREP})\s+(?P<y>.+)$"
))
_ANTECEDENT = re.compile(_sp(
    rf"^(?:{_VERB1}(?:\s+{_PARTICLES})?\s+|"
    r"(?:i|we|you|someone|somebody|my \w+)\s+(?:left|put|dropped|forgot|placed|noticed|saw|found|have|"
    r"had|spotted|keep)\s+|(?:do you |can you |you )?(?:see|spot|notice)\s+|there (?:is|are|'s)\s+|"
    r"look at\s+|find\s+|you know\s+|about\s+|see\s+)"
))
_STRIP_X = re.compile(_sp(rf"(?:\s+(?:{_PARTICLES}|{_PARTICIPLE}|ends up|end up|winds up|gets|goes|is|are|"
                          r"and|then|go|be)|(?:\s*,|\s+where)\s+(?:it|they|this|that|she|he)\s+(?:belongs|belong|"
                          r"goes|go|lives|live|should go|should be|needs to go|has to go))+$"))
# "i need the bowl moved from the table to ...": a participle before "from" is not part of the target
_PARTICIPLE_FROM = re.compile(_sp(rf"^(?P<x>.+?)\s+{_PARTICIPLE}\s+(?=(?:from|off|out of)\s)"))
_LEAD_X = re.compile(rf"^(?:{_PARTICLES}\s+)+")
_STRIP_Y = re.compile(_sp(r"^(?:the top of|top of|the inside of|the surface of)\s+"))
_NP_SPLIT = re.compile(_sp(
    rf"\s+(?:and\s+)?(?:(?:that|which) (?:is|are|sits|stands|lies|'s)\s+|that's\s+)?"
    rf"(?:(?:sitting|lying|resting|standing|currently|left|placed)\s+)?"
    rf"(?:{_COMPOUND_TO}|{_ANY_PREP}|from|off|out of|of|with|that is|which is|near)\s+|\s+and\s+|\s*,\s*"
))
_NORMALISE = [(re.compile(p), r) for p, r in (
    (r"[’‘`]", "'"), (r"[“”]", '"'), (r"\s*[—–]\s*|\s+-\s+", ", "), (r"\bu\b", "you"), (r"\bur\b", "your"),
    (r"\b(?:plz|pls)\b", "please"), (r"\bthx\b", "thanks"), (r"\bthat's\b", "that is"),
    (r"\bwhich's\b", "which is"), (r"\bthere's\b", "there is"), (r"\bit's\b", "it is"),
    (r"\bthats\b", "that is"), (r"\btheres\b", "there is"), (r"\bwhats\b", "what is"),
    (r"\bwanna\b", "want to"), (r"\bgonna\b", "going to"), (r"\bgotta\b", "got to"), (r"\bcannot\b", "can not"),
    (r"\bi would\b", "i would"), (r"\s*:\s*", ", "), (r"\s+", " "),
)]
_DETERMINERS = {"the", "a", "an", "my", "your", "our", "that", "this", "those", "these", "his", "her", "their"}
_HEAD_STOP = re.compile(_sp(
    rf"\s*,|\s+(?:that|which|who|where|i|you|we|he|she|they|{_PARTICLES}|{_ANY_PREP}|from|off|out of|of|with|"
    r"sitting|lying|resting|standing|"
    r"currently|left on|placed|located|there|and)\b"
))


@dataclass(frozen=True)
class ParsedInstruction:
    """What the text side needs from one instruction."""

    instruction: str
    target_phrase: str
    receptacle_phrase: str
    standardized: str
    noun_phrases: tuple[str, ...] = field(default_factory=tuple)
    matched: bool = True
    source: str = "rules"  # which extractor found the phrases (a phraser plugin may fall back to rules)
    note: str = ""  # why a phraser fell back, if it did

    def phrase(self, mode: Mode) -> str:
        """The mode-specific phrase, falling back to the whole instruction when that phrase is empty."""
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}")
        phrase = self.target_phrase if mode == "target" else self.receptacle_phrase
        return phrase or self.instruction


def _normalise(instruction: str) -> str:
    text = instruction.strip().lower()
    for pattern, repl in _NORMALISE:
        text = pattern.sub(repl, text)
    return text.strip()


def _strip_lead_trail(text: str) -> str:
    for _ in range(4):
        new = _TRAIL.sub("", _LEAD.sub("", text)).strip(" ,.!?;")
        if new == text:
            break
        text = new
    return text


def clean(instruction: str) -> str:
    """Lowercase, single spaces, no end punctuation, no politeness around the command."""
    text = _normalise(instruction).rstrip(" .!?;")
    return _strip_lead_trail(text)


def _sentences(text: str) -> list[str]:
    return [s.strip(" ,") for s in re.split(r"[.?!;]+(?:\s+|$)", text) if s.strip(" ,")]


def _clause_starts(sentence: str) -> list[int]:
    starts = [0]
    for m in re.finditer(r",\s*(?:but\s+|so\s+|and\s+|then\s+)?|\s+but\s+|\s+so\s+(?=(?:please|could|can|"
                         r"would|will)\b)", sentence):
        starts.append(m.end())
    return starts


def _spans(pattern: str, text: str) -> list[re.Match]:
    return list(re.finditer(rf"\s+(?P<prep>{pattern})\s+", text))


def _split_destination(rest: str) -> tuple[str, str] | None:
    """Split "X <prep> Y" into (X, Y) by the rules in the module docstring."""
    compound = [m.span() for m in re.finditer(rf"\s+{_COMPOUND_TO}\s+", rest)]

    def inside_compound(m: re.Match) -> bool:
        return any(a <= m.start() < b or a < m.end() <= b for a, b in compound)

    strong = [m for m in _spans(_STRONG, rest) if not inside_compound(m) and m.start() > 0]
    if strong:
        m = strong[0]
        return rest[:m.start()], rest[m.end():]
    placement = [m for m in _spans(_PLACEMENT, rest)
                 if m.start() > 0 and not _NOT_A_RECEPTACLE.match(_cut_destination(rest[m.end():]))]
    if placement:
        m = placement[-1]
        return rest[:m.start()], rest[m.end():]
    relational = [m for m in _spans(_RELATIONAL, rest) if m.start() > 0]
    if relational:
        m = relational[0]
        return rest[:m.start()], rest[m.end():]
    return None


def _cut_destination(y: str) -> str:
    m = _CUT.search(y)
    while m and m.start() > 0:
        y = y[:m.start()]
        m = _CUT.search(y)
    return _STRIP_Y.sub("", y).strip(" ,")


def _tidy_target(x: str) -> str:
    x = _PARTICIPLE_FROM.sub(r"\g<x> ", _LEAD_X.sub("", x.strip(" ,")))
    prev = None
    while prev != x:
        prev = x
        x = _STRIP_X.sub("", x).strip(" ,")
    return x


def _is_pronoun(x: str) -> bool:
    return re.fullmatch(rf"{_PRONOUN}(?:\s+{_PARTICLES})*", x) is not None


def _antecedent(text: str) -> str:
    """The thing an earlier sentence or clause mentions: 'i left my mug on the table' -> 'my mug on the
    table'; 'see the red cup by the sink' -> 'the red cup by the sink'."""
    text = text.strip(" ,")
    text = text[_clause_starts(text)[-1]:]  # "sorry to bother you, but there's the mug" -> the last clause
    text = _strip_lead_trail(text)
    if there := re.search(r"\bthere (?:is|are)\s+", text):  # "on the sofa there is a toy duck"
        text = text[there.end():]
    text = _ANTECEDENT.sub("", text)
    m = re.search(r"(?<!that)(?<!which)\s+(?:is|are|was|were|has been|looks|seems)\s+"
                  r"(?!on\b|in\b|next\b|near\b|by\b|beside\b|sitting\b|lying\b)", text)
    if m:
        text = text[:m.start()]
    return _tidy_target(text)


def _parse_clause(text: str, verbless: bool = False) -> tuple[str, str] | None:
    text = _strip_lead_trail(text)
    if not text:
        return None
    x = y = None
    if m := _TWO_CLAUSE.match(text):
        x, y = m["x"], m["y"]
    elif (m := _MODAL_QUESTION.match(text) or _PASSIVE.match(text)) and not _ONE_CLAUSE.match(text):
        x, y = m["x"], m["y"]
    elif m := _ONE_CLAUSE.match(text):
        split = ((t["x"], t["y"]) if (t := _TO_BE.match(m["rest"]) or _PRONOUN_FIRST.match(m["rest"]))
                 else _split_destination(m["rest"]))
        if split:
            x, y = split
    elif verbless and (m := _VERBLESS.match(text)) and not re.search(rf"\b{_VERB2}\b", m["x"]):
        x, y = m["x"], m["y"]
    if x is None or y is None:
        return None
    if _NEGATED.search(text[: len(text) - len(y)]):  # "books don't belong on the bed"
        return None
    x, y = _tidy_target(x), _cut_destination(y)
    if not x or not y:
        return None
    return x, y


def _find(text: str) -> tuple[str, str] | None:
    sentences = _sentences(text)
    for si, sentence in enumerate(sentences):
        starts = _clause_starts(sentence)
        for start in starts:
            found = _parse_clause(sentence[start:])
            if found is None:
                continue
            x, y = found
            if _is_pronoun(x):
                before = sentence[:start].strip(" ,")
                if not before and si > 0:
                    before = sentences[si - 1]
                if before:
                    ante = _antecedent(before)
                    if ante:
                        x = ante
            return x, y
    for sentence in sentences:  # last resort, no verb at all: "mug to the sink", "the blue cup: onto the desk"
        for start in _clause_starts(sentence)[:1]:
            found = _parse_clause(sentence[start:], verbless=True)
            if found is not None:
                return found
    return None


def noun_phrases(phrase: str) -> list[str]:
    """Noun phrases of a phrase, split at prepositions and relative clauses: "the red mug on the wooden
    table" → ["the red mug", "the wooden table"]."""
    parts = [p.strip(" ,") for p in _NP_SPLIT.split(f" {phrase} ".replace(" ", "  "))]
    out = []
    for p in (" ".join(x.split()) for x in parts):
        p = _STRIP_Y.sub("", p)
        if p and p not in out and not re.fullmatch(r"(?:it|them|the|a|an|and|top|front|left|right|one)", p):
            out.append(p)
    return out


def head_noun(phrase: str) -> str:
    """The head noun of a phrase: the last word before its first preposition, relative clause or comma
    ("the small red mug on the table" → "mug", "the remote control" → "control")."""
    text = " " + " ".join(phrase.lower().split())
    m = _HEAD_STOP.search(text, 1)
    core = text[: m.start()] if m else text
    words = [w for w in re.findall(r"[a-z][a-z'-]*", core) if w not in _DETERMINERS]
    return words[-1] if words else ""


def _tokens(phrase: str) -> list[str]:
    return [w for w in re.findall(r"[a-z0-9]+", phrase.lower()) if w not in _DETERMINERS]


def token_f1(predicted: str, expected: str) -> float:
    """Token F1 of two phrases (lowercase words, determiners left out)."""
    p, e = Counter(_tokens(_normalise(predicted))), Counter(_tokens(_normalise(expected)))
    if not p and not e:
        return 1.0
    common = sum((p & e).values())
    if not common:
        return 0.0
    precision, recall = common / sum(p.values()), common / sum(e.values())
    return 2 * precision * recall / (precision + recall)


def score(cases: list[dict]) -> dict:
    """Extraction quality over cases with `instruction`, `target`, `receptacle` (and optionally
    `target_head`, `receptacle_head`; else the heads of the expected phrases)."""
    n = len(cases)
    out = {"cases": n, "matched": 0, "target_head": 0.0, "receptacle_head": 0.0, "target_f1": 0.0,
           "receptacle_f1": 0.0, "target_exact": 0.0, "receptacle_exact": 0.0}
    for c in cases:
        p = parse(c["instruction"])
        out["matched"] += p.matched
        for mode, got in (("target", p.target_phrase), ("receptacle", p.receptacle_phrase)):
            want = c[mode]
            out[f"{mode}_head"] += head_noun(got) == c.get(f"{mode}_head", head_noun(want))
            out[f"{mode}_f1"] += token_f1(got, want)
            out[f"{mode}_exact"] += _tokens(got) == _tokens(_normalise(want))
    return {k: (round(v / n, 4) if k != "cases" and n else v) for k, v in out.items()}


def standardize(target: str, receptacle: str) -> str:
    """The canonical instruction RelaX-Former adds to the text side."""
    return f"carry {target} to {receptacle}" if receptacle else f"carry {target}"


def parse(instruction: str) -> ParsedInstruction:
    """Target phrase, receptacle phrase, standardized instruction and noun phrases of `instruction`."""
    text = clean(instruction)
    if not text:
        raise ValueError("empty instruction")
    found = _find(_normalise(instruction))
    if found is None:
        return ParsedInstruction(text, text, "", standardize(text, ""), tuple(noun_phrases(text)), False)
    x, y = found
    nps = noun_phrases(x) + [p for p in noun_phrases(y) if p not in noun_phrases(x)]
    return ParsedInstruction(text, x, y, standardize(x, y), tuple(nps), True)
