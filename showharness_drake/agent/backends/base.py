"""The one protocol the harness talks to, whatever model sits behind it.

A role of the harness (planner, controller, ...) builds a `ModelRequest`, hands
it to a `ModelBackend` and gets a `ModelResponse` back. Which provider answers
is the backend's business (see openai_compat.py, gemini.py, anthropic.py);
`complete_text`, `complete_json` and `complete_token` turn the answer into
what the role needs and raise `MalformedAnswerError` when it is not there.

Every failure is a `BackendError` subclass whose message says what to do next.
"""

from __future__ import annotations

import dataclasses
import json
import re
import string
from collections.abc import Mapping
from typing import Protocol, runtime_checkable

import numpy as np

import showharness_drake.agent.backends.json_limits as json_limits

RESPONSE_KINDS = ("text", "json", "token")
# "none" asks for thinking to be switched off where the provider has a switch;
# None means "send nothing, the provider's default applies".
EFFORTS = ("none", "low", "medium", "high")


# --------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------

class BackendError(Exception):
    """Base class: a model call failed. The message says what to do next."""

    def __init__(self, message: str, *, provider: str | None = None,
                 status: int | None = None):
        super().__init__(message)
        self.provider = provider
        self.status = status


class AuthenticationError(BackendError):
    """HTTP 401/403: the key was refused (never retried)."""

    def __init__(self, message: str, *, env_var: str | None = None, **kw):
        super().__init__(message, **kw)
        self.env_var = env_var


class BadRequestError(BackendError):
    """HTTP 400 (and other non-retryable 4xx): the provider refused the request."""

    def __init__(self, message: str, *, provider_message: str = "", **kw):
        super().__init__(message, **kw)
        self.provider_message = provider_message


class StructuredDecodingRefusedError(BadRequestError):
    """HTTP 400 about the JSON schema the request carried: the server does not
    decode under one (the profile's structured_output: false turns it off)."""


class RateLimitError(BackendError):
    """HTTP 429 on every attempt (raised only after the retries ran out)."""

    def __init__(self, message: str, *, attempts: int = 0, **kw):
        super().__init__(message, **kw)
        self.attempts = attempts


class ServerError(BackendError):
    """HTTP 5xx (or 408/409/425) on every attempt."""

    def __init__(self, message: str, *, attempts: int = 0, **kw):
        super().__init__(message, **kw)
        self.attempts = attempts


class BackendTimeoutError(BackendError):
    """No answer within the profile's timeout_s, on every attempt."""

    def __init__(self, message: str, *, attempts: int = 0, **kw):
        super().__init__(message, **kw)
        self.attempts = attempts


class BackendUnavailableError(BackendError):
    """The server could not be reached at all (connection refused, DNS...)."""

    def __init__(self, message: str, *, attempts: int = 0, **kw):
        super().__init__(message, **kw)
        self.attempts = attempts


class ResponseTooLargeError(BackendError):
    """The answer's body passed the profile's max_response_bytes (never retried:
    nothing of it is kept, logged or cached)."""

    def __init__(self, message: str, *, limit: int = 0, **kw):
        super().__init__(message, **kw)
        self.limit = limit


class MalformedAnswerError(BackendError):
    """The provider answered, but not with what was asked for.

    `raw_text` is what came back (the assistant text, or the HTTP body when the
    body itself was broken); `response` is the ModelResponse when there is one,
    so the caller can still log usage and cost."""

    def __init__(self, message: str, *, raw_text: str = "", response=None, **kw):
        super().__init__(message, **kw)
        self.raw_text = raw_text
        self.response = response


class CacheMissError(BackendError):
    """Replay mode was asked for a request that is not in the cache."""

    def __init__(self, message: str, *, request_hash: str = "", **kw):
        super().__init__(message, **kw)
        self.request_hash = request_hash


class MissingKeyError(BackendError):
    """The environment variable the profile names for the key is not set."""

    def __init__(self, message: str, *, env_var: str = "", **kw):
        super().__init__(message, **kw)
        self.env_var = env_var


