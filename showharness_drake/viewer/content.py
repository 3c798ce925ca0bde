"""What the viewer shows, made from the episode reader's values only
(data/episodes.py): the episode folders below the served folder, and one
episode as its steps (the rows of one decision, one per arm on a two-arm rig,
with the model calls made for it).

Every folder a request names is a path relative to the served folder,
checked by data/episode_files.inside as an episode's own files are: a path
that climbs out, is absolute or leads through a symlink out of it is
refused (OutsideRoot), whatever it points at.
"""

from __future__ import annotations

import math
import os
import threading
from pathlib import Path

from showharness_drake.data.episode_files import EpisodeError, inside
from showharness_drake.data.episodes import (Episode, NotAnEpisodeError, is_episode, read_episode,
                                             read_metadata, steps_recorded)

LOGS = ("metadata.json", "steps.jsonl", "calls.jsonl", "events.jsonl")


class OutsideRoot(EpisodeError):
    """A requested path that is not inside the served folder."""


def episode_folder(root: Path, relative: str) -> Path:
    """The episode folder at `relative` below `root`, resolved; OutsideRoot for
    a path out of `root`, NotAnEpisodeError for one that is not an episode."""
    relative = relative.rstrip("/")
    try:
        metadata = inside(root, f"{relative}/metadata.json" if relative else "metadata.json",
                          f"episode {relative!r}", must_exist=False)
    except EpisodeError as e:
        raise OutsideRoot(str(e)) from None
    folder = metadata.parent
    if not is_episode(folder):
        raise NotAnEpisodeError(f"{relative or '.'} is not an episode folder below {root}")
    return folder


class EpisodeCache:
    """Episodes read once and again only when one of their files changed (a
    page asks for each frame; a running episode grows)."""

    def __init__(self):
        self._lock = threading.Lock()
        self._read: dict[Path, tuple[tuple, Episode]] = {}

    def get(self, folder: Path) -> Episode:
        stamp = tuple(_stamp(folder / name) for name in LOGS)
        with self._lock:
            cached = self._read.get(folder)
            if cached and cached[0] == stamp:
                return cached[1]
        episode = read_episode(folder)
        with self._lock:
            self._read[folder] = (stamp, episode)
        return episode


def _stamp(path: Path):
    try:
        status = path.stat()
    except OSError:
        return None
    return status.st_mtime_ns, status.st_size


def listing(root: Path) -> list[dict]:
    """Every episode folder at or below `root` (not inside one: its frames),
    in path order, with what its metadata.json says of it; a folder whose
    metadata cannot be read is listed with the reader's error."""
    found = []
    for folder, subfolders, _ in os.walk(root):
        subfolders.sort()
        if not is_episode(folder):
            continue
        subfolders.clear()
        relative = Path(folder).relative_to(root).as_posix()
        entry = {"path": "" if relative == "." else relative}
        try:
            metadata = read_metadata(folder)
        except EpisodeError as e:
            found.append(dict(entry, error=str(e)))
            continue
        result = metadata.get("result") or {}
        mark = metadata.get("mark") or {}
        found.append(dict(entry, task=metadata.get("task", ""), policy=metadata.get("policy", ""),
                          seed=metadata.get("seed"), condition=metadata.get("condition", ""),
                          status=metadata.get("status", "unknown"),
                          success=mark.get("success", result.get("success")),
                          reason=result.get("reason", ""),
                          steps=result.get("steps", steps_recorded(folder))))
    return found


def episode_page(episode: Episode) -> dict:
    """The episode as the page shows it: one entry per decision (its rows, the
    model calls and plan events of that step), then its end."""
    calls, events = _by_step(episode.calls), _by_step(episode.events)
    steps, where = [], {}
    for index, (row, record) in enumerate(zip(episode.steps, episode.records)):
        number = record.step if record.step is not None else index
        if number not in where:
            where[number] = len(steps)
            steps.append({"step": number, "row": index, "rows": [],
                          "calls": calls.pop(number, []), "events": events.pop(number, [])})
        steps[where[number]]["rows"].append(_row(episode, row, record))
    # Calls of a decision whose unit never settled (the run stopped during it).
    for number in sorted(set(calls) | set(events)):
        steps.append({"step": number, "row": None, "rows": [], "calls": calls.get(number, []),
                      "events": events.get(number, [])})
    metadata = episode.metadata
    result = metadata.get("result") or {}
    return _finite({
        "task": episode.task, "instruction": episode.instruction,
        "policy": metadata.get("policy", ""), "seed": metadata.get("seed"),
        "condition": metadata.get("condition", ""), "status": episode.status,
        "complete": episode.complete, "truncated_tail": episode.truncated_tail,
        "success": episode.success, "reason": result.get("reason", ""),
        "detail": result.get("detail", ""), "views": episode.views,
        "arms": list(metadata.get("arms") or {}), "steps": steps,
        "final": [v for v in episode.views if episode.final_frame_path(v) is not None]})


def _by_step(rows: list[dict]) -> dict[int, list[dict]]:
    grouped: dict[int, list[dict]] = {}
    for row in rows:
        grouped.setdefault(row.get("step") or 0, []).append(_call(row) if "answer" in row else row)
    return grouped


def _row(episode: Episode, row: dict, record) -> dict:
    result = record.result or {}
    return {"arm": record.arm, "token": record.token, "kind": record.kind,
            "step_size": record.step_size, "source": episode.source(row),
            "status": record.status or result.get("status", ""),
            "reason": record.reason or result.get("reason", ""),
            "commanded": result.get("commanded_translation"),
            "applied": result.get("applied_translation"),
            "measured": result.get("measured_translation"),
            "applied_rotation_deg": result.get("applied_rotation_deg"),
            "measured_rotation_deg": result.get("measured_rotation_deg"),
            "settle_time": record.settle_time, "timed_out": record.timed_out,
            "gripper_width": record.gripper_width,
            "gripper_width_after": record.gripper_width_after,
            "collisions": record.collisions, "reasoning": record.reasoning}


def _call(call: dict) -> dict:
    request = call.get("request") if isinstance(call.get("request"), dict) else {}
    return {"role": call.get("role", ""), "arm": call.get("arm", ""),
            "model": call.get("model", ""), "system": request.get("system") or "",
            "prompt": request.get("prompt") or "", "answer": call.get("answer") or "",
            "parsed": call.get("parsed"), "valid": call.get("valid"),
            "outcome": call.get("outcome"), "latency_s": call.get("latency_s"),
            "cost_usd": call.get("cost_usd"), "cached": call.get("cached"),
            "images": sorted(call.get("image_pixel_sha256") or {})}


def _finite(value):
    """`value` with NaN and infinities as null: the page reads strict JSON."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value
