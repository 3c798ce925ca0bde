"""The LeRobot v3.0 export with continuous actions, what the paper fed pi0.5
and GR00T: one frame per control tick of the episode's dense record
(data/dense.py), resampled to `rate`, the action computed from the next
tick's measurement. Feature names and shapes in docs/datasets.md.

    ee_pose   the next tick's tool pose [x y z roll pitch yaw] and finger width
    ee_delta  next minus now: [dx dy dz], the rotation vector of R_next R_now^T
              (world axes), and the next finger width (absolute)
    joint     the next tick's joint positions and finger width

observation.state is the tick's own pose (or joints) and width. The last
tick of an episode only serves as its predecessor's target.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from showharness_drake.data.dense import DENSE_LOG, DenseSample
from showharness_drake.data.episodes import Episode
from showharness_drake.data.export import ExportError, atomic_output, every, require_views
from showharness_drake.data.rotations import rotation_matrix, rotation_vector
from showharness_drake.data.lerobot import (BOOKKEEPING, POSE_NAMES, ViewVideos, _modules,
                                            add_bookkeeping, episode_row, recorded_robot_type,
                                            video_features, write_dataset)

CONTINUOUS_ACTIONS = ("ee_pose", "ee_delta", "joint")
DELTA_NAMES = ["dx", "dy", "dz", "drx", "dry", "drz"]


def pick_ticks(samples: list[DenseSample], rate: float, where: str) -> list[DenseSample]:
    """The samples nearest each tick t0 + k / rate up to the last sample; the
    record must be at least as dense as the ticks."""
    times = np.array([s.time for s in samples])
    if len(times) > 1:
        recorded = 1.0 / float(np.median(np.diff(times)))
        if recorded < rate * (1 - 1e-6):
            raise ExportError(f"{where}: the dense record has {recorded:.3g} samples per second, "
                              f"fewer than --rate {rate:g}; record with --record-rate {rate:g} "
                              "or more, or export at a lower --rate")
    count = int(math.floor((times[-1] - times[0]) * rate + 1e-6)) + 1
    picked = [int(np.argmin(np.abs(times - (times[0] + k / rate)))) for k in range(count)]
    return [samples[i] for i in dict.fromkeys(picked)]


def _unwrapped(angles: np.ndarray, reference: np.ndarray | None) -> np.ndarray:
    """Roll/pitch/yaw columns made continuous along the episode and shifted by
    whole turns so the first row lies within half a turn of `reference`."""
    angles = np.unwrap(angles, axis=0)
    if reference is not None:
        angles = angles - 2 * np.pi * np.round((angles[0] - reference) / (2 * np.pi))
    return angles


def _rotation_vector(rpy_now, rpy_next) -> np.ndarray:
    return rotation_vector(rotation_matrix(rpy_next) @ rotation_matrix(rpy_now).T)


class _Arms:
    """The arms' names, joint counts and per-arm angle references, shared by every episode."""

    def __init__(self, episodes: list[Episode]):
        first = episodes[0]
        self.names = list(first.samples[0].arms)
        self.joints = {a: len(first.samples[0].arms[a].joint_positions) for a in self.names}
        self.reference: dict[str, np.ndarray] = {}
        for episode in episodes:
            for sample in episode.samples:
                shape = {a: len(arm.joint_positions) for a, arm in sample.arms.items()}
                if shape != self.joints:
                    raise ExportError(f"{episode.path}/{DENSE_LOG} sample {sample.sample}: arms "
                                      f"and joint counts {shape} differ from {self.joints} of "
                                      f"{first.path}; export episodes of one robot together")

    def labels(self, names: list[str]) -> list[str]:
        prefix = len(self.names) > 1
        return [f"{arm}.{n}" if prefix else n for arm in self.names for n in names[arm]]

    def series(self, ticks: list[DenseSample]) -> dict[str, dict[str, np.ndarray]]:
        """Per arm: positions, unwrapped rpy, joints and widths over the ticks."""
        out = {}
        for arm in self.names:
            pose = np.array([t.arms[arm].ee_pose for t in ticks])
            rpy = _unwrapped(pose[:, 3:], self.reference.get(arm))
            self.reference.setdefault(arm, rpy[0])
            out[arm] = {"xyz": pose[:, :3], "rpy": rpy,
                        "joints": np.array([t.arms[arm].joint_positions for t in ticks]),
                        "width": np.array([[t.arms[arm].gripper_width] for t in ticks])}
        return out