# --------------------------------------------------------------------------
# Request / response
# --------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True, eq=False)
class ModelRequest:
    """What one role asks of a model.

    images: (view name, HxWx3 uint8 RGB) pairs, sent in this order before the
    prompt (a mapping view -> image is accepted too). response: "text", "json"
    (a JSON object is expected) or "token" (exactly one of `alphabet`).
    effort: None leaves thinking at the provider's default (or the profile's
    effort when the profile sets one); "none" | "low" | "medium" | "high".
    """

    role: str
    prompt: str
    images: tuple[tuple[str, np.ndarray], ...] = ()
    system: str | None = None
    max_tokens: int = 1024
    temperature: float | None = None
    effort: str | None = None
    response: str = "text"
    alphabet: tuple[str, ...] | None = None
    json_schema: dict | None = None

    def __post_init__(self):
        images = self.images
        if isinstance(images, Mapping):
            images = tuple(images.items())
        images = tuple((str(name), img) for name, img in images)
        for name, img in images:
            if not isinstance(img, np.ndarray) or img.ndim != 3 or img.shape[2] != 3:
                raise ValueError(
                    f"ModelRequest.images[{name!r}]: expected an HxWx3 RGB array, got "
                    f"{getattr(img, 'shape', type(img).__name__)}")
            if img.dtype != np.uint8:
                raise ValueError(
                    f"ModelRequest.images[{name!r}]: expected dtype uint8, got {img.dtype}")
        object.__setattr__(self, "images", images)
        if self.alphabet is not None:
            object.__setattr__(self, "alphabet", tuple(str(a) for a in self.alphabet))
        if self.response not in RESPONSE_KINDS:
            raise ValueError(
                f"ModelRequest.response: {self.response!r} is not one of {RESPONSE_KINDS}")
        if self.effort is not None and self.effort not in EFFORTS:
            raise ValueError(
                f"ModelRequest.effort: {self.effort!r} is not one of {EFFORTS} or None")
        if self.max_tokens < 1:
            raise ValueError(f"ModelRequest.max_tokens must be >= 1, got {self.max_tokens}")


@dataclasses.dataclass(frozen=True)
class Usage:
    prompt_tokens: int = 0
    completion_tokens: int = 0   # includes thinking tokens where the provider bills them
    total_tokens: int = 0


@dataclasses.dataclass
class ModelResponse:
    text: str
    usage: Usage
    cost_usd: float | None
    latency_s: float
    model: str
    provider: str
    cached: bool
    request_hash: str
    raw: dict                     # the provider's response JSON
    request_record: dict          # what was sent (no key, no headers, no image data)
    finish_reason: str | None = None


@runtime_checkable
class ModelBackend(Protocol):
    provider: str
    model: str

    def complete(self, request: ModelRequest) -> ModelResponse: ...


# --------------------------------------------------------------------------
# Answer parsing
# --------------------------------------------------------------------------

_FENCE_RE = re.compile(r"```[ \t]*(?:json|JSON|json5)?[ \t]*\r?\n?(.*?)```", re.DOTALL)
_DECODER = json.JSONDecoder()


def extract_json_object(text: str) -> dict | None:
    """The first JSON object in `text`, or None.

    Fenced blocks (```json ... ```) are tried first, then every '{' in order;
    prose around the object is ignored."""
    if not isinstance(text, str):
        return None
    for block in _FENCE_RE.findall(text):
        found = _scan_for_object(block)
        if found is not None:
            return found
    return _scan_for_object(text)


def _scan_for_object(text: str) -> dict | None:
    """An object nested past json_limits.MAX_DEPTH is no answer: one the
    decoder could not finish ends the scan (each '{' inside it would recurse
    as deep again), one it did is skipped whole."""
    start = text.find("{")
    while start != -1:
        try:
            value, end = _DECODER.raw_decode(text, start)
        except json.JSONDecodeError:
            value, end = None, start + 1
        except RecursionError:
            return None
        if isinstance(value, dict):
            try:
                json_limits.check_depth(value)
                return value
            except json_limits.TooDeepError:
                pass
        start = text.find("{", max(end, start + 1))
    return None


# What may wrap a token answer: whitespace, quotes of every kind, punctuation.
_WRAPPERS = frozenset(string.whitespace + string.punctuation + "‘’“”«»„‚′″…·•–—\u00a0")


