"""One small client for OpenAI-compatible chat-completion servers (vLLM, llama.cpp's server, Ollama, LM Studio),
shared by the `llm` phraser, the `vlm` verifier and the `vlm-captions` captioner.

Why one module: the three plugins differ only in their prompt and in how they read the answer; what is easy
to get wrong is the same for all of them and lives here once:

- **Where the endpoint comes from.** `EndpointConfig.from_config(config, prefix)` takes `base_url`, `model`
  and the key from the plugin config, else from `<PREFIX>_BASE_URL`, `<PREFIX>_MODEL` and the variable named
  by `api_key_env` (default `<PREFIX>_API_KEY`). The key is held in a `Secret`: it is sent as a bearer token
  and appears in no repr, log line or error message (`redact` also scrubs it from server text we repeat).
- **Failures stay per item.** `ChatClient.complete_many` returns one `Outcome` per request; a timeout, an
  HTTP error, a malformed or a refused answer is that item's `EndpointError`, never an exception out of the
  batch. Timeouts, connection errors, 429 and 5xx are retried `retries` times with exponential back-off
  (`backoff · 2^attempt`, or the server's Retry-After, at most `max_backoff`); other 4xx are not (a wrong
  model name does not heal).
- **At most `concurrency` requests in flight** (a thread pool over one connection pool): a local server
  with one GPU is not helped by a hundred parallel requests.
- **A rerun costs nothing.** Valid answers are stored by `AnswerCache` as JSON files keyed by
  sha256(model, prompt version, content), each written to a temp file and renamed into place. Errors are
  not cached, so a rerun retries exactly the items that failed. The content key is what the caller says
  the answer depends on (an instruction; an image's pixel hash and a phrase), so a hit costs no encoding.
"""

from __future__ import annotations

import base64
import hashlib
import io
import json
import logging
import os
import re
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, TypeVar
from urllib.parse import urlsplit, urlunsplit

from plugins.files import atomic_write_json

log = logging.getLogger("fetchcarry.endpoint")

T = TypeVar("T")
CACHE_SCHEMA = 1
CACHE_KIND = "fetchcarry-endpoint-answer"
RETRY_STATUS = frozenset({408, 409, 425, 429, 500, 502, 503, 504})
CONFIG_KEYS = frozenset({"base_url", "model", "api_key", "api_key_env", "timeout", "retries", "backoff",
                         "max_backoff", "concurrency", "cache_dir", "max_tokens", "temperature"})


class EndpointConfigError(ValueError):
    """The endpoint cannot be used as configured (no base URL, no model, a bad number, an unknown key)."""


class EndpointError(Exception):
    """One request's failure: `kind` is timeout, connection, http, malformed or refused."""

    def __init__(self, kind: str, reason: str):
        super().__init__(f"{kind}: {reason}")
        self.kind = kind
        self.reason = reason


class MalformedAnswer(ValueError):
    """Raised by an answer parser: the text is not the answer the prompt asked for."""


class Secret:
    """A string that never shows: repr and str are masked, `reveal()` is the only way to read it."""

    __slots__ = ("_value",)

    def __init__(self, value: str | None):
        self._value = value or ""

    def reveal(self) -> str:
        return self._value

    def __bool__(self) -> bool:
        return bool(self._value)

    def __repr__(self) -> str:
        return "Secret('***')" if self._value else "Secret(None)"

    __str__ = __repr__

    def __reduce__(self):  # a pickled config (a Ray task argument) carries no key; the worker reads its env
        return (Secret, (None,))


def safe_url(url: str) -> str:
    """The URL without user:password@, for logs and messages."""
    parts = urlsplit(url)
    if parts.username or parts.password:
        host = parts.hostname or ""
        netloc = f"{host}:{parts.port}" if parts.port else host
        return urlunsplit((parts.scheme, netloc, parts.path, parts.query, parts.fragment))
    return url


def redact(text: str, secret: Secret) -> str:
    """`text` with the key (if any) replaced by ***, for anything that repeats a server's words."""
    return text.replace(secret.reveal(), "***") if secret else text


def _number(config: dict[str, Any], key: str, default: float, cast=float, minimum: float = 0) -> Any:
    value = config.get(key, default)
    try:
        value = cast(value)
    except (TypeError, ValueError):
        raise EndpointConfigError(f"{key} must be a number, got {value!r:.40}") from None
    if value < minimum:
        raise EndpointConfigError(f"{key} must be ≥ {minimum}, got {value}")
    return value


