"""The hardware drivers' own limits (station/hardware/safety.py) and the
scenario's driver blocks (station/hardware/config.py)."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from config_helpers import load_scenario_text
from showharness_drake.config_errors import ConfigError
from showharness_drake.paths import resolve_scenario
from scenario_texts import packaged_text
from showharness_drake.station.hardware import safety
from showharness_drake.station.hardware.config import DriverLimits, FrankyDriver, OpenCvCamera
from showharness_drake.station.hardware.drivers import SetpointRefused

LIMITS = DriverLimits(max_tool_speed=0.1, max_tool_rotation_speed_deg=45,
                      max_setpoint_jump=0.06, max_setpoint_rotation_jump_deg=30,
                      max_joint_speed_deg=60, joint_limit_margin_deg=2)
X0 = RigidTransform(RollPitchYaw(np.pi, 0, 0), [0.5, 0.0, 0.3])


def moved(dx=0.0, yaw_deg=0.0):
    R = X0.rotation() @ RotationMatrix.MakeZRotation(np.radians(yaw_deg))
    return RigidTransform(R, X0.translation() + [dx, 0, 0])


def test_setpoint_within_the_jumps_is_accepted():
    safety.check_setpoint("arm", X0, moved(0.04, 15), LIMITS)


@pytest.mark.parametrize("target, words", [(moved(0.07), "7.0 cm"), (moved(0, 31), "31.0 deg"),
                                           (moved(float("nan")), "nan")])
def test_setpoint_jump_is_refused_with_its_size(target, words):
    with pytest.raises(SetpointRefused, match=words.replace(".", r"\.")):
        safety.check_setpoint("arm", X0, target, LIMITS)


def test_joint_targets_near_a_limit_are_refused_by_name():
    lower, upper = np.radians([-150, 0]), np.radians([150, 180])
    safety.check_joint_targets("arm", np.radians([147, 90]), lower, upper, LIMITS)
    with pytest.raises(SetpointRefused, match="joint2 target 179.0 deg"):
        safety.check_joint_targets("arm", np.radians([0, 179]), lower, upper, LIMITS,
                                   names=["joint1", "joint2"])
    with pytest.raises(SetpointRefused, match="joint 1"):
        safety.check_joint_targets("arm", [np.nan, 1.0], lower, upper, LIMITS)


def test_pose_steps_keep_to_the_speed_caps_and_arrive():
    goal, X, dt, steps = moved(0.03, 20), X0, 0.01, 0
    while not X.IsExactlyEqualTo(goal):
        nxt = safety.step_pose_toward(X, goal, dt, LIMITS)
        assert np.linalg.norm(nxt.translation() - X.translation()) <= 0.1 * dt + 1e-12
        turn = np.degrees(np.arccos(np.clip(
            (np.trace((X.rotation().inverse() @ nxt.rotation()).matrix()) - 1) / 2, -1, 1)))
        assert turn <= 45 * dt + 1e-6
        X, steps = nxt, steps + 1
        assert steps < 1000
    # 20 deg at 45 deg/s is the slower of the two: 0.44 s
    assert steps == pytest.approx(20 / 45 / dt, abs=1.5)


def test_joint_steps_move_together_at_the_cap():
    q, goal = np.zeros(3), np.radians([30, -6, 0])
    nxt = safety.step_joints_toward(q, goal, 0.1, LIMITS)
    np.testing.assert_allclose(np.degrees(nxt), [6, -1.2, 0])
    np.testing.assert_allclose(safety.step_joints_toward(goal - 1e-4, goal, 0.1, LIMITS), goal)


def _hardware_franka(driver: str, cameras: str) -> str:
    text = packaged_text("franka_sim")
    text = text.replace("  tcp_frame:", f"  driver: {driver}\n  tcp_frame:", 1)
    return text + "\ncamera_drivers:\n" + cameras


CAMERAS = "  agentview: !ImageFolderCamera {folder: frames}\n  wrist: !OpenCvCamera {device: 0}\n"


def test_a_hardware_scenario_loads_its_driver_blocks():
    scenario = load_scenario_text(_hardware_franka("!FrankyDriver {host: 127.0.0.1}", CAMERAS))
    assert scenario.is_hardware
    assert scenario.arms[0].driver == FrankyDriver(host="127.0.0.1")
    assert scenario.camera_drivers["wrist"] == OpenCvCamera(device=0)
    assert not load_scenario_text(resolve_scenario("franka_sim").read_text()).is_hardware


@pytest.mark.parametrize("driver, cameras, field", [
    ("!FrankyDriver {host: ''}", CAMERAS, "scenario.arms[0].driver.host"),
    ("!FrankyDriver {host: h, limits: {max_setpoint_jump: 0}}", CAMERAS,
     "scenario.arms[0].driver.limits.max_setpoint_jump"),
    ("!PiperCanDriver {stream_rate: 5000}", CAMERAS, "scenario.arms[0].driver.stream_rate"),
    ("!FrankyDriver {host: h}", "  agentview: !ImageFolderCamera {folder: f}\n",
     "scenario.camera_drivers"),
    ("!FrankyDriver {host: h}", CAMERAS.replace("device: 0", "device: 0, file: v.mp4"),
     "scenario.camera_drivers.wrist"),
    ("null", CAMERAS, "scenario.arms[0].driver"),
])
def test_a_broken_driver_block_names_its_field(driver, cameras, field):
    with pytest.raises(ConfigError) as error:
        load_scenario_text(_hardware_franka(driver, cameras))
    assert error.value.field == field
