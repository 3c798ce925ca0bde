"""A disk cache of model answers, so an episode can be replayed bit for bit.

One JSON file per entry, `<hash>.json`, holding the request record (what was
sent, without image data or credentials), the provider's raw response and the
parsed answer. The hash covers what determines the answer: the provider, the
model and the exact request body that would be sent (images included, as the
base64 of the very JPEG bytes; the thinking effort where the provider takes it
in the body), never the base URL, the API key or headers, so a recording
replays against another endpoint of the same model, or none.

Next to the entries, `profiles/<hash>.json` keeps each backend profile that
recorded into the folder (no key: a profile names only the key's variable),
so a replay can rebuild the requests as they were sent (backends/replay.py).
"""

from __future__ import annotations

import datetime
import hashlib
import json
import os
import tempfile
from pathlib import Path

import showharness_drake.agent.backends.json_limits as json_limits
from showharness_drake.durable import strict_json

CACHE_MODES = ("readwrite", "replay")
CACHE_FORMAT = 2     # 2: the key no longer covers the base URL
PROFILES_DIR = "profiles"


def canonical_json(value) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False,
                      allow_nan=False)


def request_hash(provider: str, model: str, body: dict) -> str:
    """sha256 of the canonical JSON of (provider, model, body)."""
    payload = canonical_json({"provider": provider, "model": model, "body": body})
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
        _write_atomically(self.path(key), strict_json(entry, indent=1, sort_keys=True,
                                                      ensure_ascii=False))
        return self.path(key)

    def note_profile(self, profile: dict) -> None:
        """Keep the backend profile that records here (once per distinct profile)."""
        if self.replay:
            return
        text = strict_json(profile, indent=1, sort_keys=True, ensure_ascii=False)
        path = self.directory / PROFILES_DIR / f"{hashlib.sha256(text.encode()).hexdigest()[:16]}.json"
        if not path.exists():
            _write_atomically(path, text)

    def recorded_profiles(self) -> list[dict]:
        """The profiles that recorded here, oldest first (unreadable files left out)."""
        found = []
        for path in (self.directory / PROFILES_DIR).glob("*.json"):
            try:
                profile = json_limits.loads(path.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue
            if isinstance(profile, dict):
                found.append((path.stat().st_mtime, path.name, profile))
        return [profile for *_, profile in sorted(found, key=lambda f: f[:2])]

    def __len__(self) -> int:
        if not self.directory.is_dir():
            return 0
        return sum(1 for _ in self.directory.glob("*.json"))


def _write_atomically(path: Path, text: str) -> None:
    """A temp file in the same folder, fsync'ed, then os.replace."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem[:16]}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
