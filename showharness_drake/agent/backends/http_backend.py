"""The machinery every HTTP backend shares: key, images, retries, cache, usage.

A provider module subclasses `HTTPBackend` and supplies four things: the
endpoint path, the auth headers, the request body (built from the request, the
effective settings and the encoded images) and the parsing of the response
JSON into (text, usage, finish reason). Everything else lives here, once.

What a hostile or broken server can do is bounded here too: each attempt
ends by the profile's timeout_s however slowly the server sends (deadline.py),
its body is read only up to max_response_bytes, every wait between attempts is
cut to max_wait_s and announced when it is long, and a server that echoes
the API key has it replaced by REDACTED before anything is parsed, logged or
cached.
"""

from __future__ import annotations

import abc
import dataclasses
import json
import os
import random
import sys
import threading
import time
from typing import TYPE_CHECKING, Callable

import httpx

from showharness_drake.agent.backends.base import (
    BackendError,
    BackendUnavailableError,
    CacheMissError,
    MalformedAnswerError,
    MissingKeyError,
    ModelRequest,
    ModelResponse,
    Usage,
)
import showharness_drake.agent.backends.call_errors as call_errors
import showharness_drake.agent.backends.json_limits as json_limits
from showharness_drake.agent.backends.server_replies import (
    MIN_SECRET_CHARS, REDACTED, parse_retry_after, redact_body, redact_url)
from showharness_drake.agent.backends.cache import ResponseCache, request_hash
from showharness_drake.agent.backends.deadline import Deadlines, DeadlineTransport
from showharness_drake.agent.backends.endpoints import shared_pool
from showharness_drake.agent.backends.images import EncodedImage, encode_image
from showharness_drake.agent.backends.usage import cost_usd

if TYPE_CHECKING:
    from showharness_drake.agent.backends.profiles import BackendProfile

# Retried statuses (plus every 5xx); anything else 4xx fails at once.
RETRYABLE_STATUS = frozenset({408, 409, 425, 429})
BACKOFF_BASE_S = 0.5
BACKOFF_CAP_S = 20.0
# A wait this long or longer is announced: a silent pause looks like a hang.
ANNOUNCE_WAIT_S = 2.0

# Extra room added to the wire token limit when thinking is on, for providers
# whose limit counts thinking tokens too (so the answer keeps its own budget).
THINKING_HEADROOM = {"low": 1024, "medium": 4096, "high": 16000}

_FROM_ENV = object()


@dataclasses.dataclass(frozen=True)
class Settings:
    """The effective parameters of one call: temperature and effort from the
    request when it sets them, else from the profile; max_tokens is the larger
    of the two (the profile's value is a floor)."""

    max_tokens: int            # the answer's own budget
    temperature: float | None
    effort: str | None         # None | "none" | "low" | "medium" | "high"
    json_schema: dict | None = None   # sent for structured decoding (None: the profile's off)

    @property
    def thinking(self) -> bool:
        return self.effort not in (None, "none")

    def wire_max_tokens(self) -> int:
        """The limit to send where thinking tokens count against it."""
        return self.max_tokens + (THINKING_HEADROOM[self.effort] if self.thinking else 0)


def _print_wait(message: str) -> None:
    print(f"waiting: {message}", file=sys.stderr, flush=True)


