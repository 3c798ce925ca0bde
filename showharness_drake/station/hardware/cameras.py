"""Camera drivers of a hardware station: a RealSense colour stream, an
OpenCV capture (a V4L2/UVC device, a video file, an image sequence) and a
folder of images.

Each camera has a capture thread that keeps only the newest frame and the
time it arrived, so a slow policy call never backs frames up and `latest()`
returns at once. A frame is stored already fitted to the scenario camera's
size (`fit_to_camera`: centre crop to its aspect, then resize). A camera
whose newest frame is older than its `timeout` raises CameraStalled rather
than handing the policy a frozen picture.

Files (videos, sequences, recordings, folders) play at their own frame rate
on a fixed schedule and stall at their end, as a camera that stopped would.
Relative paths are taken from the working directory.
"""

from __future__ import annotations

import abc
import threading
import time
from pathlib import Path

import cv2
import numpy as np

from showharness_drake.extras import install_hint
from showharness_drake.station.hardware.drivers import CameraDriver, CameraStalled, DriverFault

# A device takes a moment to stream after it opens (USB negotiation, auto
# exposure); start() waits this long, or the camera's timeout if longer, for
# the first frame.
FIRST_FRAME_WAIT = 5.0          # s
# A video file or image sequence whose container names no frame rate.
DEFAULT_FILE_FPS = 30.0


def fit_to_camera(image: np.ndarray, width: int, height: int) -> np.ndarray:
    """`image` (HxWx3) at `width` x `height`: the largest centred crop with the
    target's aspect ratio, resized with INTER_AREA when shrinking (it averages,
    so no aliasing) and INTER_LINEAR when enlarging. Cropping rather than
    stretching keeps pixels square, so the policy sees undistorted geometry;
    the cost is a narrower field of view along the cropped side. A frame that
    already has the size passes through untouched (exact pixels)."""
    h, w = image.shape[:2]
    if w * height > width * h:          # wider than the target: crop the sides
        crop_w, crop_h = round(h * width / height), h
    else:                               # taller (or equal): crop top and bottom
        crop_w, crop_h = w, round(w * height / width)
    x0, y0 = (w - crop_w) // 2, (h - crop_h) // 2
    crop = image[y0:y0 + crop_h, x0:x0 + crop_w]
    if (crop_w, crop_h) == (width, height):
        return np.ascontiguousarray(crop)
    shrinking = crop_w > width or crop_h > height
    return cv2.resize(crop, (width, height),
                      interpolation=cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR)


class _Pacer:
    """Wakes once per period on a fixed schedule, so a file plays at its rate
    without drift; when the machine falls behind it starts the schedule again
    from now instead of bursting frames to catch up."""

    def __init__(self, period: float, stop: threading.Event):
        self._period, self._stop = period, stop
        self._due = time.monotonic()

    def wait(self) -> bool:
        """Sleep until the next frame is due; False when the camera is closing."""
        self._due += self._period
        now = time.monotonic()
        if self._due < now - self._period:
            self._due = now
        return not self._stop.wait(max(0.0, self._due - now))


