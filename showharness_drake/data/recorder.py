"""EpisodeRecorder: writes one episode folder, incrementally.

    <out>/metadata.json           scenario, seed, task, policy, versions; result at the end
    <out>/steps.jsonl             one row per executed unit, appended and fsync'ed as it settles
    <out>/frames/<view>/NNNN.png  each camera's frame before unit NNNN executed (final.png: last)
    <out>/video.mp4               the views side by side, one frame per decision (H.264,
                                  video.py)
    <out>/calls.jsonl             model policies: every model call (prompt, image hashes,
                                  parameters, raw answer, parsed decision, tokens, latency, cost)
    <out>/events.jsonl            model policies: the plan and its stage transitions
    <out>/dense.jsonl, dense/     with --record-rate: the measured trajectory and every view
                                  sampled at that rate (data/dense.py)

Every step is on disk the moment it settles, so a crash or Ctrl-C loses
nothing already executed; `close()` (also called on interruption) finalizes
the video and marks the result in metadata.json. Creating steps.jsonl
exclusively is the run's claim on the folder: a second run on the same folder
fails at once (EpisodeFolderTaken) and writes nothing there. Every write goes
through durable.py: a failure (a full disk, say) raises RecordingError
and leaves each file ending at a whole row.
"""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path

import av
import cv2
import numpy as np

from showharness_drake import interrupts
from showharness_drake.data.dense import DENSE_LOG, ArmSample, DenseWriter
from showharness_drake.data.episodes import read_metadata
from showharness_drake.agent.policy import pixel_sha256
from showharness_drake.durable import DurableLog, RecordingError, write_bytes, write_json_atomic
from showharness_drake.records import EpisodeListener, EpisodeOutcome, StepRecord
from showharness_drake.video import VideoEncoder

VIDEO_NAME = "video.mp4"


def software_versions() -> dict:
    import pydrake

    import showharness_drake
    versions = {"python": platform.python_version(), "numpy": np.__version__,
                "opencv": cv2.__version__, "pyav": av.__version__,
                "showharness_drake": showharness_drake.__version__}
    try:
        from importlib.metadata import version
        versions["drake"] = version("drake")
    except Exception:
        versions["drake"] = getattr(pydrake, "__version__", "unknown")
    return versions


class EpisodeFolderTaken(FileExistsError):
    """The episode folder already holds an episode, or another run is writing it."""

    def __init__(self, out: Path):
        super().__init__(f"{out} already holds an episode (or another run is writing it); "
                         "choose another --out")