def parse_token(text: str, alphabet) -> str | None:
    """The alphabet member `text` is, after peeling off whitespace, quotes and
    punctuation around it and ignoring case; None when it is none of them.

    Peeling stops as soon as a member matches, so members that themselves end
    in punctuation ("MV_FWD+MV_LEFT", "STOP.") survive. An exact-case match wins
    over a case-insensitive one."""
    if not isinstance(text, str) or not alphabet:
        return None
    members = [str(a) for a in alphabet]
    exact = {m: m for m in members}
    folded: dict[str, str] = {}
    for m in members:
        folded.setdefault(m.strip().casefold(), m)
    n = len(text)
    lead = 0
    while lead < n and text[lead] in _WRAPPERS:
        lead += 1
    trail = n
    while trail > lead and text[trail - 1] in _WRAPPERS:
        trail -= 1
    best: str | None = None
    best_len = -1
    # Every split of the wrapper prefix/suffix; keep the longest candidate.
    for i in range(0, lead + 1):
        for j in range(n, trail - 1, -1):
            if j <= i:
                continue
            cand = text[i:j]
            if len(cand) <= best_len:
                continue
            hit = exact.get(cand) or folded.get(cand.casefold())
            if hit is not None:
                best, best_len = hit, len(cand)
    return best


# --------------------------------------------------------------------------
# Helpers the roles call
# --------------------------------------------------------------------------

def _cutoff_hint(response: ModelResponse) -> str:
    reason = (response.finish_reason or "").lower()
    if reason in ("length", "max_tokens"):
        return (" The answer was cut off at the token limit: raise max_tokens "
                "(request or profile) or lower the thinking effort.")
    return ""


def complete_text(backend: ModelBackend, request: ModelRequest) -> tuple[str, ModelResponse]:
    """The answer text; MalformedAnswerError when the model said nothing."""
    response = backend.complete(request)
    if not response.text.strip():
        raise MalformedAnswerError(
            f"{response.provider} model {response.model} returned an empty answer for role "
            f"{request.role!r} (finish reason {response.finish_reason!r})."
            + (_cutoff_hint(response) or " Check the prompt, or retry with another model."),
            raw_text=response.text, response=response, provider=response.provider)
    return response.text, response


def complete_json(backend: ModelBackend, request: ModelRequest) -> tuple[dict, ModelResponse]:
    """The first JSON object in the answer (fences and prose around it are fine)."""
    if request.response != "json":
        request = dataclasses.replace(request, response="json")
    text, response = complete_text(backend, request)
    value = extract_json_object(text)
    if value is None:
        raise MalformedAnswerError(
            f"{response.provider} model {response.model} was asked for a JSON object "
            f"(role {request.role!r}) but its answer contains none: {text[:200]!r}."
            + (_cutoff_hint(response) or " Make the prompt ask for one JSON object, "
               "or give the request a json_schema."),
            raw_text=text, response=response, provider=response.provider)
    return value, response


def complete_token(backend: ModelBackend, request: ModelRequest,
                   alphabet) -> tuple[str, ModelResponse]:
    """Exactly one member of `alphabet` (whitespace, quotes, punctuation and case
    around it are forgiven); the member is returned as spelled in `alphabet`."""
    alphabet = tuple(str(a) for a in alphabet)
    if not alphabet:
        raise ValueError("complete_token needs a non-empty alphabet")
    if request.response != "token" or request.alphabet != alphabet:
        request = dataclasses.replace(request, response="token", alphabet=alphabet)
    text, response = complete_text(backend, request)
    token = parse_token(text, alphabet)
    if token is None:
        shown = ", ".join(alphabet[:20]) + (", ..." if len(alphabet) > 20 else "")
        raise MalformedAnswerError(
            f"{response.provider} model {response.model} answered {text[:200]!r} for role "
            f"{request.role!r}, which is not exactly one of: {shown}."
            + (_cutoff_hint(response) or " Make the prompt ask for the bare token, or use a "
               "provider with guided decoding (vllm)."),
            raw_text=text, response=response, provider=response.provider)
    return token, response