def default_cache_dir() -> Path:
    base = os.environ.get("FETCHCARRY_ENDPOINT_CACHE")
    if base:
        return Path(base)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "fetchcarry" / "endpoints"


@dataclass(frozen=True)
class EndpointConfig:
    """A resolved endpoint; `repr` shows where it points, never the key."""

    base_url: str
    model: str
    api_key: Secret = field(default_factory=lambda: Secret(None), repr=False)
    timeout: float = 60.0
    retries: int = 3
    backoff: float = 0.5
    max_backoff: float = 8.0
    concurrency: int = 4
    cache_dir: str | None = None
    max_tokens: int = 512
    temperature: float = 0.0

    @classmethod
    def from_config(cls, config: dict[str, Any], prefix: str, who: str) -> EndpointConfig:
        """From a plugin config, with `<prefix>_BASE_URL`, `<prefix>_MODEL` and the key's variable as
        fallbacks; `who` names the plugin in error messages. `cache_dir: false` switches the cache off."""
        unknown = sorted(set(config) - CONFIG_KEYS)
        if unknown:
            raise EndpointConfigError(f"{who}: unknown config keys {unknown}; allowed: {sorted(CONFIG_KEYS)}")
        base_url = config.get("base_url") or os.environ.get(f"{prefix}_BASE_URL", "")
        model = config.get("model") or os.environ.get(f"{prefix}_MODEL", "")
        if not base_url:
            raise EndpointConfigError(f"{who}: no endpoint: set config base_url or {prefix}_BASE_URL "
                                      "(e.g. http://127.0.0.1:8000/v1)")
        if not isinstance(base_url, str) or urlsplit(base_url).scheme not in ("http", "https"):
            raise EndpointConfigError(f"{who}: base_url must be an http(s) URL, got {safe_url(str(base_url))!r}")
        if not model or not isinstance(model, str):
            raise EndpointConfigError(f"{who}: no model: set config model or {prefix}_MODEL")
        key_env = config.get("api_key_env") or f"{prefix}_API_KEY"
        key = config.get("api_key") or os.environ.get(str(key_env), "")
        cache_dir = config.get("cache_dir")
        if cache_dir is None:
            cache_dir = str(default_cache_dir())
        return cls(base_url=base_url.rstrip("/"), model=model, api_key=Secret(str(key) if key else None),
                   timeout=_number(config, "timeout", 60.0, minimum=0.001),
                   retries=_number(config, "retries", 3, int),
                   backoff=_number(config, "backoff", 0.5),
                   max_backoff=_number(config, "max_backoff", 8.0),
                   concurrency=_number(config, "concurrency", 4, int, minimum=1),
                   cache_dir=str(cache_dir) if cache_dir else None,
                   max_tokens=_number(config, "max_tokens", 512, int, minimum=1),
                   temperature=_number(config, "temperature", 0.0))

    def describe(self) -> str:
        return f"{self.model} at {safe_url(self.base_url)}"


class AnswerCache:
    """Valid answers on disk: ROOT/<key[:2]>/<key>.json, written atomically; unreadable files are misses."""

    def __init__(self, root: Path | str):
        self.root = Path(root)

    @staticmethod
    def key(model: str, prompt_version: str, content: str) -> str:
        return hashlib.sha256(json.dumps([model, prompt_version, content]).encode()).hexdigest()

    def path(self, key: str) -> Path:
        return self.root / key[:2] / f"{key}.json"

    def get(self, key: str) -> str | None:
        try:
            data = json.loads(self.path(key).read_text())
        except (OSError, ValueError):
            return None
        if not (isinstance(data, dict) and data.get("kind") == CACHE_KIND and data.get("schema") == CACHE_SCHEMA
                and isinstance(data.get("answer"), str)):
            return None
        return data["answer"]

    def put(self, key: str, answer: str, model: str, prompt_version: str) -> None:
        atomic_write_json(self.path(key), {"schema": CACHE_SCHEMA, "kind": CACHE_KIND, "model": model,
                                           "prompt_version": prompt_version, "answer": answer})


