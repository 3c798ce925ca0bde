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
    and logged; motion toward an accepted setpoint is rate limited. Each
    field has a range (LIMIT_RANGES): a limit past the hardware's own is no
    limit at all."""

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
            check_range(f"limits.{field.name}", getattr(self, field.name),
                        **LIMIT_RANGES[field.name])


# The ranges of DriverLimits, shared by every arm, so the bounds are those of
# the supported arm that allows the least: the Panda's Cartesian limits
# (1.7 m/s, 2.5 rad/s = 143 deg/s; the FR3 allows more) and the Piper's
# slowest joints (J1 and J3, 3.14 rad/s = 180 deg/s, models/agilex/piper.sdf).
LIMIT_RANGES = {
    "max_tool_speed": dict(above=0, at_most=1.7),
    "max_tool_rotation_speed_deg": dict(above=0, at_most=143.0),
    # A unit is 2-4 cm (embodiment max_translation_per_step <= 0.2 m): a
    # setpoint further away than that and its tracking lag is no step.
    "max_setpoint_jump": dict(above=0, at_most=0.25),
    "max_setpoint_rotation_jump_deg": dict(above=0, at_most=90.0),
    "max_joint_speed_deg": dict(above=0, at_most=180.0),
    # 30 deg still leaves the Piper's narrowest joint (J5, +-70 deg) 80 deg.
    "joint_limit_margin_deg": dict(at_least=0, at_most=30.0),
    # 2 s without feedback is a lost arm, whatever the link.
    "state_timeout": dict(above=0, at_most=2.0),
}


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
        # The Franka Hand moves each finger at up to 0.05 m/s: 0.1 m/s of width.
        check_range("driver.gripper_speed", self.gripper_speed, above=0, at_most=0.1)


@dataclasses.dataclass
class PiperCanDriver:
    """An AgileX Piper through piper_sdk over python-can (`socketcan` on a
    robot, `virtual` in the tests, `udp_multicast_group` for `showharness double piper`)."""

    interface: str = "socketcan"    # python-can bustype
    channel: str = "can0"
    stream_rate: float = 200.0      # Hz of the joint target stream
    gripper_effort: float = 1.0     # N m, the gripper's grip effort (SDK range 0-5)
    limits: DriverLimits = dataclasses.field(default_factory=DriverLimits)

    def validate(self) -> None:
        for field in ("interface", "channel"):
            if not getattr(self, field):
                raise ConfigError(f"driver.{field}", "is required")
        # The speed caps are per stream period: at 50 Hz and 180 deg/s a target
        # moves a joint at most 3.6 deg; a slower stream would move it in jumps.
        check_range("driver.stream_rate", self.stream_rate, at_least=50, at_most=1000)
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
        check_range("camera.fps", self.fps, above=0, at_most=90)   # the D4xx's fastest stream
        _check_timeout(self.timeout)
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
        _check_timeout(self.timeout)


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
        check_range("camera.fps", self.fps, above=0, at_most=240)
        _check_timeout(self.timeout)
        _check_timeout_covers_a_frame(self.timeout, self.fps)


def _check_timeout(timeout: float) -> None:
    # A camera silent for longer would leave the policy deciding on an old view.
    check_range("camera.timeout", timeout, above=0, at_most=5.0)


def _check_timeout_covers_a_frame(timeout: float, fps: float) -> None:
    if timeout <= 1.0 / fps:
        raise ConfigError("camera.timeout", f"{timeout:g} s must be longer than the frame period "
                                            f"1/fps = {1.0 / fps:g} s, or every frame counts as "
                                            "a stall")


CameraDriverConfig = RealSenseCamera | OpenCvCamera | ImageFolderCamera
