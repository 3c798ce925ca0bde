"""What the episode reader checks before anything uses a recorded value:
the paths an episode's files name stay inside its folder, and the rows and
metadata have the types the exports and the trainer rely on.

An episode folder can come from anywhere (a colleague's dataset, an import, a
download), so its files are input: a frame path of `/etc/passwd`,
`../../secret` or a symlink out of the folder is refused here, once, instead of
being copied into an export or fed to training. Every refusal is one
EpisodeError naming the folder, the file and the line.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable
from pathlib import Path

from showharness_drake.actions import ActionParseError, parse_action
from showharness_drake.targets import KIND_TARGET, TARGET_TOKEN


class EpisodeError(ValueError):
    """An episode folder cannot be read as it is (the message names the
    folder, the file and, for a row, its line)."""


_CONTROL = re.compile(r"[\x00-\x1f\x7f]")


def odd_characters(text: str) -> str | None:
    """Why `text` cannot be a file name here (NUL, control characters, bytes
    that are not UTF-8), or None."""
    if _CONTROL.search(text):
        return "a control character (NUL, newline, ...)"
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return "bytes that are not UTF-8"
    return None


def inside(folder: Path, relative: object, where: str | Callable[[], str],
           must_exist: bool = True, resolved_dirs: dict | None = None) -> Path:
    """`folder / relative`, resolved (symlinks followed), when it is a plain
    relative path that stays inside `folder`; else EpisodeError naming
    `where` (a callable is only called then). With `must_exist` it must also
    be a regular file. `resolved_dirs` caches the resolved subfolders across
    calls (an episode's thousands of frames sit in a few folders); strings,
    not Path objects, because this runs once per frame."""
    def place() -> str:
        return where() if callable(where) else where

    def refuse(why: str):
        raise EpisodeError(f"{place()}: {why}; the files it names must stay inside {folder}")

    if not isinstance(relative, str) or not relative:
        refuse(f"the path {relative!r} is not a non-empty string")
    odd = odd_characters(relative)
    if odd:
        refuse(f"the path {relative!r} holds {odd}")
    if os.path.isabs(relative):
        refuse(f"the path {relative!r} is absolute")
    if ".." in relative.split("/"):
        refuse(f"the path {relative!r} climbs out with '..'")
    dirs = {} if resolved_dirs is None else resolved_dirs
    parent, name = os.path.split(relative)
    try:
        if "" not in dirs:
            dirs[""] = os.path.realpath(folder)
        root = dirs[""]
        if parent not in dirs:
            dirs[parent] = os.path.realpath(os.path.join(root, parent))
        resolved = os.path.join(dirs[parent], name)
        if os.path.islink(resolved):
            resolved = os.path.realpath(resolved)
    except OSError as e:
        refuse(f"the path {relative!r} cannot be resolved ({e})")
    if resolved != root and not resolved.startswith(root.rstrip(os.sep) + os.sep):
        refuse(f"the path {relative!r} leads through a symlink to {resolved}")
    if must_exist and not os.path.isfile(resolved):
        what = "is not a regular file" if os.path.lexists(resolved) else "does not exist"
        raise EpisodeError(f"{place()}: {relative} {what}")
    return Path(resolved)


def json_lines(data: bytes, where: str) -> tuple[list[tuple[int, object]], bool]:
    """The rows of a JSON-lines file as (line number, value), and whether its
    last row was cut short: a crash can leave the row being written half there
    (it is dropped); a bad row anywhere else is an EpisodeError naming its line."""
    lines = data.split(b"\n")
    rows = []
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            rows.append((number, json.loads(line)))
        except (json.JSONDecodeError, UnicodeDecodeError):
            if all(not rest.strip() for rest in lines[number:]):
                return rows, True
            raise EpisodeError(f"{where} line {number} is not valid JSON (and not the last "
                               "row, which a crash can leave half-written)") from None
    return rows, False


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _numbers(value, length: int | None = None) -> bool:
    # Strict JSON writes NaN as null, so a measured list may hold nulls.
    return (isinstance(value, list) and (length is None or len(value) == length)
            and all(v is None or _number(v) for v in value))


_ROW_FIELDS = {   # field: (required, check, what it must be)
    "token": (True, lambda v: isinstance(v, str) and v != "", "a unit token"),
    "kind": (True, lambda v: isinstance(v, str), "a string"),
    "ee_pose": (True, lambda v: _numbers(v, 6), "a list of 6 numbers"),
    "gripper_width": (True, _number, "a number"),
    "frames": (True, lambda v: isinstance(v, dict) and all(isinstance(p, str) for p in v.values()),
               "an object of view: path strings"),
    "step": (False, lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer"),
    "step_size": (False, _number, "a number"),
    "time": (False, _number, "a number"),
    "joint_positions": (False, _numbers, "a list of numbers"),
    "ee_target": (False, lambda v: _numbers(v, 6), "a list of 6 numbers"),
    "info": (False, lambda v: isinstance(v, dict), "an object"),
}


def check_row(row, where: str) -> dict:
    """A steps.jsonl row the exports and the trainer can use, or EpisodeError."""
    if not isinstance(row, dict):
        raise EpisodeError(f"{where}: a row is a JSON object, not {type(row).__name__}")
    for field, (required, check, what) in _ROW_FIELDS.items():
        if field not in row or row[field] is None:
            if required:
                raise EpisodeError(f"{where}: no field {field!r}")
            continue
        if not check(row[field]):
            raise EpisodeError(f"{where}: {field} is {row[field]!r}, not {what}")
    # A continuous target's row (a learned low-level policy's) names no unit.
    target = row["token"] == TARGET_TOKEN and row["kind"] == KIND_TARGET
    if target and not isinstance((row.get("info") or {}).get("target"), dict):
        raise EpisodeError(f"{where}: a {TARGET_TOKEN} row needs info.target (the commanded target)")
    try:
        if not target:
            parse_action(row["token"])
    except ActionParseError as e:
        raise EpisodeError(f"{where}: {e}") from None
    source = row["info"].get("source") if isinstance(row.get("info"), dict) else None
    if source is not None and not isinstance(source, str):
        raise EpisodeError(f"{where}: info.source is {source!r}, not a string")
    return row


def _view_name(name) -> bool:
    return (isinstance(name, str) and name not in ("", ".", "..") and "/" not in name
            and "\\" not in name and odd_characters(name) is None)


_META_FIELDS = {
    "cameras": lambda v: isinstance(v, list) and all(_view_name(n) for n in v),
    "instruction": lambda v: isinstance(v, str),
    "task": lambda v: isinstance(v, str),
    "status": lambda v: isinstance(v, str),
    "policy": lambda v: isinstance(v, str),
    "result": lambda v: isinstance(v, dict) and v.get("success") in (None, True, False),
    "mark": lambda v: isinstance(v, dict) and v.get("success") in (None, True, False),
}


def check_metadata(metadata, where: str) -> dict:
    """metadata.json as the reader's properties use it, or EpisodeError."""
    if not isinstance(metadata, dict):
        raise EpisodeError(f"{where}: not a JSON object ({type(metadata).__name__})")
    for field, check in _META_FIELDS.items():
        if metadata.get(field) is not None and not check(metadata[field]):
            raise EpisodeError(f"{where}: {field} is {metadata[field]!r}, which the episode "
                               "format does not allow (cameras: a list of plain view names; "
                               "result/mark: objects whose success is true, false or null)")
    return metadata