@dataclass(frozen=True)
class ChatRequest:
    """One chat completion: `content` is what the answer depends on besides model and prompt version (the
    cache key); `messages` the OpenAI-style messages, or a function making them (only run on a miss)."""

    content: str
    messages: list[dict[str, Any]] | Callable[[], list[dict[str, Any]]]
    json_mode: bool = True
    parse: Callable[[str], Any] | None = None  # this request's own answer parser (else complete_many's)


@dataclass(frozen=True)
class Outcome(Generic[T]):
    """One request's result: `value` (parsed answer) or `error`; `cached` when no request was sent."""

    value: T | None = None
    error: EndpointError | None = None
    cached: bool = False

    @property
    def ok(self) -> bool:
        return self.error is None


@dataclass
class Stats:
    requests: int = 0  # HTTP requests sent (retries included)
    cache_hits: int = 0
    errors: int = 0


class ChatClient:
    """Chat completions against one endpoint, one prompt version, with the policy in the module docstring."""

    def __init__(self, config: EndpointConfig, prompt_version: str, who: str,
                 cache: AnswerCache | None | bool = True, sleep: Callable[[float], None] = time.sleep):
        import httpx2

        self.config = config
        self.prompt_version = prompt_version
        self.who = who
        if cache is True:
            cache = AnswerCache(config.cache_dir) if config.cache_dir else None
        self.cache = cache or None
        self.stats = Stats()
        self._lock = threading.Lock()
        self._sleep = sleep
        self._httpx = httpx2
        self._http: Any = None

    def __repr__(self) -> str:
        return f"ChatClient({self.who}: {self.config.describe()}, prompt {self.prompt_version})"

    def _client(self):
        with self._lock:  # the pool's threads may all ask for the first request at once
            return self._make_client()

    def _make_client(self):
        if self._http is None:
            c = self.config
            headers = {"Authorization": f"Bearer {c.api_key.reveal()}"} if c.api_key else {}
            timeout = self._httpx.Timeout(c.timeout, connect=min(c.timeout, 10.0))
            limits = self._httpx.Limits(max_connections=c.concurrency, max_keepalive_connections=c.concurrency)
            # trust_env=False: no proxy variables, so a local server is reached directly and only it
            self._http = self._httpx.Client(base_url=c.base_url, headers=headers, timeout=timeout, limits=limits,
                                            trust_env=False)
        return self._http

    def close(self) -> None:
        if self._http is not None:
            self._http.close()
            self._http = None

    def _count(self, **inc: int) -> None:
        with self._lock:
            for k, v in inc.items():
                setattr(self.stats, k, getattr(self.stats, k) + v)

    # -- one request ---------------------------------------------------------------------------------------
    def _payload(self, request: ChatRequest) -> dict[str, Any]:
        messages = request.messages() if callable(request.messages) else request.messages
        body: dict[str, Any] = {"model": self.config.model, "messages": messages,
                                "temperature": self.config.temperature, "max_tokens": self.config.max_tokens}
        if request.json_mode:
            body["response_format"] = {"type": "json_object"}
        return body

    def _post(self, body: dict[str, Any]) -> str:
        """The answer text of one completion, retried per the policy; raises EndpointError."""
        httpx = self._httpx
        c = self.config
        last: EndpointError | None = None
        for attempt in range(c.retries + 1):
            wait = min(c.max_backoff, c.backoff * 2 ** attempt)
            self._count(requests=1)
            try:
                response = self._client().post("/chat/completions", json=body)
            except httpx.TimeoutException:
                last = EndpointError("timeout", f"no answer within {c.timeout:g} s")
            except httpx.TransportError as exc:
                last = EndpointError("connection", redact(f"{type(exc).__name__}: {exc}", c.api_key)[:200])
            else:
                if response.status_code == 200:
                    return self._answer_text(response)
                text = redact(response.text, c.api_key)[:200].replace("\n", " ")
                hint = " (check the API key)" if response.status_code in (401, 403) else ""
                last = EndpointError("http", f"HTTP {response.status_code}{hint}: {text}")
                if response.status_code not in RETRY_STATUS:
                    raise last
                after = response.headers.get("retry-after", "").strip()
                if re.fullmatch(r"\d+(\.\d+)?", after):
                    wait = min(float(after), c.max_backoff)
            if attempt < c.retries:
                log.info("%s: %s, retry %d of %d in %.2f s", self.who, last, attempt + 1, c.retries, wait)
                self._sleep(wait)
        assert last is not None
        raise EndpointError(last.kind, f"{last.reason} (after {c.retries + 1} tries)")

    def _answer_text(self, response) -> str:
        try:
            data = response.json()
            choice = data["choices"][0]
            message = choice.get("message") or {}
        except (ValueError, KeyError, IndexError, TypeError, AttributeError):
            raise EndpointError("malformed", "the response is not a chat completion") from None
        if message.get("refusal") or choice.get("finish_reason") == "content_filter":
            reason = message.get("refusal") or "content filter"
            raise EndpointError("refused", redact(str(reason), self.config.api_key)[:200])
        content = message.get("content")
        if isinstance(content, list):  # some servers return content parts
            content = "".join(p.get("text", "") for p in content if isinstance(p, dict))
        if not isinstance(content, str) or not content.strip():
            raise EndpointError("malformed", "empty answer")
        return content

    def _one(self, request: ChatRequest, parse: Callable[[str], T] | None) -> Outcome[T]:
        parse = request.parse or parse
        if parse is None:
            raise TypeError("complete_many needs a parser, for all requests or in each ChatRequest")
        key = AnswerCache.key(self.config.model, self.prompt_version, request.content)
        if self.cache is not None and (hit := self.cache.get(key)) is not None:
            try:
                value = parse(hit)
            except MalformedAnswer:
                pass  # a stale entry (a parser changed without its prompt version): ask again
            else:
                self._count(cache_hits=1)
                return Outcome(value, cached=True)
        try:
            text = self._post(self._payload(request))
            try:
                value = parse(text)
            except MalformedAnswer as exc:
                raise EndpointError("malformed", redact(str(exc), self.config.api_key)[:200]) from None
        except EndpointError as exc:
            self._count(errors=1)
            return Outcome(error=exc)
        if self.cache is not None:
            self.cache.put(key, text, self.config.model, self.prompt_version)
        return Outcome(value)

    # -- many requests ---------------------------------------------------------------------------------------
    def complete_many(self, requests: Sequence[ChatRequest], parse: Callable[[str], T] | None = None,
                      ) -> list[Outcome[T]]:
        """One `Outcome` per request, in order, at most `concurrency` in flight."""
        if not requests:
            return []
        workers = min(self.config.concurrency, len(requests))
        if workers == 1:
            return [self._one(r, parse) for r in requests]
        with ThreadPoolExecutor(max_workers=workers, thread_name_prefix=f"fc-{self.who}") as pool:
            return list(pool.map(lambda r: self._one(r, parse), requests))


