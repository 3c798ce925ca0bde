"""The one reader of the episode format that data/recorder.py writes.

Exports (LeRobot, training samples, the original rollout layout), training
and eval read episode folders through `read_episode`, never by parsing the
files themselves:

    episode = read_episode("runs/seed3")
    episode.metadata["task"], episode.instruction, episode.views
    for step in episode.steps:               # one dict per executed unit (steps.jsonl rows)
        image = episode.frame(step, "wrist")  # RGB uint8, the view before the unit
    episode.records                           # the same rows typed (records.RecordedStep)
    read_metadata("runs/seed3")              # metadata.json alone, checked the same way
    episode.complete                          # False for a run that crashed or was interrupted
    episode.calls, episode.events             # calls.jsonl / events.jsonl rows ([] without them)
    episode.samples                           # the dense record (data/dense.py), typed; [] without one
    episode.sample_frame(sample, "wrist")     # RGB uint8, the view at the sample's stamp

A folder that is not an episode raises NotAnEpisodeError naming it; a
damaged one (a row that is not JSON or has a field of the wrong type,
metadata.json that is not an object, a missing frame) raises EpisodeError
naming the folder, the file and the line. A truncated episode (a crash
mid-run) reads with every whole step row, and says so in `complete` /
`truncated_tail`. Every file an episode names is reached through
`frame_path` / `final_frame_path`, which keep it inside the episode folder
(data/episode_files.py).
"""

from __future__ import annotations

import dataclasses
import json
import os
from functools import cached_property
from pathlib import Path

import cv2
import numpy as np

from showharness_drake.data.dense import DenseSample, read_dense, sample_frame_path
from showharness_drake.data.episode_files import (EpisodeError, check_metadata, check_row, inside,
                                                 json_lines)
from showharness_drake.records import RecordedStep


class NotAnEpisodeError(EpisodeError):
    """The folder holds no episode (no metadata.json or steps.jsonl)."""


@dataclasses.dataclass
class Episode:
    path: Path
    metadata: dict
    steps: list[dict]
    truncated_tail: bool        # steps.jsonl ended in a partial row (dropped here)
    lines: list[int] = dataclasses.field(default_factory=list)   # steps.jsonl line of each step

    @property
    def instruction(self) -> str:
        return self.metadata.get("instruction", "")

    @property
    def task(self) -> str:
        return self.metadata.get("task", "")

    @property
    def views(self) -> list[str]:
        return list(self.metadata.get("cameras") or [])

    @property
    def status(self) -> str:
        return self.metadata.get("status", "unknown")

    @property
    def complete(self) -> bool:
        return self.status == "finished" and not self.truncated_tail

    @property
    def success(self) -> bool | None:
        """A person's mark (GUMI) where there is one, else the task monitor's verdict."""
        mark = self.metadata.get("mark") or {}
        if mark.get("success") is not None:
            return mark["success"]
        result = self.metadata.get("result") or {}
        return result.get("success")

    @cached_property
    def records(self) -> list[RecordedStep]:
        """`steps` as typed rows, in the same order."""
        return [RecordedStep.from_row(row) for row in self.steps]

    @property
    def tokens(self) -> list[str]:
        """The executed units, oldest first."""
        return [step["token"] for step in self.steps]

    def source(self, step: dict | int) -> str:
        """Who chose the step's unit: `human` (GUMI) or the policy's name."""
        row = self.steps[step] if isinstance(step, int) else step
        return (row.get("info") or {}).get("source") or self.metadata.get("policy", "unknown")

    @cached_property
    def id(self) -> str:
        """A stable name for manifests: the folder's name."""
        return self.path.name

    @cached_property
    def _resolved_dirs(self) -> dict:
        return {}          # inside()'s cache of this folder's resolved subfolders

    def where(self, step: dict | int) -> str:
        """`<folder>/steps.jsonl line N`: where a step's row was read, for errors."""
        index = step if isinstance(step, int) else next(
            (i for i, row in enumerate(self.steps) if row is step), None)
        if index is None or not -len(self.lines) <= index < len(self.lines):
            return f"{self.path}/steps.jsonl step {step.get('step') if isinstance(step, dict) else step}"
        return f"{self.path}/steps.jsonl line {self.lines[index]}"

    def frame_path(self, step: dict | int, view: str) -> Path:
        """The view's frame file, resolved and checked to be a file inside
        the episode folder (EpisodeError naming the row otherwise)."""
        row = self.steps[step] if isinstance(step, int) else step
        frames = row.get("frames") or {}
        if view not in frames:
            raise EpisodeError(f"{self.where(step)}: no frame of view {view!r} "
                               f"(the row has {sorted(frames)}, metadata.json cameras {self.views})")
        return inside(self.path, frames[view], lambda: f"{self.where(step)}: frames.{view}",
                      resolved_dirs=self._resolved_dirs)

    def frame(self, step: dict | int, view: str) -> np.ndarray:
        """The view's RGB frame before the step's unit executed."""
        path = self.frame_path(step, view)
        try:
            return read_rgb(path)
        except FileNotFoundError:
            raise EpisodeError(f"{self.where(step)}: frames.{view} {path} is not a readable "
                               "image") from None

    def final_frame_path(self, view: str) -> Path | None:
        """frames/<view>/final.png (the view when the episode ended), checked
        like `frame_path`; None when the episode has none."""
        relative = f"frames/{view}/final.png"
        path = inside(self.path, relative, f"{self.path}/{relative}", must_exist=False,
                      resolved_dirs=self._resolved_dirs)
        return path if path.is_file() else None

    def final_frame(self, view: str) -> np.ndarray | None:
        path = self.final_frame_path(view)
        return read_rgb(path) if path else None

    @cached_property
    def _dense(self) -> tuple[list[DenseSample], bool]:
        return read_dense(self.path)

    @property
    def samples(self) -> list[DenseSample]:
        """dense.jsonl's whole rows, oldest first ([] when it was not recorded)."""
        return self._dense[0]

    @property
    def dense_truncated(self) -> bool:
        """dense.jsonl ended in a half-written row (dropped from `samples`)."""
        return self._dense[1]

    def sample_frame(self, sample: DenseSample, view: str) -> np.ndarray:
        """The view's RGB frame at the sample's stamp (EpisodeError if it is missing)."""
        path = sample_frame_path(self.path, sample, view, self._resolved_dirs)
        try:
            return read_rgb(path)
        except FileNotFoundError:
            raise EpisodeError(f"{path} (dense sample {sample.sample}) is not a readable "
                               "image") from None

    @cached_property
    def calls(self) -> list[dict]:
        """calls.jsonl: every model call (prompt, answer, parsed decision) with
        the `step` it was made for; [] for a policy that calls no model."""
        return read_log(self.path, "calls.jsonl")

    @cached_property
    def events(self) -> list[dict]:
        """events.jsonl: the plan and its stage transitions, each with its `step`."""
        return read_log(self.path, "events.jsonl")