class _CaptureCamera(CameraDriver):
    """The capture thread, the newest-frame handoff and the stall check every
    camera shares. A subclass opens its source in `_open()` (DriverFault when
    it cannot), yields RGB frames from `_frames()` in the capture thread
    (returning at the end of a file, with `_ended` saying so) and releases the
    source in `_release()`; the capture thread owns the source once started."""

    def __init__(self, camera, config):
        self.name = camera.name
        self.config = config
        self._size = (camera.width, camera.height)
        self._device = f"camera {camera.name}"
        self._lock = threading.Lock()
        self._arrived = threading.Condition(self._lock)     # a new frame, or the thread's end
        self._finished = False          # the capture thread has ended
        self._frame: np.ndarray | None = None
        self._stamp = 0.0               # time.monotonic() when self._frame arrived
        self._error: BaseException | None = None
        self._ended = ""                # why the source stopped delivering, for CameraStalled
        self._first = threading.Event()     # the first frame arrived, or the thread ended
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        if self._thread is not None:
            raise DriverFault(self._device, "already started")
        try:
            self._open()
        except BaseException:
            self._release()             # whatever _open got as far as opening
            raise
        self._thread = threading.Thread(target=self._capture, name=self._device, daemon=True)
        self._thread.start()
        if not self._first.wait(max(self.config.timeout, FIRST_FRAME_WAIT)):
            self.close()
            raise CameraStalled(self._device, f"no first frame within "
                                              f"{max(self.config.timeout, FIRST_FRAME_WAIT):g} s "
                                              f"of opening")
        if self._frame is None:         # the thread ended before any frame
            error = self._error
            self.close()
            if isinstance(error, DriverFault):
                raise error
            raise DriverFault(self._device, f"no frame: {error or self._ended}") from error

    def _capture(self) -> None:
        width, height = self._size
        try:
            for rgb in self._frames():
                frame = fit_to_camera(rgb, width, height)
                frame.setflags(write=False)     # shared with every caller of latest()
                with self._lock:
                    self._frame, self._stamp = frame, time.monotonic()
                    self._arrived.notify_all()
                self._first.set()
                if self._stop.is_set():
                    break
        except BaseException as e:      # reported by latest(); the thread must not die silently
            with self._lock:
                self._error = e
        finally:
            try:
                self._release()
            finally:
                self._first.set()
                with self._lock:        # a latest() waiting for a frame: none will come
                    self._finished = True
                    self._arrived.notify_all()

    def latest(self, wait: bool = True) -> np.ndarray:
        return self.latest_stamped(wait)[0]

    def latest_stamped(self, wait: bool = True) -> tuple[np.ndarray, float]:
        """latest() and the time.monotonic() at which that frame arrived."""
        timeout = self.config.timeout
        with self._lock:
            asked = time.monotonic()
            capturing = self._thread is not None and not self._finished
            if wait and self._frame is not None and asked - self._stamp > timeout and capturing:
                # Old by this thread's clock, which may itself have been held (the GIL, a
                # busy process): the capture thread gets one more timeout to deliver.
                self._arrived.wait_for(lambda: self._stamp >= asked or self._finished, timeout)
            frame, stamp, error, ended = self._frame, self._stamp, self._error, self._ended
        if error is not None:
            if isinstance(error, DriverFault):
                raise error
            raise DriverFault(self._device, f"capture failed: {error}") from error
        if frame is None:
            raise DriverFault(self._device, "not started")
        age = time.monotonic() - stamp
        if age > timeout:
            why = f"; {ended}" if ended else ""
            raise CameraStalled(self._device, f"no new frame for {age:.2f} s "
                                              f"(timeout {timeout:g} s){why}")
        return frame, stamp

    def close(self) -> None:
        self._stop.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            # A device read returns within its own timeout; the thread is a
            # daemon, so a wedged driver cannot keep the process alive.
            thread.join(timeout=max(2.0, self.config.timeout))

    @abc.abstractmethod
    def _open(self) -> None:
        """Open the source; DriverFault naming what is missing when it cannot."""

    @abc.abstractmethod
    def _frames(self):
        """Yield RGB frames as they arrive (in the capture thread)."""

    @abc.abstractmethod
    def _release(self) -> None:
        """Release whatever `_open` opened; safe when it opened nothing."""