# -- answers and images shared by the plugins -----------------------------------------------------------------
def json_object(text: str) -> dict[str, Any]:
    """The JSON object in an answer, tolerating a ```json fence or words around it (local models add them);
    MalformedAnswer when there is none."""
    text = text.strip()
    fence = re.search(r"```(?:json)?\s*(.*?)```", text, re.S)
    if fence:
        text = fence.group(1).strip()
    try:
        data = json.loads(text)
    except ValueError:
        start, end = text.find("{"), text.rfind("}")
        if start < 0 or end <= start:
            raise MalformedAnswer(f"no JSON object in {text[:80]!r}") from None
        try:
            data = json.loads(text[start:end + 1])
        except ValueError:
            raise MalformedAnswer(f"no JSON object in {text[:80]!r}") from None
    if not isinstance(data, dict):
        raise MalformedAnswer(f"expected a JSON object, got {type(data).__name__}")
    return data


def png_data_url(image, max_side: int = 0) -> str:
    """A uint8 H×W×3 array as a PNG data URL (what OpenAI-style servers take for `image_url`), downscaled
    so its longer side is at most `max_side` (0: as it is)."""
    from PIL import Image

    im = Image.fromarray(image)
    if max_side and max(im.size) > max_side:
        scale = max_side / max(im.size)
        im = im.resize((max(1, round(im.width * scale)), max(1, round(im.height * scale))), Image.BILINEAR)
    buf = io.BytesIO()
    im.save(buf, format="PNG")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def vision_message(text: str, image, max_side: int = 0) -> dict[str, Any]:
    """A user message with an image and a question."""
    return {"role": "user", "content": [{"type": "image_url", "image_url": {"url": png_data_url(image, max_side)}},
                                        {"type": "text", "text": text}]}
