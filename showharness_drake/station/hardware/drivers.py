"""What every hardware driver provides: the station's side of a real arm or camera.

A driver owns its device's I/O in its own thread (started by `connect()` /
`start()`), so a slow policy call or a busy Drake loop never starves a 1 kHz
robot loop or a CAN stream: the methods here only exchange the newest values
with that thread and return at once. Poses are in the scenario's world frame
(the driver knows its arm's base placement), widths in metres.
"""

from __future__ import annotations

import abc
import dataclasses
import threading
import time

import numpy as np
from pydrake.math import RigidTransform


class DriverFault(RuntimeError):
    """The device failed (lost connection, stale feedback, a reflex, a stalled
    camera). `recoverable`: the driver may try again after `hold()`."""

    def __init__(self, device: str, message: str, recoverable: bool = False):
        self.device, self.recoverable = device, recoverable
        super().__init__(f"{device}: {message}")


class SetpointRefused(DriverFault):
    """A command beyond the driver's own limits; nothing moved."""

    def __init__(self, device: str, message: str):
        super().__init__(device, message, recoverable=True)


class CameraStalled(DriverFault):
    """No new frame within the camera's timeout."""


@dataclasses.dataclass(frozen=True)
class ArmState:
    """One reading of an arm, as the station's measured ports publish it."""

    stamp: float                    # time.monotonic() when it was read from the device
    q: np.ndarray                   # arm joint positions (rad), the scenario's joint order
    v: np.ndarray                   # arm joint velocities (rad/s)
    X_WT: RigidTransform            # tool (tcp_frame) pose in the world
    gripper_width: float            # m between the fingers
    wrench: np.ndarray              # [torque; force] at the tool in the world; zeros if unknown


class FeedbackWatch:
    """How long a device has been silent, judged by the driver's I/O thread
    on a clock that leaves out the time this process stood still.

    Every Python thread of the process stops while the OS parks it or a long
    native call holds the GIL: the device goes on sending, but the thread that
    takes its frames in cannot run either. Without this, the I/O thread's first
    tick after such a stall would see the last frame as old and call a
    healthy link lost. A gap between ticks longer than `stall` counts only
    `stall` towards the silence, so a link that is really lost is still found
    (a little later) when the process is starved tick after tick."""

    def __init__(self, stall: float = 0.05):
        self.stall = stall
        self._ticked = threading.Condition()
        self._last_tick: float | None = None     # the I/O thread's alone
        self._silence = 0.0
        self._done: float | None = None          # the last finished tick, under _ticked

    def heard(self, now: float) -> None:
        """Fresh feedback arrived at `now` (the I/O thread's tick)."""
        self._advance(now)
        self._silence = 0.0

    def silence(self, now: float) -> float:
        """Nothing new at this tick: the seconds of silence so far."""
        self._advance(now)
        return self._silence

    def _advance(self, now: float) -> None:
        if self._last_tick is not None:
            self._silence += min(max(0.0, now - self._last_tick), self.stall)
        self._last_tick = now

    def tick_done(self, now: float) -> None:
        """The I/O thread finished the tick it began at `now`: whatever it
        found (a fault included) is published."""
        with self._ticked:
            self._done = now
            self._ticked.notify_all()

    def judged(self, stamp: float, timeout: float) -> bool:
        """For another thread (read()), about a reading the I/O thread stamped:
        True when it is within `timeout` of now or, older by this thread's clock
        (which may itself have just been held), once the I/O thread has
        finished a tick since (its verdict, a fault included, is published);
        False when the I/O thread did not tick within `timeout`."""
        now = time.monotonic()
        if now - stamp <= timeout:
            return True
        with self._ticked:
            return self._ticked.wait_for(
                lambda: self._done is not None and self._done >= now, timeout)


class ArmDriver(abc.ABC):
    """One arm. Lifecycle: connect() -> enable() -> command_*()/read() ... -> close()."""

    kind: str = ""                  # "franky", "piper_can": written into metadata.json

    @abc.abstractmethod
    def connect(self) -> None:
        """Open the connection and start the I/O thread. Moves nothing."""

    @abc.abstractmethod
    def enable(self) -> None:
        """Make the arm ready to move (motors on, control mode set), holding
        where it is. Commands before this raise DriverFault."""

    @abc.abstractmethod
    def read(self) -> ArmState:
        """The newest state. DriverFault when none arrived within the limits'
        state_timeout, or the I/O thread stopped on an error."""

    @abc.abstractmethod
    def command_pose(self, X_WT: RigidTransform) -> None:
        """A new tool setpoint; the I/O thread moves toward it at bounded speed.
        SetpointRefused (nothing moves) when it breaks the driver's limits."""

    @abc.abstractmethod
    def command_gripper(self, width: float) -> None:
        """A new finger opening (m), closed with the configured force/effort."""

    @abc.abstractmethod
    def hold(self) -> None:
        """Stop and hold the current pose (Ctrl-C, a fault, the end)."""

    @abc.abstractmethod
    def close(self) -> None:
        """Hold, disable where the robot supports it, and close the connection.
        Safe to call more than once and after a fault."""

    @abc.abstractmethod
    def versions(self) -> dict[str, str]:
        """Library and device versions for the episode's metadata.json."""

    def clock(self) -> float | None:
        """The device's own clock (s, any origin) where it reports one, so a
        simulated peer that runs slower than real time paces the episode
        (station/hardware/pacing.py); None: it keeps real time."""
        return None


class CameraDriver(abc.ABC):
    """One camera. Lifecycle: start() -> latest() ... -> close()."""

    kind: str = ""                  # "realsense", "opencv", "image_folder"

    @abc.abstractmethod
    def start(self) -> None:
        """Open the device and start the capture thread."""

    @abc.abstractmethod
    def latest(self, wait: bool = True) -> np.ndarray:
        """The newest frame, RGB HxWx3 uint8 at the scenario camera's size.
        CameraStalled when no new frame came within the timeout (never a
        frozen frame). `wait`: first give a capture thread that may just have
        been held (a stalled process) up to one more timeout to deliver;
        False answers at once (live views)."""

    @abc.abstractmethod
    def close(self) -> None:
        """Stop the capture thread and release the device. Idempotent."""

    @abc.abstractmethod
    def versions(self) -> dict[str, str]:
        """Library and device versions for metadata.json."""