class OpenCvCapture(_CaptureCamera):
    """A V4L2/UVC device by index (`device: 0` is /dev/video0), or a video
    file or printf-style image sequence (`file: frames/%04d.png`) through
    OpenCV. A device delivers at its own rate; a file plays at the frame rate
    its container names (an image sequence: FFmpeg's 25 fps) and then stalls."""

    kind = "opencv"

    def __init__(self, camera, config):
        super().__init__(camera, config)
        self._capture_device: cv2.VideoCapture | None = None
        self._period = 0.0
        self._backend = ""              # read at open: OpenCV forgets it on release

    def _open(self) -> None:
        c = self.config
        if c.device >= 0:
            cap = cv2.VideoCapture(c.device)
            if not cap.isOpened():
                raise DriverFault(self._device, f"cannot open video device {c.device} "
                                                f"(/dev/video{c.device} on Linux): not present, "
                                                f"busy, or no permission (the video group)")
        else:
            path = Path(c.file)
            must_exist = path.parent if "%" in path.name else path
            if not must_exist.exists():
                raise DriverFault(self._device, f"{must_exist} not found")
            cap = cv2.VideoCapture(str(path))
            if not cap.isOpened():
                raise DriverFault(self._device, f"OpenCV cannot open {c.file} as a video or "
                                                f"image sequence")
            fps = cap.get(cv2.CAP_PROP_FPS)
            self._period = 1.0 / (fps if fps > 0 else DEFAULT_FILE_FPS)
        self._capture_device, self._backend = cap, cap.getBackendName()

    def _frames(self):
        cap, source = self._capture_device, self.config.file or f"device {self.config.device}"
        pacer, count = _Pacer(self._period, self._stop), 0
        while not self._stop.is_set():
            ok, bgr = cap.read()
            if not ok:
                if self.config.file:
                    self._ended = f"{source} ended after {count} frames"
                    return
                # A device that stops (unplugged, bus reset): keep trying, and
                # latest() reports the stall once the timeout has passed.
                self._ended = f"{source} returned no frame"
                self._stop.wait(0.05)
                continue
            count, self._ended = count + 1, ""
            yield cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            if self._period and not pacer.wait():
                return

    def _release(self) -> None:
        if self._capture_device is not None:
            self._capture_device.release()

    def versions(self) -> dict[str, str]:
        return {"opencv": cv2.__version__, **({"opencv_backend": self._backend} if self._backend
                                              else {})}


class ImageFolder(_CaptureCamera):
    """The files of `folder` matching `pattern`, in name order, one per
    1/fps; at the end it starts over (`loop`) or stalls."""

    kind = "image_folder"

    def __init__(self, camera, config):
        super().__init__(camera, config)
        self._files: list[Path] = []

    def _open(self) -> None:
        folder = Path(self.config.folder)
        if not folder.is_dir():
            raise DriverFault(self._device, f"image folder {folder} not found")
        self._files = sorted((p for p in folder.glob(self.config.pattern) if p.is_file()),
                             key=lambda p: p.relative_to(folder).as_posix())
        if not self._files:
            raise DriverFault(self._device, f"no files match {self.config.pattern!r} in {folder}")

    def _frames(self):
        pacer = _Pacer(1.0 / self.config.fps, self._stop)
        while True:
            for path in self._files:
                bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
                if bgr is None:
                    raise DriverFault(self._device, f"cannot read image {path}")
                yield cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
                if not pacer.wait():
                    return
            if not self.config.loop:
                self._ended = (f"the {len(self._files)} images of {self.config.folder} ended "
                               f"(loop: false)")
                return

    def _release(self) -> None:
        pass                            # one file open at a time, closed by imread

    def versions(self) -> dict[str, str]:
        return {"opencv": cv2.__version__}


def _import_realsense(device: str):
    try:
        import pyrealsense2
    except ImportError as e:
        raise DriverFault(device, f"pyrealsense2 is not installed ({e}): "
                                  f"{install_hint('hardware')}") from None
    return pyrealsense2


