"""The extractor on hand-written instructions (tests/data/*.json): people's wording, not the generator's.

handwritten_instructions.json (58) was written before the rules of retrieval/text.py were rewritten, by the
same author, so the rules may have been shaped with it in mind; handwritten_instructions_blind.json (30)
was written after, and its first score (target head 0.767, receptacle head 0.667) is in retrieval/README.md;
handwritten_instructions_blind2.json (40) was written in a later session by an author who had not read the
rules (first score: target head 0.925, receptacle head 0.975).
The thresholds are a little under what the extractor reaches now, so a regression fails."""

import json
from pathlib import Path

import pytest

from retrieval.text import score

DATA = Path(__file__).parent / "data"


def _cases(name: str) -> list[dict]:
    return json.loads((DATA / name).read_text())["cases"]


@pytest.mark.parametrize("name,head,f1", [
    ("handwritten_instructions.json", 0.95, 0.95),
    ("handwritten_instructions_blind.json", 0.9, 0.88),
    ("handwritten_instructions_blind2.json", 0.95, 0.95),
])
def test_handwritten_accuracy(name, head, f1):
    cases = _cases(name)
    assert len(cases) >= 30
    s = score(cases)
    assert s["target_head"] >= head and s["receptacle_head"] >= head, s
    assert s["target_f1"] >= f1 and s["receptacle_f1"] >= f1, s


def test_handwritten_set_is_well_formed():
    cases = [c for name in ("handwritten_instructions.json", "handwritten_instructions_blind.json",
                            "handwritten_instructions_blind2.json") for c in _cases(name)]
    assert len(cases) >= 120 and len({c["instruction"] for c in cases}) == len(cases)
    for c in cases:
        assert set(c) == {"instruction", "target", "target_head", "receptacle", "receptacle_head"}
        assert c["target_head"] in c["target"].split()[-8:] or c["target_head"] in c["target"]
        assert c["receptacle_head"] in c["receptacle"]
