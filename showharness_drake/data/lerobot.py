"""The LeRobot v3.0 export, written with pyarrow and PyAV (no lerobot
dependency): one frame per executed unit, every camera a video (H.264,
video.py), the unit as
an index into the vocabulary plus its token, step size and the low-level EE
target (for continuous-action baselines). Layout in docs/datasets.md."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from showharness_drake.data.episodes import Episode
from showharness_drake.data.export import (ExportError, atomic_output, canonical_token,
                                           every, require_views, unit_vocabulary)
from showharness_drake.extras import install_hint
from showharness_drake.video import CODEC_NAME, PIX_FMT, VideoEncoder

CODEBASE_VERSION = "v3.0"
CHUNK = "chunk-000/file-000"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
POSE_NAMES = ["x", "y", "z", "roll", "pitch", "yaw"]
BOOKKEEPING = {name: {"dtype": dtype, "shape": [1], "names": None} for name, dtype in (
    ("timestamp", "float32"), ("frame_index", "int64"), ("episode_index", "int64"),
    ("index", "int64"), ("task_index", "int64"))}


def add_bookkeeping(columns: dict, f_index: int, fps: float, e_index: int, index: int,
                    task_index: int) -> None:
    """One frame's LeRobot bookkeeping columns (BOOKKEEPING), the same in both exports."""
    for name, value in (("timestamp", f_index / fps), ("frame_index", f_index),
                        ("episode_index", e_index), ("index", index), ("task_index", task_index)):
        columns[name].append(value)


def _modules():
    try:
        import pandas
        import pyarrow
        import pyarrow.parquet
    except ImportError as e:
        raise ExportError(f"the LeRobot export needs pyarrow and pandas ({e}); "
                          f"install them with {install_hint('data')}") from None
    return pandas, pyarrow, pyarrow.parquet


def video_key(view: str) -> str:
    return f"observation.images.{view}"


def _shape_of(episodes: list[Episode]) -> tuple[list[str], dict[str, tuple], int]:
    """The cameras, their frame shapes and the arm's joint count, which every
    episode of one dataset must share."""
    first = episodes[0]
    views = first.views
    shapes = {v: first.frame(first.steps[0], v).shape if first.steps else None for v in views}
    joints = {len(s.get("joint_positions") or ()) for e in episodes for s in e.steps}
    if len(joints) > 1:
        raise ExportError(f"the episodes record different joint counts {sorted(joints)}; "
                          "export episodes of one arm together")
    for episode in episodes:
        if episode.views != views:
            raise ExportError(f"{episode.path}: cameras {episode.views} differ from {views} of "
                              f"{first.path}; a LeRobot dataset has one camera set")
    return views, shapes, joints.pop() if joints else 0


def recorded_robot_type(episodes: list[Episode]) -> str:
    """info.json's robot_type: the recorded arms' embodiments ("franka"; a rig
    "left:piper+right:piper"), which every episode of one dataset must share."""
    def of(episode):
        arms = episode.metadata.get("arms") or {}
        kinds = {name: (arm or {}).get("embodiment") or "unknown" for name, arm in arms.items()}
        if len(kinds) == 1:
            return next(iter(kinds.values()))
        return "+".join(f"{name}:{kind}" for name, kind in kinds.items()) or "unknown"
    kinds = {of(e): e for e in episodes}
    if len(kinds) > 1:
        (a, first), (b, other) = list(kinds.items())[:2]
        raise ExportError(f"{other.path}: arms {b} differ from {a} of {first.path}; a LeRobot "
                          "dataset has one robot")
    return next(iter(kinds))


def _state(step: dict, joints: int) -> list[float]:
    q = list(step.get("joint_positions") or [float("nan")] * joints)
    return [*step["ee_pose"], step["gripper_width"], *q]