class RealSenseColor(_CaptureCamera):
    """An Intel RealSense colour stream through pyrealsense2: the device with
    `serial` (rs-enumerate-devices lists them) streaming RGB at `fps`, or the
    recording `playback` (a .db3 from the RealSense Viewer or rs.recorder;
    it takes precedence over `serial`) played frame by frame at its recorded
    rate, then stalling at its end."""

    kind = "realsense"

    # Colour formats a recording may hold, as OpenCV conversions to RGB.
    _TO_RGB = {"rgb8": None, "bgr8": cv2.COLOR_BGR2RGB, "rgba8": cv2.COLOR_RGBA2RGB,
               "bgra8": cv2.COLOR_BGRA2RGB}

    def __init__(self, camera, config):
        super().__init__(camera, config)
        if not config.playback:         # a recording's rate is known once it is open
            self._rs = None                 # pyrealsense2, imported by start()
        self._pipeline = None
        self._period = 0.0
        self._info: dict[str, str] = {}

    def _open(self) -> None:
        rs = self._rs = _import_realsense(self._device)
        c = self.config
        rs_config, pipeline = rs.config(), rs.pipeline()
        if c.playback:
            path = Path(c.playback)
            if not path.is_file():
                raise DriverFault(self._device, f"RealSense recording {path} not found")
            rs_config.enable_device_from_file(str(path), repeat_playback=False)
            rs_config.enable_stream(rs.stream.color)
        else:
            # Asked first: the pipeline would wait 15 s for a device that is not there.
            connected = [d.get_info(rs.camera_info.serial_number)
                         for d in rs.context().query_devices()]
            if c.serial not in connected:
                raise DriverFault(self._device, f"no RealSense with serial {c.serial!r}; "
                                                f"connected serials: "
                                                f"{', '.join(connected) or 'none'}")
            rs_config.enable_device(c.serial)
            rs_config.enable_stream(rs.stream.color, rs.format.rgb8, c.fps)
        try:
            # Resolved before the start, so a recording is switched off real
            # time before its first frame: then it plays every frame, in order,
            # paced by this thread, where librealsense's real-time playback
            # would drop frames whenever the machine is busy.
            profile = rs_config.resolve(rs.pipeline_wrapper(pipeline))
            device = profile.get_device()
            if c.playback:
                device.as_playback().set_real_time(False)
            pipeline.start(rs_config)
        except RuntimeError as e:
            raise DriverFault(self._device, f"cannot play {c.playback}: {e}" if c.playback else
                              f"no RGB colour stream at {c.fps} fps from the RealSense "
                              f"{c.serial}: {e}") from None
        self._pipeline = pipeline
        if c.playback:
            self._period = 1.0 / profile.get_stream(rs.stream.color).fps()
            if c.timeout <= self._period:
                raise DriverFault(self._device, f"timeout {c.timeout:g} s is not longer than "
                                                f"the recording's frame period {self._period:g} s")
            self._info["realsense_recording"] = str(c.playback)
        for key, info in (("realsense_name", rs.camera_info.name),
                          ("realsense_serial", rs.camera_info.serial_number),
                          ("realsense_firmware", rs.camera_info.firmware_version)):
            try:        # supports() may say yes for a recording that lacks the field
                self._info[key] = device.get_info(info)
            except RuntimeError:
                pass

    def _frames(self):
        playback = self._pipeline.get_active_profile().get_device().as_playback() \
            if self.config.playback else None
        pacer, count = _Pacer(self._period, self._stop), 0
        while not self._stop.is_set():
            # Short waits, so the end of a recording is noticed well within the timeout.
            ok, frames = self._pipeline.try_wait_for_frames(100)
            if not ok:
                if playback is not None:
                    if playback.current_status() == self._rs.playback_status.stopped:
                        self._ended = (f"the recording {self.config.playback} ended after "
                                       f"{count} frames")
                        return
                else:
                    self._ended = "the device sent no frame"
                continue
            color = frames.get_color_frame()
            if not color:
                continue
            fmt = color.get_profile().format().name
            if fmt not in self._TO_RGB:
                raise DriverFault(self._device, f"colour format {fmt} is not supported "
                                                f"(one of {', '.join(self._TO_RGB)})")
            # Copy: the array views librealsense's frame buffer, which it reuses.
            image = np.array(np.asanyarray(color.get_data()), copy=True)
            count, self._ended = count + 1, ""
            yield image if self._TO_RGB[fmt] is None else cv2.cvtColor(image, self._TO_RGB[fmt])
            if self._period and not pacer.wait():
                return

    def _release(self) -> None:
        if self._pipeline is not None:
            try:
                self._pipeline.stop()
            except RuntimeError:        # already stopped (a recording that ended)
                pass

    def versions(self) -> dict[str, str]:
        return {"pyrealsense2": _import_realsense(self._device).__version__, **self._info}
