"""Hardware stations: the station's port contract bound to device drivers.

Each driver's library is imported only when a station is built with it, so
the simulated path, and loading a hardware scenario, never need them
(`pip install -e ".[hardware]"` brings them).
"""

from __future__ import annotations

from showharness_drake.station.hardware.config import (
    FrankyDriver, ImageFolderCamera, OpenCvCamera, PiperCanDriver, RealSenseCamera)
from showharness_drake.station.hardware.drivers import ArmDriver, CameraDriver


def make_arm_driver(scenario, arm) -> ArmDriver:
    """The driver `arm.driver` names, for that arm of `scenario` (its joints,
    tool frame and base placement come from the scenario)."""
    config = arm.driver
    if isinstance(config, FrankyDriver):
        from showharness_drake.station.hardware.franka import FrankaArm
        return FrankaArm(scenario, arm, config)
    if isinstance(config, PiperCanDriver):
        from showharness_drake.station.hardware.piper import PiperArm
        return PiperArm(scenario, arm, config)
    raise ValueError(f"arm {arm.name!r} has no hardware driver (driver: {config!r})")


def make_camera_driver(camera, config) -> CameraDriver:
    """The driver for the scenario camera `camera` (a Drake CameraConfig: its
    name, width and height) that `config` names."""
    from showharness_drake.station.hardware import cameras
    if isinstance(config, RealSenseCamera):
        return cameras.RealSenseColor(camera, config)
    if isinstance(config, OpenCvCamera):
        return cameras.OpenCvCapture(camera, config)
    if isinstance(config, ImageFolderCamera):
        return cameras.ImageFolder(camera, config)
    raise ValueError(f"camera {camera.name!r}: unknown camera driver {config!r}")