def export_lerobot(episodes: list[Episode], out: str | Path, fps: int = 10,
                   robot_type: str = "", track=every) -> dict:
    """Write the dataset folder `out`; returns counts. `track` wraps the
    episodes' iteration (a progress bar)."""
    pa = _modules()[1]
    episodes = [e for e in episodes if e.steps]
    if not episodes:
        raise ExportError("no episode with an executed step to export")
    require_views(episodes)
    views, shapes, joints = _shape_of(episodes)
    robot_type = robot_type or recorded_robot_type(episodes)
    vocabulary = unit_vocabulary()
    index_of = {w: i for i, w in enumerate(vocabulary)}
    tasks = list(dict.fromkeys(e.instruction for e in episodes))
    with atomic_output(out, is_dir=True) as root:
        columns = {k: [] for k in ("observation.state", "action", "action.token",
                                   "action.step_size", "action.ee_target", "sim_time",
                                   *BOOKKEEPING)}
        episode_rows = []
        videos = ViewVideos(root, views, shapes, fps)
        for e_index, episode in enumerate(track(episodes)):
            start = len(columns["index"])
            video_start = videos.seconds()
            for f_index, step in enumerate(episode.steps):
                try:
                    action = index_of[canonical_token(step["token"])]
                except (KeyError, ValueError):
                    raise ExportError(f"{episode.where(step)}: the unit {step.get('token')!r} "
                                      "is outside the vocabulary") from None
                target = step.get("ee_target") or [float("nan")] * 6
                columns["observation.state"].append(_state(step, joints))
                columns["action"].append(action)
                columns["action.token"].append(step["token"])
                columns["action.step_size"].append(float(step.get("step_size") or float("nan")))
                columns["action.ee_target"].append(list(target))
                columns["sim_time"].append(float(step.get("time") or 0.0))
                add_bookkeeping(columns, f_index, fps, e_index, start + f_index,
                                tasks.index(episode.instruction))
                for v in views:
                    image = episode.frame(step, v)
                    if image.shape != shapes[v]:
                        raise ExportError(f"{episode.frame_path(step, v)}: frame shape {image.shape} "
                                          f"differs from {shapes[v]} of the first episode")
                    videos.add(v, image)
            episode_rows.append(episode_row(e_index, episode, start, len(columns["index"]),
                                            views, video_start, fps))
        videos.close()

        state_names = POSE_NAMES + ["gripper_width"] + [f"joint_{i + 1}" for i in range(joints)]
        data_schema = pa.schema([
            ("observation.state", pa.list_(pa.float32(), len(state_names))),
            ("action", pa.int64()), ("action.token", pa.string()),
            ("action.step_size", pa.float32()), ("action.ee_target", pa.list_(pa.float32(), 6)),
            ("sim_time", pa.float32()), ("timestamp", pa.float32()), ("frame_index", pa.int64()),
            ("episode_index", pa.int64()), ("index", pa.int64()), ("task_index", pa.int64())])
        features = video_features(views, shapes, fps)
        features.update({
            "observation.state": {"dtype": "float32", "shape": [len(state_names)], "names": state_names},
            "action": {"dtype": "int64", "shape": [1], "names": vocabulary},
            "action.token": {"dtype": "string", "shape": [1], "names": None},
            "action.step_size": {"dtype": "float32", "shape": [1], "names": None},
            "action.ee_target": {"dtype": "float32", "shape": [6], "names": POSE_NAMES},
            "sim_time": {"dtype": "float32", "shape": [1], "names": None},
            **BOOKKEEPING})
        info = write_dataset(root, columns, data_schema, episode_rows, tasks, features, fps,
                             robot_type, ("observation.state", "action", "action.step_size",
                                          "action.ee_target", "sim_time", *BOOKKEEPING),
                             videos.stats)
    return {"episodes": len(episodes), "frames": info["total_frames"], "tasks": len(tasks)}


def episode_row(e_index: int, episode: Episode, start: int, end: int, views: list[str],
                video_start: float, fps: float) -> dict:
    """meta/episodes' row of an episode whose frames are rows [start, end)."""
    row = {"episode_index": e_index, "tasks": [episode.instruction], "length": end - start,
           "data/chunk_index": 0, "data/file_index": 0,
           "dataset_from_index": start, "dataset_to_index": end,
           "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
           "source_episode": str(episode.path), "success": bool(episode.success),
           "truncated": not episode.complete}
    for v in views:
        row.update({f"videos/{video_key(v)}/chunk_index": 0,
                    f"videos/{video_key(v)}/file_index": 0,
                    f"videos/{video_key(v)}/from_timestamp": video_start,
                    f"videos/{video_key(v)}/to_timestamp": video_start + (end - start) / fps})
    return row


def video_features(views: list[str], shapes: dict[str, tuple], fps: float) -> dict:
    return {video_key(v): {
        "dtype": "video", "shape": list(shapes[v]), "names": ["height", "width", "channels"],
        "info": {"video.height": shapes[v][0], "video.width": shapes[v][1],
                 "video.codec": CODEC_NAME, "video.pix_fmt": PIX_FMT,
                 "video.is_depth_map": False, "video.fps": fps, "video.channels": 3,
                 "has_audio": False}} for v in views}


