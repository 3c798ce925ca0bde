"""The one video encoder: H.264 in an mp4, through PyAV (libx264).

The episode video (data/recorder.py) and the LeRobot export (data/lerobot.py)
both write with VideoEncoder. H.264 in yuv420p is what browsers, VS Code,
GitHub and Jupyter play. yuv420p halves the colour resolution in both
directions, so a frame with an odd width or height is padded by one copy of
its last column or row. libx264 refuses a frame wider or taller than
MAX_SIDE; the scenario checks its cameras with size_problem before anything
runs.

Every failure (a full disk, a file size limit, a size the encoder refuses)
is raised as an OSError carrying FFmpeg's reason, for the writer to report.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import av
import numpy as np

CODEC = "libx264"
CODEC_NAME = "h264"
PIX_FMT = "yuv420p"
# libx264 refuses a side over this (avcodec_open2 fails), whatever the other side.
MAX_SIDE = 16384
# Constant quality, a keyframe every second frame and no B-frames, so a reader
# seeks to any frame cheaply and every packet is muxed as soon as it is encoded.
OPTIONS = {"crf": "18", "g": "2", "bf": "0"}


def encoded_size(width: int, height: int) -> tuple[int, int]:
    """The frame size in the file: each side rounded up to even."""
    return width + width % 2, height + height % 2


def size_problem(width: int, height: int) -> str | None:
    """Why the encoder would refuse a width x height frame, or None."""
    if max(encoded_size(width, height)) > MAX_SIDE:
        return f"the video takes at most {MAX_SIDE} pixels a side"
    return None


class VideoEncoder:
    """Frames (H x W x 3 RGB, uint8) written one by one at `fps` into `path`."""

    def __init__(self, path: Path | str, width: int, height: int, fps: float):
        self.path = Path(path)
        self.width, self.height = encoded_size(width, height)
        rate = Fraction(fps).limit_denominator(1001)
        self._time_base = 1 / rate
        self.frames = 0
        self._container = None
        try:
            self._container = av.open(str(self.path), mode="w")
            self._stream = self._container.add_stream(CODEC, rate=rate, options=OPTIONS)
            self._stream.width, self._stream.height = self.width, self.height
            self._stream.pix_fmt = PIX_FMT
            self._stream.codec_context.open()  # refuses a size here, not at the first frame
        except (av.FFmpegError, ValueError) as e:
            self._abandon()
            raise _os_error(e) from None

    def add(self, image: np.ndarray) -> None:
        h, w = image.shape[:2]
        if (w, h) != (self.width, self.height):
            image = np.pad(image, ((0, self.height - h), (0, self.width - w), (0, 0)), mode="edge")
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
        frame.pts, frame.time_base = self.frames, self._time_base
        try:
            for packet in self._stream.encode(frame):
                self._container.mux(packet)
        except av.FFmpegError as e:
            self._abandon()  # the file is lost: closed, with no index
            raise _os_error(e) from None
        self.frames += 1

    def close(self) -> None:
        """Flush the encoder and write the index (moov). The file is closed
        even when that fails; the failure is raised afterwards."""
        if self._container is None:
            return
        try:
            for packet in self._stream.encode():
                self._container.mux(packet)
            self._container.close()
        except av.FFmpegError as e:
            self._abandon()
            raise _os_error(e) from None
        self._container = None

    def _abandon(self) -> None:
        if self._container is not None:
            try:
                self._container.close()
            except av.FFmpegError:
                pass  # the first failure is the one reported
            self._container = None


def _os_error(e: Exception) -> OSError:
    if isinstance(e, OSError):
        return e
    return OSError(getattr(e, "errno", None), getattr(e, "strerror", None) or str(e))