def read_rgb(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise FileNotFoundError(f"cannot read the frame {path}")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def is_episode(path: str | Path) -> bool:
    path = Path(path)
    return (path / "metadata.json").is_file() and (path / "steps.jsonl").is_file()


def read_episode(path: str | Path) -> Episode:
    path = Path(path)
    if not is_episode(path):
        raise NotAnEpisodeError(
            f"{path} is not an episode folder (it needs metadata.json and steps.jsonl, "
            "as `showharness sim` writes them)")
    metadata = read_metadata(path)
    rows, truncated = json_lines(_read(path, "steps.jsonl"), f"{path}/steps.jsonl")
    steps = [check_row(row, f"{path}/steps.jsonl line {number}") for number, row in rows]
    return Episode(path, metadata, steps, truncated, [number for number, _ in rows])


def read_metadata(path: str | Path) -> dict:
    """An episode folder's metadata.json, checked as `read_episode` checks it
    (for a folder whose steps need not be read, or are still being written)."""
    path = Path(path)
    where = f"{path}/metadata.json"
    try:
        metadata = json.loads(_read(path, "metadata.json"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise EpisodeError(f"{where} is not valid JSON: {e}") from None
    return check_metadata(metadata, where)


def _read(folder: Path, name: str) -> bytes:
    """One of the episode's own files (itself confined: metadata.json may be a
    symlink only to a file inside the folder)."""
    file = inside(folder, name, f"{folder}/{name}")
    try:
        return file.read_bytes()
    except OSError as e:
        raise EpisodeError(f"{folder}/{name} cannot be read: {e.strerror or e}") from None


def read_log(path: str | Path, name: str) -> list[dict]:
    """The rows of one of an episode's JSON-lines logs (calls.jsonl,
    events.jsonl), [] when the folder has none. A partial last row (a crash
    mid-write) is dropped; a damaged row elsewhere, or one whose `step` is not
    an integer, raises EpisodeError naming the line."""
    path = Path(path)
    if not os.path.lexists(path / name):
        return []
    rows = []
    lines = _read(path, name).split(b"\n")
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        where = f"{path}/{name} line {number}"
        try:
            row = json.loads(line)
        except (json.JSONDecodeError, UnicodeDecodeError):
            if all(not rest.strip() for rest in lines[number:]):
                break
            raise EpisodeError(f"{where} is not valid JSON (and not the last row, which a "
                               "crash can leave half-written)") from None
        step = row.get("step") if isinstance(row, dict) else None
        if not isinstance(row, dict) or (step is not None and (
                not isinstance(step, int) or isinstance(step, bool))):
            raise EpisodeError(f"{where}: a row is a JSON object whose step is an integer")
        rows.append(row)
    return rows


def find_episodes(root: str | Path) -> list[Episode]:
    """Every episode folder at or below `root`, in path order."""
    root = Path(root)
    if is_episode(root):
        return [read_episode(root)]
    found = []
    for steps in sorted(root.rglob("steps.jsonl")):
        if is_episode(steps.parent):
            found.append(steps.parent)
        elif steps.is_file() and steps.stat().st_size:
            # Recorded rows without metadata.json: a damaged episode, not "no
            # episode" (an empty steps.jsonl alone is a run killed before its
            # first write, and holds nothing to lose).
            raise EpisodeError(f"{steps.parent}/metadata.json is missing (the folder has "
                               "recorded steps); an episode needs both files")
    if not found:
        raise NotAnEpisodeError(f"{root} holds no episode folders")
    return [read_episode(p) for p in sorted(found)]


def steps_recorded(path: str | Path) -> int:
    """The rows a folder's steps.jsonl holds (0 when it has none), counted, not
    checked: what a trial that raised got to record before it did."""
    try:
        return sum(1 for line in (Path(path) / "steps.jsonl").read_text().splitlines()
                   if line.strip())
    except OSError:
        return 0
