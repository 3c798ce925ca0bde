"""Writes that fail whole: the one helper every recorded file goes through.

    DurableLog           append-only JSON lines: a row is on disk (fsync'ed)
                         whole or not at all; a failed write is cut back off
    write_json_atomic    a JSON document replaced in one rename
    write_bytes          a file (a frame) written and checked, or removed
    strict_json          JSON text with no bare NaN / Infinity (they become null)

Every failure raises RecordingError naming the file and the OS's reason, so
the episode can stop at once, close what it can and say what happened.
Stop signals are held (interrupts.held) while a row is written, so a row
is never cut by Ctrl-C or SIGTERM either.
"""

from __future__ import annotations

import errno
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from showharness_drake import interrupts


class RecordingError(RuntimeError):
    """A file of the record could not be written (disk full, read-only, ...)."""

    def __init__(self, path: Path | str, error: OSError | str):
        self.path = str(path)
        self.reason = error if isinstance(error, str) else (error.strerror or str(error))
        super().__init__(f"could not write {path}: {self.reason}")


def plain(value):
    """`value` as JSON-ready Python: numpy made native, NaN and +-inf made None."""
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    return value


def strict_json(value, **kwargs) -> str:
    return json.dumps(plain(value), default=str, allow_nan=False, **kwargs)


class DurableLog:
    """An append-only JSON-lines file whose every row is whole.

    `exclusive` creates the file and fails with FileExistsError if it is
    already there: an atomic claim of whatever the file stands for."""

    def __init__(self, path: Path | str, exclusive: bool = False):
        self.path = Path(path)
        flags = os.O_WRONLY | os.O_APPEND | os.O_CREAT | (os.O_EXCL if exclusive else 0)
        try:
            self._fd = os.open(self.path, flags, 0o644)
        except FileExistsError:
            raise
        except OSError as e:
            raise RecordingError(self.path, e) from None
        self.rows = 0  # rows this object wrote, each one whole and fsync'ed

    def append(self, record: dict) -> None:
        data = memoryview((strict_json(record) + "\n").encode())
        with interrupts.held():
            end = os.lseek(self._fd, 0, os.SEEK_END)
            try:
                while data:
                    data = data[os.write(self._fd, data):]
                os.fsync(self._fd)
            except OSError as e:
                try:  # leave the file ending at the last whole row
                    os.ftruncate(self._fd, end)
                except OSError:
                    pass
                raise RecordingError(self.path, e) from None
            self.rows += 1

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def write_json_atomic(path: Path, data: dict) -> None:
    """Replace `path` with the JSON of `data` in one rename. When the disk has
    no room for the second copy, the file is rewritten in place (the blocks it
    already holds are usually enough for a status change)."""
    path = Path(path)
    text = strict_json(data, indent=2).encode()
    tmp = path.with_suffix(path.suffix + ".tmp")
    try:
        _write_synced(tmp, text)
        os.replace(tmp, path)
        return
    except OSError as e:
        _remove(tmp)
        if e.errno not in (errno.ENOSPC, errno.EDQUOT) or not path.exists():
            raise RecordingError(path, e) from None
    try:
        with open(path, "r+b") as f:
            f.write(text)
            f.truncate()
            f.flush()
            os.fsync(f.fileno())
    except OSError as e:
        raise RecordingError(path, e) from None


def write_bytes(path: Path, data: bytes) -> None:
    """Write a whole file or raise RecordingError, leaving no partial file."""
    try:
        Path(path).write_bytes(data)
    except OSError as e:
        _remove(path)
        raise RecordingError(path, e) from None


def _write_synced(path: Path, data: bytes) -> None:
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def _remove(path: Path) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass


class FolderError(ValueError):
    """An output folder that cannot be created or written, found before anything runs."""


def check_writable_folder(path: Path | str, flag: str) -> None:
    """Raise FolderError (naming `flag`) unless `path` is a folder this process
    can write, or can be created as one: not a file, no name longer than the
    file system takes, not on a read-only file system or behind permissions."""
    path = Path(path)
    existing = path
    while True:
        try:
            existing.stat()
            break
        except FileNotFoundError:
            existing = existing.parent
        except OSError as e:  # ENAMETOOLONG, ENOTDIR (a file on the way), EACCES
            raise FolderError(f"{flag} {_short(path)}: {e.strerror}") from None
    if not existing.is_dir():
        where = "is a file" if existing == path else f"cannot be made: {_short(existing)} is a file"
        raise FolderError(f"{flag} {_short(path)} {where}, not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        why = ("is on a read-only file system" if _read_only_fs(existing)
               else "is not writable by this user")
        raise FolderError(f"{flag} {_short(path)}: {_short(existing)} {why}")
    _probe(path, existing, flag)


def _probe(path: Path, existing: Path, flag: str) -> None:
    """Make the missing folders and one file in `path`, then remove them: what
    os.access cannot tell (proc and sysfs, some network and FUSE mounts)."""
    missing = []
    folder = path
    while folder != existing:
        missing.append(folder)
        folder = folder.parent
    made = []
    try:
        for folder in reversed(missing):
            folder.mkdir()
            made.append(folder)
        fd, probe = tempfile.mkstemp(dir=path, prefix=".showharness-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise FolderError(f"{flag} {_short(path)}: cannot write there "
                          f"({e.strerror or e})") from None
    finally:
        for folder in reversed(made):     # a refusal after this check leaves nothing
            try:
                folder.rmdir()
            except OSError:
                pass


def _read_only_fs(path: Path) -> bool:
    return bool(os.statvfs(path).f_flag & os.ST_RDONLY)


def _short(path: Path) -> str:
    text = str(path)
    return text if len(text) <= 120 else f"{text[:60]}...{text[-40:]}"
