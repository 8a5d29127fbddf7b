"""Phrase extractors for the `phraser` role: `rules` (offline, the default) and `llm` (an OpenAI-compatible
chat endpoint).

Why an LLM: the paper extracts the mode phrases with one, and the rules of `retrieval/text.py` stay weakest
on what no rule foresaw (a destination that is the subject, a general statement before the command; see
retrieval/README.md). Why the rules stay underneath: a phrase is needed for every query, also when the
endpoint is down, slow or answers nonsense — so `llm` falls back to `rules` per instruction, logs the reason
(logger `fetchcarry.phrasers`) and marks the result (`source="rules"`, `note`).

The LLM is asked for one JSON object: {"target", "receptacle", "standardized" ("Carry A to B"),
"noun_phrases"}. Its phrases are lowercased; a missing `standardized` or `noun_phrases` is derived from the
two phrases as the rules would; a missing or empty `target` is a malformed answer.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

from retrieval.endpoint import ChatClient, ChatRequest, EndpointConfig, MalformedAnswer, json_object
from retrieval.text import ParsedInstruction, clean, noun_phrases, parse, standardize

log = logging.getLogger("fetchcarry.phrasers")

PROMPT_VERSION = "phrases-1"  # bump with any change to SYSTEM or to `read_answer`: cached answers key on it
ENV_PREFIX = "FETCHCARRY_LLM"
SYSTEM = (
    "You read instructions given to a home robot that fetches an object and carries it somewhere. "
    "Answer with one JSON object and nothing else:\n"
    '{"target": "<the object to carry>", "receptacle": "<where to put it>", '
    '"standardized": "Carry <target> to <receptacle>", "noun_phrases": ["<every noun phrase>"]}\n'
    "Copy each phrase from the instruction with the words that describe it (colour, material, where it is), "
    "e.g. \"the red mug on the kitchen table\"; leave out politeness and pronouns (resolve \"it\" to what it "
    "refers to). If there is no destination, use \"\" for receptacle."
)


class RulePhraser:
    """The offline rule-based extractor (`retrieval.text.parse`) behind the `phraser` contract."""

    version = "rules-1"

    def parse_many(self, instructions: Sequence[str]) -> list[ParsedInstruction]:
        return [parse(i) for i in instructions]


def _phrase(data: dict[str, Any], key: str, required: bool) -> str:
    value = data.get(key, "")
    if value is None:
        value = ""
    if not isinstance(value, str):
        raise MalformedAnswer(f"{key!r} is not a string")
    value = " ".join(value.lower().split()).strip(" .,!?")
    if required and not value:
        raise MalformedAnswer(f"no {key} phrase")
    return value


def read_answer(text: str) -> dict[str, Any]:
    """The LLM's phrases from its answer text, checked; MalformedAnswer otherwise."""
    data = json_object(text)
    target = _phrase(data, "target", required=True)
    receptacle = _phrase(data, "receptacle", required=False)
    standardized = _phrase(data, "standardized", required=False) or standardize(target, receptacle)
    nps = data.get("noun_phrases")
    if nps is None:
        nps = noun_phrases(target) + [p for p in noun_phrases(receptacle) if p not in noun_phrases(target)]
    if not (isinstance(nps, list) and all(isinstance(p, str) for p in nps)):
        raise MalformedAnswer("'noun_phrases' is not a list of strings")
    nps = [" ".join(p.lower().split()) for p in nps if p.strip()]
    return {"target": target, "receptacle": receptacle, "standardized": standardized,
            "noun_phrases": list(dict.fromkeys(nps))}


class LLMPhraser:
    """Phrases from an OpenAI-compatible chat endpoint, rules where it fails (module docstring)."""

    def __init__(self, config: dict[str, Any]):
        self.endpoint = EndpointConfig.from_config(config, ENV_PREFIX, "phraser llm")
        self.client = ChatClient(self.endpoint, PROMPT_VERSION, "phraser llm")
        self.version = f"llm({self.endpoint.model},{PROMPT_VERSION})"
        self.rules = RulePhraser()

    def __repr__(self) -> str:
        return f"LLMPhraser({self.endpoint.describe()})"

    def _request(self, instruction: str) -> ChatRequest:
        messages = [{"role": "system", "content": SYSTEM}, {"role": "user", "content": instruction.strip()}]
        return ChatRequest(content=instruction.strip(), messages=messages)

    def parse_many(self, instructions: Sequence[str]) -> list[ParsedInstruction]:
        cleaned = [clean(i) for i in instructions]
        for n, text in enumerate(cleaned):
            if not text:
                raise ValueError(f"instruction {n}: empty instruction")
        outcomes = self.client.complete_many([self._request(i) for i in instructions], read_answer)
        out = []
        for n, (instruction, text, outcome) in enumerate(zip(instructions, cleaned, outcomes, strict=True)):
            if outcome.ok:
                a = outcome.value
                out.append(ParsedInstruction(text, a["target"], a["receptacle"], a["standardized"],
                                             tuple(a["noun_phrases"]), True, source=self.version))
                continue
            note = f"llm phraser failed ({outcome.error}); rule-based phrases used"
            log.warning("instruction %d (%.60r): %s", n, instruction, note)
            fallback = parse(instruction)
            out.append(ParsedInstruction(fallback.instruction, fallback.target_phrase, fallback.receptacle_phrase,
                                         fallback.standardized, fallback.noun_phrases, fallback.matched,
                                         source=self.rules.version, note=note))
        return out


def make_phraser(choice: dict[str, Any] | str | None):
    """The phraser `{"name": ..., "config": {...}}` (or a bare name; None = rules) from the plugin registry."""
    from plugins import PluginError, Registry

    if choice is None:
        return RulePhraser()
    if isinstance(choice, str):
        choice = {"name": choice}
    if not isinstance(choice, dict) or not isinstance(choice.get("name"), str):
        raise PluginError(f"a phraser choice is a name or {{'name': ..., 'config': {{...}}}}, got {choice!r:.80}")
    return Registry().create("phraser", choice["name"], choice.get("config") or {})