class EpisodeRecorder(EpisodeListener):
    def __init__(self, out_dir: Path, metadata: dict, views: list[str], video_fps: float = 4.0,
                 progress=None):
        self.out = Path(out_dir)
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise RecordingError(self.out, e) from None
        try:
            self._steps = DurableLog(self.out / "steps.jsonl", exclusive=True)
        except FileExistsError:
            raise EpisodeFolderTaken(self.out) from None
        self.views = list(views)
        try:
            for view in self.views:
                (self.out / "frames" / view).mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise RecordingError(self.out / "frames", e) from None
        self.metadata = dict(metadata, versions=software_versions(), status="running",
                             started=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
        write_json_atomic(self.out / "metadata.json", self.metadata)
        self._logs: dict[str, DurableLog] = {}
        self._frame_hashes: dict[str, str] = {}
        self._fps = video_fps
        self._video = None
        self._video_error = None       # the video's first write failure: the rest is lost
        self._progress = progress
        self._closed = False
        self._framed_step = None       # the step whose frames are on disk
        self._pending_video = None     # its frames, captioned once every arm's unit is known
        self._caption = ""

    @property
    def rows(self) -> int:
        """Rows in steps.jsonl, each whole and on disk."""
        return self._steps.rows

    # -- EpisodeListener ---------------------------------------------------------------
    def on_decision(self, record: StepRecord, frames: dict[str, np.ndarray]) -> None:
        # A two-arm rig decides both arms from one set of frames: one row per
        # arm, the frames and the video frame once per step.
        if record.step == self._framed_step:
            self._caption += f" | {record.token}"
            return
        self._flush_video_frame()
        self._framed_step = record.step
        self._save_frames(f"{record.step:04d}", frames)
        self._frame_hashes = {v: pixel_sha256(frames[v]) for v in self.views}
        self._pending_video = frames
        self._caption = f"{record.step:02d} {record.token}"

    def on_step_end(self, record: StepRecord) -> None:
        row = record.to_dict()
        row["frames"] = {v: f"frames/{v}/{record.step:04d}.png" for v in self.views}
        row["frame_pixel_sha256"] = self._frame_hashes
        self._steps.append(row)
        if self._progress:
            self._progress(record)

    def on_episode_end(self, outcome: EpisodeOutcome, frames: dict[str, np.ndarray]) -> None:
        self._flush_video_frame()
        self._save_frames("final", frames)
        self._add_video_frame(frames, f"end: {outcome.reason}")

    def _flush_video_frame(self) -> None:
        # Held, as a row is: a stop signal between these two lines would have
        # close() add the frame a second time.
        with interrupts.held():
            if self._pending_video is not None:
                self._add_video_frame(self._pending_video, self._caption)
                self._pending_video = None

    def on_sample(self, time: float, arms: dict[str, ArmSample],
                  frames: dict[str, np.ndarray]) -> None:
        """One dense-record sample, tagged with the unit executing (the first
        unit for a sample before it starts)."""
        if DENSE_LOG not in self._logs:
            self._logs[DENSE_LOG] = DurableLog(self.out / DENSE_LOG)
            self._dense = DenseWriter(self.out, self.views, self._logs[DENSE_LOG])
        self._dense.add(time, self._framed_step or 0, arms, frames)

    def log_call(self, record: dict) -> None:
        self._append("calls.jsonl", record)

    def log_event(self, record: dict) -> None:
        self._append("events.jsonl", record)

    def _append(self, name: str, record: dict) -> None:
        if name not in self._logs:
            self._logs[name] = DurableLog(self.out / name)
        self._logs[name].append(record)

    # -- files -------------------------------------------------------------------------
    def _save_frames(self, name: str, frames: dict[str, np.ndarray]) -> None:
        for view in self.views:
            path = self.out / "frames" / view / f"{name}.png"
            ok, png = cv2.imencode(".png", cv2.cvtColor(frames[view], cv2.COLOR_RGB2BGR))
            if not ok:
                raise RecordingError(path, "the frame could not be encoded as PNG")
            write_bytes(path, png.tobytes())

    def _add_video_frame(self, frames: dict[str, np.ndarray], caption: str) -> None:
        if self._video_error is not None:
            return  # the video is lost already
        h = max(frames[v].shape[0] for v in self.views)
        tiles = [cv2.resize(frames[v], (frames[v].shape[1] * h // frames[v].shape[0], h))
                 for v in self.views]
        image = np.hstack(tiles)
        cv2.putText(image, caption, (6, h - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (20, 20, 20), 1, cv2.LINE_AA)
        # Held: a stop signal inside the encoder would drop a frame's packets
        # or repeat its timestamp, and the muxer would refuse the frames after.
        with interrupts.held():
            try:
                if self._video is None:
                    self._video = VideoEncoder(self.out / VIDEO_NAME, image.shape[1],
                                               image.shape[0], self._fps)
                self._video.add(image)
            except OSError as e:
                self._video_error = RecordingError(self.out / VIDEO_NAME, e)
                raise self._video_error from None

    def close(self, result: dict, status: str = "finished") -> None:
        """Finalize the video and write the result into metadata.json. Every
        part is tried even when an earlier one fails (the disk may be full);
        the first failure is raised at the end as a RecordingError."""
        # Held from the first line: a stop signal that comes while the episode
        # finishes (the last video frame, the index, metadata.json) is raised
        # once the folder is whole, and the interrupted path finds it closed.
        with interrupts.held():
            if self._closed:
                return
            self._closed = True
            failures = []
            try:
                self._flush_video_frame()
            except RecordingError:
                pass  # kept as the video's error, reported with the video below
            for log in (self._steps, *self._logs.values()):
                log.close()
            video = None
            if self._video is not None:
                try:
                    self._video.close()
                except OSError as e:
                    self._video_error = self._video_error or RecordingError(self.out / VIDEO_NAME, e)
                # The encoder may not see every failed write: the file must hold its index.
                if self._video_error is None and not _playable(self.out / VIDEO_NAME):
                    self._video_error = RecordingError(self.out / VIDEO_NAME,
                                                       "the video could not be finalized")
                if self._video_error is None:
                    video = VIDEO_NAME
                else:
                    failures.append(self._video_error)
            self.metadata.update(status=status, result=result, steps_recorded=self.rows,
                                 video=video, finished=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
            if failures:
                self.metadata.update(status="write_error",
                                     recording_errors=[str(e) for e in failures])
            try:
                write_json_atomic(self.out / "metadata.json", self.metadata)
            except RecordingError as e:
                failures.insert(0, e)
        if failures:
            raise failures[0]


def update_metadata(out_dir: Path | str, **fields) -> dict:
    """Set `fields` in a closed episode's metadata.json (read back through the
    reader, replaced in one rename); returns the new metadata."""
    path = Path(out_dir) / "metadata.json"
    metadata = dict(read_metadata(out_dir), **fields)
    write_json_atomic(path, metadata)
    return metadata


def moved_episode(folder: Path, out_dir: Path) -> None:
    """Point the result in `folder`'s metadata.json at `out_dir`, where the
    folder is about to live (it was recorded elsewhere, e.g. on a Ray worker)."""
    if not (Path(folder) / "metadata.json").is_file():
        return
    metadata = read_metadata(folder)
    if isinstance(metadata.get("result"), dict) and metadata["result"].get("out_dir"):
        metadata["result"]["out_dir"] = str(out_dir)
        write_json_atomic(Path(folder) / "metadata.json", metadata)


def _playable(path: Path) -> bool:
    """The mp4's top-level boxes fill the file exactly and include the index
    (moov) and the media (mdat): a writer that ran out of disk leaves no index.
    Read directly, since a decoder would print its complaints to the terminal."""
    try:
        with open(path, "rb") as f:
            end = os.fstat(f.fileno()).st_size
            position, kinds = 0, set()
            while position < end:
                f.seek(position)
                header = f.read(16)
                if len(header) < 8:
                    return False
                size, kind = int.from_bytes(header[:4], "big"), header[4:8]
                if size == 1:  # a 64-bit size follows the type
                    size = int.from_bytes(header[8:16], "big")
                elif size == 0:  # the box runs to the end of the file
                    size = end - position
                if size < 8:
                    return False
                kinds.add(kind)
                position += size
            return position == end and {b"moov", b"mdat"} <= kinds
    except OSError:
        return False
