"""Scenario blocks for hardware stations: one driver per arm, one per camera.

Tagged unions, as Drake's hardware_sim `model_drivers`:

    arms:
    - name: arm
      ...
      driver: !FrankyDriver {host: 172.16.0.2}
    camera_drivers:
      agentview: !RealSenseCamera {serial: "123456789"}

Plain dataclasses with no driver imports, so loading a hardware scenario
never needs the driver libraries; station/hardware/__init__.py imports a
driver's module only when a station is built with it.
"""

# No `from __future__ import annotations`: the YAML loader reads the field
# types from the dataclass fields, and needs them as types, not strings.
import dataclasses

from showharness_drake.config_errors import ConfigError, check_range


@dataclasses.dataclass
class DriverLimits:
    """What a driver enforces on its own, whatever the policy and the
    interpreter ask (station/hardware/safety.py). A setpoint beyond a jump
    limit, or joint targets within the margin of a joint limit, are refused
    and logged; motion toward an accepted setpoint is rate limited."""

    max_tool_speed: float = 0.10            # m/s of the tool frame
    max_tool_rotation_speed_deg: float = 45.0   # deg/s of the tool frame
    # A new setpoint may be at most this far from the measured tool pose.
    max_setpoint_jump: float = 0.06         # m (an MV unit is 2-4 cm)
    max_setpoint_rotation_jump_deg: float = 30.0  # deg (a ROTATE unit is 15)
    max_joint_speed_deg: float = 60.0       # deg/s, joint-streaming drivers
    joint_limit_margin_deg: float = 2.0     # targets closer than this to a limit are refused
    # Without fresh feedback for this long the driver reports a fault.
    state_timeout: float = 0.5              # s

    def validate(self) -> None:
        for field in dataclasses.fields(self):
            bound = {"at_least": 0} if field.name == "joint_limit_margin_deg" else {"above": 0}
            check_range(f"limits.{field.name}", getattr(self, field.name), **bound)


@dataclasses.dataclass
class FrankyDriver:
    """A Franka arm (FR3 or Panda) through franky (`pip install franky-control`)."""

    host: str = ""                  # the robot's FCI address, e.g. 172.16.0.2
    # franky's relative dynamics factor (0, 1]: scales its velocity, acceleration and jerk limits.
    dynamics_factor: float = 0.1
    # libfranka's real-time check: True on a robot PC with a PREEMPT_RT kernel;
    # False where there is none (franky-sim, a desktop kernel).
    realtime: bool = True
    gripper_speed: float = 0.05     # m/s of the fingers
    limits: DriverLimits = dataclasses.field(default_factory=DriverLimits)

    def validate(self) -> None:
        if not self.host:
            raise ConfigError("driver.host", "is required (the robot's address)")
        check_range("driver.dynamics_factor", self.dynamics_factor, above=0, at_most=1)
        check_range("driver.gripper_speed", self.gripper_speed, above=0)


@dataclasses.dataclass
class PiperCanDriver:
    """An AgileX Piper through piper_sdk over python-can (`socketcan` on a
    robot, `virtual` in the tests)."""

    interface: str = "socketcan"    # python-can bustype
    channel: str = "can0"
    stream_rate: float = 200.0      # Hz of the joint target stream
    gripper_effort: float = 1.0     # N m, the gripper's grip effort (SDK range 0-5)
    limits: DriverLimits = dataclasses.field(default_factory=DriverLimits)

    def validate(self) -> None:
        for field in ("interface", "channel"):
            if not getattr(self, field):
                raise ConfigError(f"driver.{field}", "is required")
        check_range("driver.stream_rate", self.stream_rate, above=0, at_most=1000)
        check_range("driver.gripper_effort", self.gripper_effort, at_least=0, at_most=5)


ArmDriverConfig = FrankyDriver | PiperCanDriver


@dataclasses.dataclass
class RealSenseCamera:
    """An Intel RealSense colour stream through pyrealsense2; `playback` names
    a recording to play instead of a device."""

    serial: str = ""
    playback: str = ""
    fps: int = 30
    timeout: float = 1.0            # s without a new frame: CameraStalled

    def validate(self) -> None:
        if not (self.serial or self.playback):
            raise ConfigError("camera", "!RealSenseCamera needs a serial or a playback file")
        check_range("camera.fps", self.fps, above=0)
        check_range("camera.timeout", self.timeout, above=0)
        if not self.playback:           # a recording's rate is known once it is open
            _check_timeout_covers_a_frame(self.timeout, self.fps)


@dataclasses.dataclass
class OpenCvCamera:
    """A V4L2/UVC device (`device: 0`) or a video file / printf-style image
    sequence (`file: frames/%04d.png`) through OpenCV."""

    device: int = -1                # -1: use `file`
    file: str = ""
    timeout: float = 1.0

    def validate(self) -> None:
        if (self.device >= 0) == bool(self.file):
            raise ConfigError("camera", "!OpenCvCamera needs exactly one of device (>= 0) or file")
        check_range("camera.timeout", self.timeout, above=0)


@dataclasses.dataclass
class ImageFolderCamera:
    """The images of a folder in name order, one per frame period (replays,
    tests); `loop` starts over at the end, otherwise the camera stalls there."""

    folder: str = ""
    pattern: str = "*.png"
    fps: float = 10.0
    loop: bool = False
    timeout: float = 1.0

    def validate(self) -> None:
        if not self.folder:
            raise ConfigError("camera.folder", "is required")
        check_range("camera.fps", self.fps, above=0)
        check_range("camera.timeout", self.timeout, above=0)
        _check_timeout_covers_a_frame(self.timeout, self.fps)


def _check_timeout_covers_a_frame(timeout: float, fps: float) -> None:
    if timeout <= 1.0 / fps:
        raise ConfigError("camera.timeout", f"{timeout:g} s must be longer than the frame period "
                                            f"1/fps = {1.0 / fps:g} s, or every frame counts as "
                                            "a stall")


CameraDriverConfig = RealSenseCamera | OpenCvCamera | ImageFolderCamera
