"""The dense record: what the station measured at a fixed rate while the
units executed, for continuous-action exports (data/lerobot_continuous.py).

    <episode>/dense.jsonl                 one row per sample, appended and fsync'ed
    <episode>/dense/<view>/NNNNNN.png     each camera at the sample's stamp

A row: {"sample": n, "time": t (simulated s), "step": the unit executing (the
one about to start for the first sample), "arms": {arm: {"ee_pose": [x y z
roll pitch yaw] (tool frame in the world, as steps.jsonl's ee_pose),
"joint_positions": [...], "gripper_width": w}}, "frames": {view: path}}.
The frames are on disk before their row, so every whole row has its images;
a crash leaves at most a half-written last row, which the reader drops (and
says so). Off unless asked (`--record-rate HZ`): nothing else pays for it.
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

import cv2
import numpy as np

from showharness_drake.data.episode_files import EpisodeError, inside, json_lines
from showharness_drake.durable import RecordingError, write_bytes

DENSE_LOG = "dense.jsonl"
DENSE_DIR = "dense"
MAX_RECORD_RATE = 100.0      # Hz: more renders every camera faster than the plant moves


def check_record_rate(rate) -> float:
    """`rate` (Hz) as a float, or ValueError saying what a rate must be."""
    try:
        value = float(rate)
    except (TypeError, ValueError):
        value = math.nan
    if not (0 < value <= MAX_RECORD_RATE):
        raise ValueError(f"--record-rate must be a number of samples per second in "
                         f"(0, {MAX_RECORD_RATE:g}], got {rate!r}")
    return value


@dataclasses.dataclass(frozen=True)
class ArmSample:
    ee_pose: tuple[float, ...]          # x y z roll pitch yaw
    joint_positions: tuple[float, ...]
    gripper_width: float


@dataclasses.dataclass(frozen=True)
class DenseSample:
    sample: int
    time: float
    step: int
    arms: dict[str, ArmSample]
    frames: dict[str, str]              # view -> path inside the episode folder

    def to_row(self) -> dict:
        return dataclasses.asdict(self)


class DenseWriter:
    """The recorder's part that writes the dense record (data/recorder.py
    owns the folder and closes the log with its own)."""

    def __init__(self, out: Path, views: list[str], log):
        self.out, self.views, self._log = Path(out), list(views), log
        try:
            for view in self.views:
                (self.out / DENSE_DIR / view).mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise RecordingError(self.out / DENSE_DIR, e) from None
        self.samples = 0

    def add(self, time: float, step: int, arms: dict[str, ArmSample],
            frames: dict[str, np.ndarray]) -> DenseSample:
        paths = {}
        for view in self.views:
            relative = f"{DENSE_DIR}/{view}/{self.samples:06d}.png"
            ok, png = cv2.imencode(".png", cv2.cvtColor(frames[view], cv2.COLOR_RGB2BGR))
            if not ok:
                raise RecordingError(self.out / relative, "the frame could not be encoded as PNG")
            write_bytes(self.out / relative, png.tobytes())
            paths[view] = relative
        sample = DenseSample(self.samples, float(time), int(step), arms, paths)
        self._log.append(sample.to_row())
        self.samples += 1
        return sample


def _numbers(value, where: str, field: str) -> tuple[float, ...]:
    if not isinstance(value, list) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise EpisodeError(f"{where}: {field} is a list of numbers")
    return tuple(float(v) for v in value)


def _typed(row, where: str) -> DenseSample:
    if not isinstance(row, dict):
        raise EpisodeError(f"{where}: a row is a JSON object")
    for field, kinds in (("sample", int), ("time", (int, float)), ("step", int),
                         ("arms", dict), ("frames", dict)):
        value = row.get(field)
        if not isinstance(value, kinds) or isinstance(value, bool):
            raise EpisodeError(f"{where}: the row's {field!r} is missing or of the wrong type")
    arms = {}
    for name, arm in row["arms"].items():
        if not isinstance(arm, dict) or not isinstance(arm.get("gripper_width"), (int, float)):
            raise EpisodeError(f"{where}: arms.{name} needs ee_pose, joint_positions and "
                               "gripper_width")
        pose = _numbers(arm.get("ee_pose"), where, f"arms.{name}.ee_pose")
        if len(pose) != 6:
            raise EpisodeError(f"{where}: arms.{name}.ee_pose has {len(pose)} numbers, not 6")
        arms[name] = ArmSample(pose, _numbers(arm.get("joint_positions"), where,
                                              f"arms.{name}.joint_positions"),
                               float(arm["gripper_width"]))
    return DenseSample(row["sample"], float(row["time"]), row["step"], arms, dict(row["frames"]))


def read_dense(folder: Path) -> tuple[list[DenseSample], bool]:
    """(the samples, whether a half-written last row was dropped); ([], False)
    without a dense record. A damaged row elsewhere, or samples out of time
    order, raise EpisodeError naming the line."""
    folder = Path(folder)
    if not os.path.lexists(folder / DENSE_LOG):
        return [], False
    path = inside(folder, DENSE_LOG, f"{folder}/{DENSE_LOG}")
    try:
        data = path.read_bytes()
    except OSError as e:
        raise EpisodeError(f"{folder}/{DENSE_LOG} cannot be read: {e.strerror or e}") from None
    rows, truncated = json_lines(data, f"{folder}/{DENSE_LOG}")
    samples = []
    for number, row in rows:
        where = f"{folder}/{DENSE_LOG} line {number}"
        sample = _typed(row, where)
        if samples and sample.time <= samples[-1].time:
            raise EpisodeError(f"{where}: time {sample.time} does not follow "
                               f"{samples[-1].time} of the row before")
        samples.append(sample)
    return samples, truncated


def sample_frame_path(folder: Path, sample: DenseSample, view: str, resolved_dirs=None) -> Path:
    where = f"{folder}/{DENSE_LOG} sample {sample.sample}"
    if view not in sample.frames:
        raise EpisodeError(f"{where}: no frame of view {view!r} (the row has "
                           f"{sorted(sample.frames)})")
    return inside(folder, sample.frames[view], lambda: f"{where}: frames.{view}",
                  resolved_dirs=resolved_dirs)
