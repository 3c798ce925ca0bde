"""What a failed model call tells the user: one BackendError per way to fail,
its message saying what to do next.

The HTTP machinery (http_backend.py) decides *that* a call failed (a 4xx, the
retries ran out, an oversized body); these functions say *what* failed, from
the backend's profile and the server's answer.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import httpx

from showharness_drake.agent.backends.base import (
    AuthenticationError,
    BackendError,
    BackendTimeoutError,
    BackendUnavailableError,
    BadRequestError,
    RateLimitError,
    ResponseTooLargeError,
    ServerError,
    StructuredDecodingRefusedError,
)
from showharness_drake.agent.backends.server_replies import provider_error_message, redact_url
from showharness_drake.agent.backends.structured import refuses_schema

if TYPE_CHECKING:
    from showharness_drake.agent.backends.http_backend import HTTPBackend


def too_large(backend: "HTTPBackend", status: int, how: str) -> ResponseTooLargeError:
    limit = backend.profile.max_response_bytes
    return ResponseTooLargeError(
        f"{backend.provider} sent an answer (HTTP {status}) larger than max_response_bytes="
        f"{limit} ({how}); nothing of it was kept. No model answer is that long: check that "
        f"base_url ({redact_url(backend.base_url)}) is a model API, or raise max_response_bytes "
        f"in the profile.", limit=limit, provider=backend.provider, status=status)


def what_failed(backend: "HTTPBackend", last: tuple[str, object]) -> str:
    kind, what = last
    if kind == "timeout":
        return f"no whole answer within timeout_s={backend.profile.timeout_s:g} s"
    if kind == "unavailable":
        return f"cannot connect ({type(what).__name__})"
    return f"HTTP {what.status_code}"   # type: ignore[union-attr]


def client_error(backend: "HTTPBackend", resp: httpx.Response, structured: bool) -> BackendError:
    """A 4xx that is not retried; `structured`: the request carried a JSON schema."""
    status = resp.status_code
    message = provider_error_message(resp)
    special = backend._classify_client_error(resp, message)
    if special is not None:
        return special
    if status in (401, 403):
        return auth_error(backend, status, message)
    if structured and refuses_schema(status, message):
        return StructuredDecodingRefusedError(
            f"{backend.provider} refused the request's JSON schema for structured decoding "
            f"(HTTP {status}): {message} -- where this server or model ({backend.model!r}) "
            f"does not decode under a schema, set `structured_output: false` in the backend "
            f"profile (the prompt's contract and the repair request still apply), or use a "
            f"server that supports it.",
            provider_message=message, provider=backend.provider, status=status)
    if status == 404:
        hint = (f"check base_url ({redact_url(backend.base_url)}) and the model name "
                f"{backend.model!r} in the profile")
    else:
        hint = (f"check the model name {backend.model!r} and the request parameters "
                f"(effort, max_tokens, response format) in the profile")
    return BadRequestError(
        f"{backend.provider} refused the request (HTTP {status}): {message} -- {hint}.",
        provider_message=message, provider=backend.provider, status=status)


def auth_error(backend: "HTTPBackend", status: int, message: str) -> AuthenticationError:
    if backend.api_key_env:
        todo = f"check the key in environment variable {backend.api_key_env}"
    else:
        todo = ("the server wants a key but the profile names none: set api_key_env in "
                "the profile and export that variable")
    return AuthenticationError(
        f"{backend.provider} rejected the credentials (HTTP {status}): {message} -- {todo}.",
        env_var=backend.api_key_env, provider=backend.provider, status=status)


def final_error(backend: "HTTPBackend", url: str, last: tuple[str, object],
                attempts: int) -> BackendError:
    """The error once every attempt failed the same retryable way."""
    kind, what = last
    provider = backend.provider
    tries = f"{attempts} attempt{'s' if attempts != 1 else ''}"
    if kind == "timeout":
        return BackendTimeoutError(
            f"{provider} gave no whole answer within timeout_s="
            f"{backend.profile.timeout_s:g} s, the limit of each attempt from connecting to the "
            f"last byte ({tries}, {url}). Raise timeout_s in the profile, lower the effort "
            f"or max_tokens, or check that the server is not overloaded.",
            attempts=attempts, provider=provider)
    if kind == "unavailable":
        return BackendUnavailableError(
            f"cannot reach {provider} at {url} ({tries}): {type(what).__name__}: "
            f"{backend._redact_text(str(what))}. Is the server running and is base_url right? "
            f"(a local vllm/sglang/ollama server must be started first)",
            attempts=attempts, provider=provider)
    resp: httpx.Response = what  # type: ignore[assignment]
    message = provider_error_message(resp)
    if resp.status_code == 429:
        return RateLimitError(
            f"{provider} is still rate-limiting after {tries} (HTTP 429): {message}. "
            f"Wait and rerun, slow the episode down, or raise max_retries in the profile.",
            attempts=attempts, provider=provider, status=429)
    return ServerError(
        f"{provider} failed with HTTP {resp.status_code} on all {tries}: {message}. "
        f"The provider is in trouble: try again later or use another profile.",
        attempts=attempts, provider=provider, status=resp.status_code)