def write_dataset(root: Path, columns: dict, data_schema, episode_rows: list[dict],
                  tasks: list[str], features: dict, fps: float, robot_type: str,
                  stats_names, image_stats: dict) -> dict:
    """The data file, meta/episodes, meta/tasks, info.json and stats.json
    (the videos are written already); returns info.json's content."""
    pd, pa, pq = _modules()
    (root / "data" / "chunk-000").mkdir(parents=True)
    pq.write_table(pa.Table.from_pydict(columns, schema=data_schema),
                   root / "data" / f"{CHUNK}.parquet")
    (root / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
    pq.write_table(pa.Table.from_pylist(episode_rows),
                   root / "meta" / "episodes" / f"{CHUNK}.parquet")
    # LeRobot reads the tasks as a pandas frame indexed by the task text;
    # the index lives in the file's pandas metadata, which pandas writes.
    task_frame = pd.DataFrame({"task_index": range(len(tasks))}, index=pd.Index(tasks, name="task"))
    task_frame.to_parquet(root / "meta" / "tasks.parquet")
    info = {"codebase_version": CODEBASE_VERSION, "robot_type": robot_type,
            "total_episodes": len(episode_rows), "total_frames": len(columns["index"]),
            "total_tasks": len(tasks), "chunks_size": 1000, "data_files_size_in_mb": 100,
            "video_files_size_in_mb": 500, "fps": fps,
            "splits": {"train": f"0:{len(episode_rows)}"}, "data_path": DATA_PATH,
            "video_path": VIDEO_PATH, "features": features}
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=2))
    stats = {name: _stats(np.asarray(columns[name], dtype=np.float64)) for name in stats_names}
    stats.update({video_key(v): s.result() for v, s in image_stats.items()})
    (root / "meta" / "stats.json").write_text(json.dumps(stats, indent=2))
    return info


def _stats(values: np.ndarray) -> dict:
    values = values.reshape(len(values), -1)
    return {"min": np.nanmin(values, 0).tolist(), "max": np.nanmax(values, 0).tolist(),
            "mean": np.nanmean(values, 0).tolist(), "std": np.nanstd(values, 0).tolist(),
            "count": [len(values)]}


class ViewVideos:
    """The dataset's videos, one per view, and each view's image statistics."""

    def __init__(self, root: Path, views: list[str], shapes: dict[str, tuple], fps: float):
        self.fps, self._first = fps, views[0]
        self.stats = {v: _ImageStats() for v in views}
        self._writers = {}
        for v in views:
            path = root / VIDEO_PATH.format(video_key=video_key(v), chunk_index=0, file_index=0)
            path.parent.mkdir(parents=True, exist_ok=True)
            self._writers[v] = VideoEncoder(path, shapes[v][1], shapes[v][0], fps)

    def seconds(self) -> float:
        """Where the next frame lands in every view's video (s)."""
        return self._writers[self._first].frames / self.fps

    def add(self, view: str, image: np.ndarray) -> None:
        self._writers[view].add(image)
        self.stats[view].add(image)

    def close(self) -> None:
        for writer in self._writers.values():
            writer.close()


class _ImageStats:
    """Per-channel statistics of a camera, in [0, 1], shaped [3, 1, 1] as LeRobot keeps them."""

    def __init__(self):
        self.n, self.sum, self.sq = 0, np.zeros(3), np.zeros(3)
        self.lo, self.hi = np.full(3, np.inf), np.full(3, -np.inf)

    def add(self, image: np.ndarray) -> None:
        pixels = image.reshape(-1, 3).astype(np.float64) / 255.0
        self.n += 1
        self.sum += pixels.mean(0)
        self.sq += (pixels ** 2).mean(0)
        self.lo, self.hi = np.minimum(self.lo, pixels.min(0)), np.maximum(self.hi, pixels.max(0))

    def result(self) -> dict:
        mean = self.sum / self.n
        std = np.sqrt(np.maximum(self.sq / self.n - mean ** 2, 0.0))
        shape = lambda v: v.reshape(3, 1, 1).tolist()
        return {"min": shape(self.lo), "max": shape(self.hi), "mean": shape(mean),
                "std": shape(std), "count": [self.n]}
