"""A disk cache of model answers, so an episode can be replayed bit for bit.

One JSON file per entry, `<hash>.json`, holding the request record (what was
sent, without image data or credentials), the provider's raw response and the
parsed answer. The hash covers the provider, base URL, model and the exact
request body that would be sent (images included, as the base64 of the very
JPEG bytes), never the API key or headers. A loopback base URL is keyed
without its port (see cache_base_url).
"""

from __future__ import annotations

import datetime
import hashlib
import json
import os
import tempfile
import urllib.parse
from pathlib import Path

import showharness_drake.agent.backends.json_limits as json_limits
from showharness_drake.durable import strict_json

CACHE_MODES = ("readwrite", "replay")
CACHE_FORMAT = 1


def canonical_json(value) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False,
                      allow_nan=False)


_LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1", "[::1]", "0.0.0.0")


def cache_base_url(base_url: str) -> str:
    """The base URL as it enters the cache key: lower-case scheme and host, no
    trailing slash, and for a server on this machine (127.0.0.1, localhost,
    ::1) no port either, so that a recording replays after a local server (or
    a test's loopback server) comes back on another port."""
    parts = urllib.parse.urlsplit(base_url.strip())
    host = (parts.hostname or "").lower()
    if host in _LOOPBACK_HOSTS or host.startswith("127."):
        netloc = "loopback"
    else:
        netloc = host + (f":{parts.port}" if parts.port else "")
    return urllib.parse.urlunsplit((parts.scheme.lower(), netloc, parts.path.rstrip("/"), "", ""))


def request_hash(provider: str, base_url: str, model: str, body: dict) -> str:
    """sha256 of the canonical JSON of (provider, base URL, model, body)."""
    payload = canonical_json({"provider": provider, "base_url": cache_base_url(base_url),
                              "model": model, "body": body})
    return hashlib.sha256(payload.encode("utf-8")).hexdigest()


class ResponseCache:
    """mode "readwrite": read through, write on a miss. mode "replay": read only;
    a miss raises CacheMissError before anything touches the network."""

    def __init__(self, directory, mode: str = "readwrite"):
        if mode not in CACHE_MODES:
            raise ValueError(f"ResponseCache mode {mode!r} is not one of {CACHE_MODES}")
        self.directory = Path(directory)
        self.mode = mode
        if mode == "readwrite":
            self.directory.mkdir(parents=True, exist_ok=True)
        self.hits = 0
        self.misses = 0

    @property
    def replay(self) -> bool:
        return self.mode == "replay"

    def path(self, key: str) -> Path:
        return self.directory / f"{key}.json"

    def get(self, key: str) -> dict | None:
        """The stored entry, or None (a missing or unreadable file is a miss)."""
        p = self.path(key)
        try:
            entry = json_limits.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError):   # a JSON bomb of a file too
            self.misses += 1
            return None
        if not isinstance(entry, dict) or entry.get("key") != key or "raw" not in entry:
            self.misses += 1
            return None
        self.hits += 1
        return entry

    def put(self, key: str, entry: dict) -> Path | None:
        """Write atomically (temp file in the same folder, then os.replace)."""
        if self.replay:
            return None
        entry = dict(entry, key=key, format=CACHE_FORMAT,
                     stored_at=datetime.datetime.now(datetime.timezone.utc).isoformat())
        text = strict_json(entry, indent=1, sort_keys=True, ensure_ascii=False)
        self.directory.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{key[:16]}.", suffix=".tmp", dir=self.directory)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.path(key))
        except BaseException:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise
        return self.path(key)

    def __len__(self) -> int:
        if not self.directory.is_dir():
            return 0
        return sum(1 for _ in self.directory.glob("*.json"))