def _rows(series: dict, action: str, arms: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """(observation.state, action) rows for ticks 0..n-2 of one episode."""
    states, actions = [], []
    for arm in arms:
        s = series[arm]
        now = np.hstack([s["joints"], s["width"]]) if action == "joint" else np.hstack(
            [s["xyz"], s["rpy"], s["width"]])
        states.append(now[:-1])
        if action == "ee_delta":
            turns = np.array([_rotation_vector(a, b) for a, b in zip(s["rpy"][:-1], s["rpy"][1:])])
            actions.append(np.hstack([np.diff(s["xyz"], axis=0), turns.reshape(-1, 3),
                                      s["width"][1:]]))
        else:
            actions.append(now[1:])
    return np.hstack(states), np.hstack(actions)


def export_lerobot_continuous(episodes: list[Episode], out: str | Path, action: str,
                              rate: int = 10, robot_type: str = "", track=every) -> dict:
    """Write the dataset folder `out` with `action` (CONTINUOUS_ACTIONS) at
    `rate` ticks per second; returns counts."""
    pa = _modules()[1]
    if action not in CONTINUOUS_ACTIONS:
        raise ExportError(f"--action {action!r}: use one of {', '.join(CONTINUOUS_ACTIONS)}")
    if not isinstance(rate, int) or rate < 1:
        raise ExportError(f"--rate must be a whole number of ticks per second, at least 1; got {rate!r}")
    require_views(episodes)
    for episode in episodes:
        if not episode.samples:
            raise ExportError(f"{episode.path} has no dense record ({DENSE_LOG}); record the "
                              f"episodes with --record-rate {rate} (or more) for --action {action}")
    ticks = {e.path: pick_ticks(e.samples, rate, f"{e.path}/{DENSE_LOG}") for e in episodes}
    for episode in episodes:
        if len(ticks[episode.path]) < 2:
            raise ExportError(f"{episode.path}/{DENSE_LOG} holds {len(ticks[episode.path])} "
                              f"tick at {rate} per second; an action needs the tick after it")
    arms = _Arms(episodes)
    views = episodes[0].views
    for episode in episodes:
        if episode.views != views:
            raise ExportError(f"{episode.path}: cameras {episode.views} differ from {views} of "
                              f"{episodes[0].path}; a LeRobot dataset has one camera set")
    first = episodes[0]
    shapes = {v: first.sample_frame(first.samples[0], v).shape for v in views}
    robot_type = robot_type or recorded_robot_type(episodes)
    tasks = list(dict.fromkeys(e.instruction for e in episodes))
    pose_names = POSE_NAMES + ["gripper_width"]
    joint_names = {a: [f"joint_{i + 1}" for i in range(n)] + ["gripper_width"]
                   for a, n in arms.joints.items()}
    state_names = arms.labels(joint_names if action == "joint" else {a: pose_names for a in arms.names})
    action_names = arms.labels(joint_names if action == "joint" else {
        a: (DELTA_NAMES if action == "ee_delta" else POSE_NAMES) + ["gripper_width"]
        for a in arms.names})
    with atomic_output(out, is_dir=True) as root:
        columns = {k: [] for k in ("observation.state", "action", "sim_time", "step", *BOOKKEEPING)}
        episode_rows = []
        videos = ViewVideos(root, views, shapes, rate)
        for e_index, episode in enumerate(track(episodes)):
            start = len(columns["index"])
            video_start = videos.seconds()
            picked = ticks[episode.path]
            states, actions = _rows(arms.series(picked), action, arms.names)
            for f_index, tick in enumerate(picked[:-1]):
                columns["observation.state"].append(states[f_index].tolist())
                columns["action"].append(actions[f_index].tolist())
                columns["sim_time"].append(tick.time)
                columns["step"].append(tick.step)
                add_bookkeeping(columns, f_index, rate, e_index, start + f_index,
                                tasks.index(episode.instruction))
                for v in views:
                    image = episode.sample_frame(tick, v)
                    if image.shape != shapes[v]:
                        raise ExportError(f"{episode.path}/{tick.frames[v]}: frame shape "
                                          f"{image.shape} differs from {shapes[v]} of the first "
                                          "episode")
                    videos.add(v, image)
            row = episode_row(e_index, episode, start, len(columns["index"]), views,
                              video_start, rate)
            row["truncated"] = row["truncated"] or episode.dense_truncated
            episode_rows.append(row)
        videos.close()
        data_schema = pa.schema([
            ("observation.state", pa.list_(pa.float32(), len(state_names))),
            ("action", pa.list_(pa.float32(), len(action_names))),
            ("sim_time", pa.float32()), ("step", pa.int64()), ("timestamp", pa.float32()),
            ("frame_index", pa.int64()), ("episode_index", pa.int64()), ("index", pa.int64()),
            ("task_index", pa.int64())])
        features = video_features(views, shapes, rate)
        features.update({
            "observation.state": {"dtype": "float32", "shape": [len(state_names)], "names": state_names},
            "action": {"dtype": "float32", "shape": [len(action_names)], "names": action_names},
            "sim_time": {"dtype": "float32", "shape": [1], "names": None},
            "step": {"dtype": "int64", "shape": [1], "names": None},
            **BOOKKEEPING})
        info = write_dataset(root, columns, data_schema, episode_rows, tasks, features, rate,
                             robot_type, ("observation.state", "action", "sim_time", "step",
                                          *BOOKKEEPING), videos.stats)
    return {"episodes": len(episodes), "frames": info["total_frames"], "tasks": len(tasks)}
