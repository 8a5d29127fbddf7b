"""Vision-language endpoint plugins: the `vlm` Dense Labeler verifier and the `vlm-captions` region captioner,
both against an OpenAI-compatible chat endpoint that takes images (LLaVA, Qwen-VL, … behind vLLM,
llama.cpp's server or Ollama).

Why these two: they are the paper's two MLLM uses — checking the retriever's top-20 candidates for unlabeled
positives, and writing dense captions of set-of-mark overlays. Images go as PNG data URLs (downscaled to
`max_side`, default 512, so a request stays small); the answer cache keys on the pixels' hash, the question
and `max_side`, so a rerun sends nothing. The endpoint (base URL, model, key) comes from the config or from
FETCHCARRY_VLM_BASE_URL / FETCHCARRY_VLM_MODEL / FETCHCARRY_VLM_API_KEY (`retrieval.endpoint`).

Answers: the verifier asks for {"answer": "yes" | "no"} and also takes a bare yes / no (small local models
drop the JSON); the captioner asks for {"captions": {"1": "...", ..., "n": "..."}} (a list of n strings is
taken too) and needs one non-empty caption for every mark. Anything else is that item's error.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Any

import numpy as np

from plugins.roles.captioning import Captions
from plugins.roles.verification import Candidate, Verdict
from retrieval.encoders.base import content_hash
from retrieval.endpoint import (
    ChatClient,
    ChatRequest,
    EndpointConfig,
    MalformedAnswer,
    json_object,
    vision_message,
)

ENV_PREFIX = "FETCHCARRY_VLM"
VERIFY_PROMPT_VERSION = "verify-1"  # bump with any change to the question or to `read_yes_no`
CAPTION_PROMPT_VERSION = "captions-1"  # bump with any change to the prompt or to `read_captions`


def _split_config(config: dict[str, Any], own: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(the plugin's own settings merged over `own`, the endpoint's settings)."""
    mine = {k: config.get(k, v) for k, v in own.items()}
    return mine, {k: v for k, v in config.items() if k not in own}


def _image(candidate: Candidate) -> np.ndarray:
    from retrieval.data import load_rgb

    return load_rgb(candidate.image.path)


# -- verifier ----------------------------------------------------------------------------------------------
def verify_question(phrase: str) -> str:
    return (f'Does this image show {phrase}? Look for that exact object, described as given. Answer with one '
            'JSON object and nothing else: {"answer": "yes"} or {"answer": "no"}.')


def read_yes_no(text: str) -> bool:
    bare = re.fullmatch(r"\W*(yes|no)\W*", text.strip().lower())
    if bare:
        return bare.group(1) == "yes"
    answer = json_object(text).get("answer")
    if isinstance(answer, bool):
        return answer
    if isinstance(answer, str) and answer.strip().lower().strip(".!") in ("yes", "no"):
        return answer.strip().lower().startswith("yes")
    raise MalformedAnswer(f"'answer' is not yes or no: {answer!r:.40}")


class VLMVerifier:
    """Accepts a candidate when the endpoint says the image shows the query's phrase."""

    def __init__(self, config: dict[str, Any]):
        own, endpoint = _split_config(config, {"max_side": 512})
        self.max_side = int(own["max_side"])
        self.endpoint = EndpointConfig.from_config(endpoint, ENV_PREFIX, "verifier vlm")
        self.client = ChatClient(self.endpoint, VERIFY_PROMPT_VERSION, "verifier vlm")
        self.version = f"vlm({self.endpoint.model},{VERIFY_PROMPT_VERSION},{self.max_side}px)"

    def __repr__(self) -> str:
        return f"VLMVerifier({self.endpoint.describe()})"

    def calibrate(self, retriever, dataset, split: str) -> None:
        """Nothing to calibrate: the model answers yes or no."""

    def verify(self, candidates: Sequence[Candidate]) -> list[Verdict]:
        requests, failed = [], {}
        for n, c in enumerate(candidates):
            try:
                pixels = _image(c)
            except ValueError as exc:  # DatasetError: missing or unreadable image
                failed[n] = str(exc)
                pixels = np.zeros((1, 1, 3), np.uint8)
            phrase = " ".join(c.phrase.split())
            question = verify_question(phrase)
            requests.append(ChatRequest(
                content=f"{content_hash(pixels)}\n{self.max_side}\n{phrase}",
                messages=lambda px=pixels, q=question: [vision_message(q, px, self.max_side)]))
        keep = [n for n in range(len(candidates)) if n not in failed]
        outcomes = dict(zip(keep, self.client.complete_many([requests[n] for n in keep], read_yes_no),
                            strict=True))
        verdicts = []
        for n in range(len(candidates)):
            if n in failed:
                verdicts.append(Verdict(False, failed[n]))
            elif outcomes[n].ok:
                verdicts.append(Verdict(bool(outcomes[n].value)))
            else:
                verdicts.append(Verdict(False, str(outcomes[n].error)))
        return verdicts


# -- captioner ---------------------------------------------------------------------------------------------
def caption_prompt(n: int) -> str:
    return (f"This image has {n} numbered marks, 1 to {n}, each painted over one region. For every mark, write "
            "a short caption of what that region shows: the object, its colour and material, and what it "
            "stands on or is next to. Answer with one JSON object and nothing else: "
            '{"captions": {"1": "<caption of mark 1>", ...}} with exactly one caption per mark.')


def read_captions(text: str, n: int) -> tuple[str, ...]:
    found = json_object(text).get("captions")
    if isinstance(found, list):
        found = {str(i + 1): c for i, c in enumerate(found)}
    if not isinstance(found, dict):
        raise MalformedAnswer("no 'captions' object")
    out, missing = [], []
    for k in range(1, n + 1):
        c = found.get(str(k))
        if not isinstance(c, str) or not c.strip():
            missing.append(str(k))
        else:
            out.append(" ".join(c.split()))
    if missing:
        raise MalformedAnswer(f"no caption for mark(s) {', '.join(missing[:8])} of {n}")
    return tuple(out)


class VLMCaptioner:
    """One caption per mark of a set-of-mark overlay, from the endpoint."""

    def __init__(self, config: dict[str, Any]):
        own, endpoint = _split_config(config, {"max_side": 512})
        self.max_side = int(own["max_side"])
        self.endpoint = EndpointConfig.from_config(endpoint, ENV_PREFIX, "captioner vlm-captions")
        self.client = ChatClient(self.endpoint, CAPTION_PROMPT_VERSION, "captioner vlm-captions")
        self.version = f"vlm-captions({self.endpoint.model},{CAPTION_PROMPT_VERSION},{self.max_side}px)"

    def __repr__(self) -> str:
        return f"VLMCaptioner({self.endpoint.describe()})"

    def caption(self, overlays: Sequence[tuple[np.ndarray, int]]) -> list[Captions]:
        todo = [(n, im, m) for n, (im, m) in enumerate(overlays) if m > 0]
        requests = [ChatRequest(content=f"{content_hash(im)}\n{self.max_side}\n{m}",
                                messages=lambda im=im, m=m: [vision_message(caption_prompt(m), im, self.max_side)],
                                parse=lambda t, m=m: read_captions(t, m))  # exactly m captions
                    for _, im, m in todo]
        outs: list[Captions] = [Captions() for _ in overlays]  # no mark: no caption, no request
        for (n, _, _), r in zip(todo, self.client.complete_many(requests), strict=True):
            outs[n] = Captions(r.value) if r.ok else Captions(error=str(r.error))
        return outs