class HTTPBackend(abc.ABC):
    """Base class of the provider backends (see ModelBackend in base.py)."""

    provider: str
    model: str

    def __init__(self, profile: "BackendProfile", *, api_key=_FROM_ENV,
                 cache: ResponseCache | None = None,
                 sleep: Callable[[float], None] = time.sleep,
                 client: httpx.Client | None = None,
                 rng: random.Random | None = None, seed: int | None = None,
                 announce: Callable[[str], None] = _print_wait):
        profile.validate()
        self.profile = profile
        self.provider = profile.provider
        self.model = profile.model
        # The first endpoint names the server in records and cache keys: the
        # replicas serve one model, so an answer does not depend on which one gave it.
        self.base_url = profile.resolved_base_url()
        self.endpoints = shared_pool(profile.resolved_base_urls(), profile.max_concurrent_calls)
        self.api_key_env = profile.api_key_env
        self.cache = cache
        self.sleep = sleep
        self.announce = announce    # told of every long wait, what it waits for
        self.rng = rng if rng is not None else random.Random(seed)
        self._api_key = self._resolve_key(api_key)
        self._owns_client = client is None
        self._client = client   # made on first use: replay never needs one
        self._client_lock = threading.Lock()
        self._deadlines = Deadlines()

    @property
    def client(self) -> httpx.Client:
        with self._client_lock:   # a backend may be shared by threads: one client
            if self._client is None:
                self._client = httpx.Client(timeout=httpx.Timeout(self.profile.timeout_s),
                                            transport=DeadlineTransport(self._deadlines))
            return self._client

    # -- key ---------------------------------------------------------------

    def _resolve_key(self, api_key) -> str | None:
        if api_key is not _FROM_ENV:
            return api_key
        env = self.api_key_env
        if not env:
            return None
        key = os.environ.get(env, "")
        if key:
            return key
        if self.cache is not None and self.cache.replay:
            return None  # replay never sends anything, so no key is needed
        raise MissingKeyError(
            f"backend {self.provider!r} (model {self.model}) needs an API key in environment "
            f"variable {env}, which is not set: export {env}=<your key>, or choose a profile "
            f"that needs none (vllm, sglang, ollama), or replay from a response cache.",
            env_var=env, provider=self.provider)

    # -- hooks for the provider modules -----------------------------------

    @abc.abstractmethod
    def _path(self, request: ModelRequest) -> str:
        ...

    @abc.abstractmethod
    def _auth_headers(self) -> dict[str, str]:
        ...

    @abc.abstractmethod
    def _build_body(self, request: ModelRequest, s: Settings,
                    images: tuple[EncodedImage, ...], redact: bool) -> dict:
        """The JSON body; with redact=True the image data is left out (for the log)."""
        ...

    @abc.abstractmethod
    def _parse(self, raw: dict) -> tuple[str, Usage, str | None]:
        """(answer text, usage, finish reason) from the provider's JSON."""
        ...

    def _classify_client_error(self, response: httpx.Response, message: str) -> BackendError | None:
        """A provider may map a 4xx to something more precise (Gemini's bad key is a 400)."""
        return None

    # -- the call ------------------------------------------------------------

    def settings(self, request: ModelRequest) -> Settings:
        p = self.profile
        return Settings(
            max_tokens=max(int(request.max_tokens), int(p.max_tokens)),
            temperature=request.temperature if request.temperature is not None else p.temperature,
            effort=request.effort if request.effort is not None else p.effort,
            json_schema=request.json_schema if p.structured_output else None)

    def encode_images(self, request: ModelRequest) -> tuple[EncodedImage, ...]:
        return tuple(encode_image(view, rgb, self.profile.image_size, self.profile.jpeg_quality)
                     for view, rgb in request.images)

    def url(self, request: ModelRequest) -> str:
        return self.base_url + self._path(request)

    def request_record(self, request: ModelRequest, s: Settings,
                       images: tuple[EncodedImage, ...]) -> dict:
        return {
            "provider": self.provider,
            "base_url": redact_url(self.base_url),
            "url": redact_url(self.url(request)),
            "model": self.model,
            "role": request.role,
            "response": request.response,
            "system": request.system,
            "prompt": request.prompt,
            "alphabet": list(request.alphabet) if request.alphabet is not None else None,
            "json_schema": s.json_schema,
            "parameters": {
                "max_tokens": s.max_tokens,
                "temperature": s.temperature,
                "effort": s.effort,
                "image_size": self.profile.image_size,
                "jpeg_quality": self.profile.jpeg_quality,
                "timeout_s": self.profile.timeout_s,
                "max_retries": self.profile.max_retries,
                "max_wait_s": self.profile.max_wait_s,
                "max_response_bytes": self.profile.max_response_bytes,
            },
            "images": [img.record() for img in images],
            "body": self._build_body(request, s, images, redact=True),
        }

    def complete(self, request: ModelRequest) -> ModelResponse:
        s = self.settings(request)
        images = self.encode_images(request)
        body = self._build_body(request, s, images, redact=False)
        key = request_hash(self.provider, self.model, body)
        record = self.request_record(request, s, images)
        record["request_hash"] = key

        t0 = time.perf_counter()
        if self.cache is not None:
            entry = self.cache.get(key)
            if entry is not None:
                return self._from_cache(entry, key, record, time.perf_counter() - t0)
            if self.cache.replay:
                raise CacheMissError(
                    f"replay mode: no cached answer for this {self.provider} request (role "
                    f"{request.role!r}, model {self.model}, hash {key[:16]}...) in "
                    f"{self.cache.directory}. The request differs from the recorded one "
                    f"(prompt, images, model or parameters changed?); record it again: the "
                    f"same command with --cache {self.cache.directory} in place of --replay.",
                    request_hash=key, provider=self.provider)

        raw, attempts, endpoint = self._post(self._path(request), body,
                                             structured=s.json_schema is not None)
        latency = time.perf_counter() - t0
        text, usage, finish = self._parse_checked(raw)
        record["attempts"] = attempts
        record["endpoint"] = redact_url(endpoint)
        response = ModelResponse(
            text=text, usage=usage,
            cost_usd=cost_usd(usage, self.profile.price_input_per_mtok,
                              self.profile.price_output_per_mtok),
            latency_s=latency, model=self.model, provider=self.provider, cached=False,
            request_hash=key, raw=raw, request_record=record, finish_reason=finish)
        if self.cache is not None:
            # What a replay needs to rebuild this body (no key: only its variable's name).
            self.cache.note_profile(dict(dataclasses.asdict(self.profile),
                                         base_url=redact_url(self.profile.base_url)))
            self.cache.put(key, {
                "provider": self.provider, "base_url": redact_url(self.base_url), "model": self.model,
                "request_record": record, "raw": raw, "text": text,
                "usage": dataclasses.asdict(usage), "finish_reason": finish,
                "latency_s": latency})
        return response

    def _from_cache(self, entry: dict, key: str, record: dict, latency: float) -> ModelResponse:
        raw = entry["raw"]
        if "text" in entry and isinstance(entry.get("usage"), dict):
            text = entry["text"]
            usage = Usage(**{k: int(entry["usage"].get(k, 0)) for k in
                             ("prompt_tokens", "completion_tokens", "total_tokens")})
            finish = entry.get("finish_reason")
        else:
            text, usage, finish = self._parse_checked(raw)
        record = dict(record, cached=True)
        return ModelResponse(
            text=text, usage=usage,
            cost_usd=cost_usd(usage, self.profile.price_input_per_mtok,
                              self.profile.price_output_per_mtok),
            latency_s=latency, model=self.model, provider=self.provider, cached=True,
            request_hash=key, raw=raw, request_record=record, finish_reason=finish)

    def _parse_checked(self, raw: dict) -> tuple[str, Usage, str | None]:
        try:
            return self._parse(raw)
        except BackendError:
            raise
        except (KeyError, IndexError, TypeError, AttributeError, ValueError) as e:
            raise MalformedAnswerError(
                f"{self.provider} answered HTTP 200 with JSON that is not a "
                f"{type(self).__name__} response ({type(e).__name__}: {e}); is base_url "
                f"({redact_url(self.base_url)}) the right API for provider {self.provider!r}?",
                raw_text=json.dumps(raw)[:2000], provider=self.provider) from None

    # -- HTTP with retries -------------------------------------------------

    def _headers(self) -> dict[str, str]:
        return {"content-type": "application/json", "accept": "application/json",
                **self._auth_headers()}

    def backoff(self, attempt: int, retry_after: float | None) -> float:
        """Full-jitter exponential backoff, never shorter than Retry-After,
        never longer than the profile's max_wait_s."""
        delay = self.rng.uniform(0.0, min(BACKOFF_CAP_S, BACKOFF_BASE_S * (2 ** attempt)))
        if retry_after is not None:
            delay = max(delay, retry_after)
        return min(delay, self.profile.max_wait_s)

    def _post(self, path: str, body: dict, structured: bool = False) -> tuple[dict, int, str]:
        """(the answer's JSON, attempts made, the base URL that answered). Each
        attempt takes an endpoint of the pool (and its slot) for its own duration;
        `structured`: the body carries a JSON schema (a 400 about it says so)."""
        content = json.dumps(body, ensure_ascii=False).encode("utf-8")
        headers = self._headers()
        attempts = int(self.profile.max_retries) + 1
        last: tuple[str, object] = ("none", None)
        url = self.base_url + path
        for attempt in range(attempts):
            retry_after = None
            try:
                with self.endpoints.endpoint() as base:
                    url = base + path
                    resp = self._attempt(url, content, headers)
            except httpx.UnsupportedProtocol as e:
                raise BackendUnavailableError(
                    f"cannot call {redact_url(url)}: {e}. base_url in the {self.provider} profile must start "
                    f"with http:// or https://.", provider=self.provider) from None
            except httpx.TimeoutException as e:
                last = ("timeout", e)
            except httpx.TransportError as e:   # refused, reset, DNS, protocol errors
                last = ("unavailable", e)
            except httpx.RequestError as e:     # e.g. a body that fails to decode
                last = ("unavailable", e)
            else:
                status = resp.status_code
                if 200 <= status < 300:
                    return self._decode(resp), attempt + 1, base
                if status in RETRYABLE_STATUS or status >= 500:
                    last = ("status", resp)
                    retry_after = parse_retry_after(resp.headers)
                else:
                    raise call_errors.client_error(self, resp, structured)
            if attempt + 1 < attempts:
                self._wait(self.backoff(attempt, retry_after), retry_after, last,
                           attempt + 2, attempts)
        raise call_errors.final_error(self, url, last, attempts)

    def _attempt(self, url: str, content: bytes, headers: dict[str, str]) -> httpx.Response:
        """One POST, over within timeout_s in all (connect to last byte) and read
        only up to max_response_bytes. Returns a detached copy of the response
        whose body has the API key redacted."""
        timeout = self.profile.timeout_s
        limit = self.profile.max_response_bytes
        client = self.client        # made (certificates loaded) before the clock starts
        deadline = time.monotonic() + timeout
        with self._deadlines.until(deadline), client.stream(
                "POST", url, content=content, headers=headers,
                timeout=httpx.Timeout(timeout)) as resp:
            declared = resp.headers.get("content-length", "")
            if declared.isdigit() and int(declared) > limit:
                raise call_errors.too_large(self, resp.status_code,
                                            f"it announced {int(declared)} bytes")
            chunks, size = [], 0
            for chunk in resp.iter_bytes():
                size += len(chunk)
                if size > limit:
                    raise call_errors.too_large(self, resp.status_code,
                                                f"reading stopped at {size} bytes")
                # Also checked here for a client passed in (no deadline transport).
                if time.monotonic() > deadline:
                    raise httpx.ReadTimeout("the attempt's total deadline (timeout_s) has "
                                            "passed", request=resp.request)
                chunks.append(chunk)
        kept = {k: v for k, v in resp.headers.items()
                if k.lower() not in ("content-encoding", "content-length", "transfer-encoding")}
        return httpx.Response(resp.status_code, headers=kept, request=resp.request,
                              content=redact_body(b"".join(chunks), self._api_key))

    def _wait(self, delay: float, retry_after: float | None, last: tuple[str, object],
              next_attempt: int, attempts: int) -> None:
        if delay >= ANNOUNCE_WAIT_S:
            asked = ""
            if retry_after is not None:
                cut = (f", cut to max_wait_s={self.profile.max_wait_s:g} s"
                       if retry_after > self.profile.max_wait_s else "")
                asked = f"; the server asked for {retry_after:.0f} s (Retry-After){cut}"
            self.announce(f"{self.provider} ({self.model}): {call_errors.what_failed(self, last)}; "
                          f"{delay:.0f} s before attempt {next_attempt} of {attempts}{asked}")
        self.sleep(delay)

    def _decode(self, resp: httpx.Response) -> dict:
        what = "is not a JSON object"
        try:
            raw = json_limits.loads(resp.content)
        except json_limits.TooDeepError as e:   # the server's fault, as a broken body
            raw, what = None, str(e)
        except ValueError:
            raw = None
        if not isinstance(raw, dict):
            raise MalformedAnswerError(
                f"{self.provider} answered HTTP {resp.status_code} with a body that {what} "
                f"({resp.headers.get('content-type', 'no content type')}, "
                f"{len(resp.content)} bytes): {resp.text[:200]!r}. Check that base_url "
                f"({redact_url(self.base_url)}) points at the API itself, not a proxy or web page.",
                raw_text=resp.text[:5000], provider=self.provider, status=resp.status_code)
        return raw

    def _redact_text(self, text: str) -> str:
        key = self._api_key
        return text.replace(key, REDACTED) if key and len(key) >= MIN_SECRET_CHARS else text

    # -- lifecycle -----------------------------------------------------------

    def close(self) -> None:
        if self._owns_client and self._client is not None:
            self._client.close()
            self._client = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __repr__(self) -> str:
        # Never shows the key.
        return f"{type(self).__name__}(provider={self.provider!r}, model={self.model!r}, " \
               f"base_url={redact_url(self.base_url)!r})"
