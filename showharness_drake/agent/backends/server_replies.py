"""What the harness makes of a provider's reply before it trusts it: the API
key scrubbed out of whatever the server echoed, the wait a Retry-After asks
for, the provider's own error message, and URLs fit to be recorded. Pure
functions over bytes, headers and strings (http_backend.py applies them)."""

from __future__ import annotations

import datetime
import email.utils
import json
import urllib.parse

import httpx

import showharness_drake.agent.backends.json_limits as json_limits

# What stands in for the API key wherever a server echoed it back. A "key" this
# short is no secret, and scrubbing it would mangle ordinary answers.
REDACTED = "[REDACTED]"
MIN_SECRET_CHARS = 4


def redact_url(url: str) -> str:
    """The URL without user:password@ and without a query string: either may
    carry a credential, and recorded URLs end up in logs and cache files."""
    parts = urllib.parse.urlsplit(url)
    netloc = parts.hostname or ""
    if parts.port:
        netloc += f":{parts.port}"
    return urllib.parse.urlunsplit((parts.scheme, netloc, parts.path, "", ""))


def parse_retry_after(headers, now: datetime.datetime | None = None) -> float | None:
    """Seconds to wait from Retry-After (delta seconds or an HTTP date), or from
    retry-after-ms when a provider sends that instead; None when absent."""
    ms = headers.get("retry-after-ms") if headers is not None else None
    if ms:
        try:
            return max(0.0, float(ms) / 1000.0)
        except ValueError:
            pass
    value = headers.get("retry-after") if headers is not None else None
    if not value:
        return None
    value = value.strip()
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError, IndexError):
        return None
    if when is None:
        return None
    if when.tzinfo is None:
        when = when.replace(tzinfo=datetime.timezone.utc)
    now = now or datetime.datetime.now(datetime.timezone.utc)
    return max(0.0, (when - now).total_seconds())


def redact_value(value, secret: str):
    """`value` (decoded JSON) with `secret` replaced in every string, keys too."""
    if isinstance(value, str):
        return value.replace(secret, REDACTED)
    if isinstance(value, list):
        return [redact_value(v, secret) for v in value]
    if isinstance(value, dict):
        return {redact_value(k, secret): redact_value(v, secret) for k, v in value.items()}
    return value


def redact_body(data: bytes, secret: str | None) -> bytes:
    """The body with every copy of `secret` replaced by REDACTED, also copies
    that JSON escapes hide (a JSON body is decoded, scrubbed and encoded again)."""
    if not secret or len(secret) < MIN_SECRET_CHARS:
        return data
    try:
        value = json_limits.loads(data)
    except ValueError:      # not JSON, or too deep to walk: scrubbed as text
        return data.decode("utf-8", errors="replace").replace(secret, REDACTED).encode("utf-8")
    return json.dumps(redact_value(value, secret), ensure_ascii=False).encode("utf-8")


def provider_error_message(response: httpx.Response) -> str:
    """The provider's own error message (OpenAI, Gemini and Anthropic all nest
    it as error.message), else the start of the body."""
    try:
        body = json_limits.loads(response.content)
    except ValueError:
        return response.text.strip()[:500]
    if isinstance(body, dict):
        err = body.get("error")
        if isinstance(err, dict) and err.get("message"):
            return str(err["message"])
        if isinstance(err, str) and err:
            return err
        if body.get("message"):
            return str(body["message"])
        if body.get("detail"):
            return str(body["detail"])
    return json.dumps(body)[:500]
