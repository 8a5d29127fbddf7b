"""Test double: an OpenAI-compatible chat-completions server (FastAPI on uvicorn, 127.0.0.1, a port the OS
picks), started and stopped by the test, that misbehaves on request.

The request's `model` picks the behaviour, so one server serves every case of a test:
- `good`: a correct answer (below); `slow`: the same after `slow_seconds` (past a client's timeout);
- `malformed`: prose instead of the JSON asked for; `garbage`: HTTP 200 with a body that is not JSON;
- `refuse`: an OpenAI-style refusal; `429` / `500`: always that status (429 with Retry-After: 0);
- `flaky`: 500 for the first request of each distinct (model, prompt), then a correct answer.

Correct answers, by what the prompt asks: phrases from `phrases` (instruction -> answer dict; else the
rule-based extractor's, so unknown instructions still get an answer), a yes / no from `judge(phrase,
pixels)`, and for an overlay with n marks the captions `caption(k, pixels)` for k = 1..n. `requests`
records every request (model, Authorization header, body); `max_in_flight` the most handled at once.
"""

from __future__ import annotations

import asyncio
import base64
import io
import json
import re
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse, PlainTextResponse
from PIL import Image


def _pixels(data_url: str) -> np.ndarray:
    raw = base64.b64decode(data_url.split(",", 1)[1])
    with Image.open(io.BytesIO(raw)) as im:
        return np.asarray(im.convert("RGB"))


class FakeOpenAI:
    def __init__(self, slow_seconds: float = 2.0):
        self.slow_seconds = slow_seconds
        self.phrases: dict[str, dict[str, Any]] = {}
        self.judge: Callable[[str, np.ndarray], bool] = lambda phrase, pixels: True
        self.caption: Callable[[int, np.ndarray], str] = lambda k, pixels: f"region number {k}"
        self.requests: list[dict[str, Any]] = []
        self.in_flight = 0
        self.max_in_flight = 0
        self._seen: set[str] = set()
        self._lock = threading.Lock()
        self.server = None
        self.thread: threading.Thread | None = None
        self.port = 0

    # -- answers ---------------------------------------------------------------------------------------------
    def _answer(self, body: dict[str, Any]) -> str:
        messages = body["messages"]
        system = " ".join(m["content"] for m in messages if m["role"] == "system" and isinstance(m["content"], str))
        user = messages[-1]["content"]
        if "home robot" in system:
            instruction = user.strip()
            if instruction in self.phrases:
                return json.dumps(self.phrases[instruction])
            from retrieval.text import parse

            p = parse(instruction)
            return json.dumps({"target": p.target_phrase, "receptacle": p.receptacle_phrase,
                               "standardized": f"Carry {p.target_phrase} to {p.receptacle_phrase}",
                               "noun_phrases": list(p.noun_phrases)})
        text = " ".join(part.get("text", "") for part in user if part.get("type") == "text")
        image = next(_pixels(part["image_url"]["url"]) for part in user if part.get("type") == "image_url")
        if m := re.search(r"Does this image show (.+?)\? ", text):
            return json.dumps({"answer": "yes" if self.judge(m.group(1), image) else "no"})
        if m := re.search(r"has (\d+) numbered marks", text):
            n = int(m.group(1))
            return json.dumps({"captions": {str(k): self.caption(k, image) for k in range(1, n + 1)}})
        return "I do not understand the question."

    @staticmethod
    def _completion(content: str | None, refusal: str | None = None) -> dict[str, Any]:
        return {"id": "fake", "object": "chat.completion", "model": "fake",
                "choices": [{"index": 0, "finish_reason": "stop",
                             "message": {"role": "assistant", "content": content, "refusal": refusal}}]}

    async def _handle(self, body: dict[str, Any], auth: str | None):
        model = body.get("model", "good")
        with self._lock:
            self.requests.append({"model": model, "authorization": auth, "body": body})
            prompt = json.dumps([model, body["messages"]], sort_keys=True)
            first = prompt not in self._seen
            self._seen.add(prompt)
        if model == "slow":
            await asyncio.sleep(self.slow_seconds)
        elif model == "429":
            return JSONResponse({"error": {"message": "rate limited"}}, status_code=429, headers={"Retry-After": "0"})
        elif model == "500" or (model == "flaky" and first):
            return JSONResponse({"error": {"message": "internal error"}}, status_code=500)
        elif model == "malformed":
            return JSONResponse(self._completion("Sure! It is probably the mug, I think."))
        elif model == "garbage":
            return PlainTextResponse("<html>gateway</html>", status_code=200)
        elif model == "refuse":
            return JSONResponse(self._completion(None, refusal="I can't help with that."))
        await asyncio.sleep(0.05)  # long enough for concurrent requests to overlap
        return JSONResponse(self._completion(self._answer(body)))

    def app(self) -> FastAPI:
        app = FastAPI()

        @app.post("/v1/chat/completions")
        async def chat(request: Request):
            with self._lock:
                self.in_flight += 1
                self.max_in_flight = max(self.max_in_flight, self.in_flight)
            try:
                return await self._handle(await request.json(), request.headers.get("authorization"))
            finally:
                with self._lock:
                    self.in_flight -= 1

        return app

    # -- lifetime ----------------------------------------------------------------------------------------------
    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.port}/v1"

    def start(self) -> FakeOpenAI:
        import uvicorn

        config = uvicorn.Config(self.app(), host="127.0.0.1", port=0, log_level="error",
                                timeout_graceful_shutdown=1)
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.thread.start()
        deadline = time.monotonic() + 20
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError("fake OpenAI server did not start")
            time.sleep(0.02)
        self.port = self.server.servers[0].sockets[0].getsockname()[1]
        return self

    def stop(self) -> None:
        if self.server is not None:
            self.server.should_exit = True
        if self.thread is not None:
            self.thread.join(10)

    def count(self, model: str | None = None) -> int:
        with self._lock:
            return sum(1 for r in self.requests if model is None or r["model"] == model)
