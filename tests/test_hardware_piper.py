"""The Piper driver (station/hardware/piper.py) through the real piper_sdk and
python-can, against the CAN-level Piper double (showharness_drake/station/hardware/doubles/piper_can.py) on
python-can's virtual bus. Tool motion is measured with the double's own
kinematics (the SDK's DH table), independent of this project's model."""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import re
import time
from pathlib import Path

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix

from franky_sim_helpers import write_frames
from process_stall import hold_the_gil
from showharness_drake.station.hardware.doubles.piper_can import ENABLE, JOINT_LIMITS_DEG, PiperCanDouble, flange_pose
from showharness_drake import cli
from showharness_drake.data.episodes import read_episode, read_metadata
from showharness_drake.hardware_episode import END_DRIVER_FAULT, HardwareEpisode
from showharness_drake.paths import DIAGRAMS_DIR, resolve_scenario
from showharness_drake.policy_registry import make_policy
from showharness_drake.scenario import load_scenario
from showharness_drake.station.arm_models import make_control_plant
from showharness_drake.station.hardware import make_arm_driver
from showharness_drake.station.hardware.drivers import DriverFault, SetpointRefused
from showharness_drake.tasks.registry import get_task
from showharness_drake.tasks.trial import prepare_trial

# The Piper gripper's tool centre, 0.120 m out of the flange (models/agilex/README.md).
TCP_OFFSET = 0.120
_channels = itertools.count()


def _channel() -> str:
    # piper_sdk keeps one interface per channel name for the whole process.
    return f"piper-test-{os.getpid()}-{next(_channels)}"


def wait_until(predicate, timeout: float, period: float = 0.01) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period)
    return predicate()


class Rig:
    """Doubles and drivers for the arms of a hardware scenario, on virtual channels."""

    def __init__(self, scenario_name: str, start=None, **limits):
        """`start`: the joints every double starts at (default: each arm's home)."""
        self.scenario = load_scenario(resolve_scenario(scenario_name))
        self.doubles, self.drivers = {}, {}
        for arm in self.scenario.arms:
            channel = _channel()
            arm.driver = dataclasses.replace(
                arm.driver, interface="virtual", channel=channel,
                limits=dataclasses.replace(arm.driver.limits, **limits))
            self.doubles[arm.name] = PiperCanDouble(channel, arm.home if start is None else start).start()
            self.drivers[arm.name] = make_arm_driver(self.scenario, arm)

    def start(self, enable: bool = True) -> "Rig":
        for driver in self.drivers.values():
            driver.connect()
            if enable:
                driver.enable()
        return self

    def close(self) -> None:
        for driver in self.drivers.values():
            driver.close()
        for double in self.doubles.values():
            double.close()


@pytest.fixture
def rig_factory():
    rigs = []

    def make(scenario_name="piper_hardware", enable=True, start=None, **limits) -> Rig:
        rig = Rig(scenario_name, start, **limits)
        rigs.append(rig)
        return rig.start(enable)

    yield make
    for rig in rigs:
        rig.close()


def moved(X: RigidTransform, dp=(0.0, 0.0, 0.0), R=None) -> RigidTransform:
    return RigidTransform(X.rotation() if R is None else R, X.translation() + np.asarray(dp))


def settle(driver, X_goal: RigidTransform, timeout: float = 3.0) -> bool:
    def there():
        state = driver.read()
        return (np.linalg.norm(state.X_WT.translation() - X_goal.translation()) < 1e-3
                and np.max(np.abs(state.v)) < 1e-3)
    return wait_until(there, timeout)


def test_enable_switches_the_arm_to_can_control_and_holds_where_it_is(rig_factory):
    rig = rig_factory(enable=False)
    driver, double = rig.drivers["piper"], rig.doubles["piper"]
    state = driver.read()
    assert np.allclose(state.q, rig.scenario.arms[0].home, atol=1e-4)   # 0.001 deg frames
    with pytest.raises(DriverFault, match="not enabled"):
        driver.command_pose(state.X_WT)
    assert not double.enabled and double.ctrl_mode == 0x00
    driver.enable()
    assert double.enabled and double.ctrl_mode == 0x01
    # The tool pose from the control plant agrees with the double's DH kinematics
    # (base welded 0.14 m up, 0.30 m along x in the scenario).
    T = double.tool_pose(TCP_OFFSET)
    assert np.allclose(driver.read().X_WT.translation(), T[:3, 3] + [0.30, 0.0, 0.14], atol=1e-3)
    time.sleep(0.2)
    assert np.allclose(double.q, rig.scenario.arms[0].home, atol=1e-4)   # held, not moved
    assert driver.versions()["piper_firmware"] == "S-V1.6-3"
    assert set(driver.versions()) >= {"piper_sdk", "python-can"}


def test_a_2cm_unit_moves_the_doubles_tool_2cm(rig_factory):
    rig = rig_factory()
    driver, double = rig.drivers["piper"], rig.doubles["piper"]
    before = double.tool_pose(TCP_OFFSET)[:3, 3]
    X_goal = moved(driver.read().X_WT, (0.0, 0.0, 0.02))
    driver.command_pose(X_goal)
    assert settle(driver, X_goal)
    step = double.tool_pose(TCP_OFFSET)[:3, 3] - before
    assert 0.017 <= np.linalg.norm(step) <= 0.023
    assert np.linalg.norm(step[:2]) < 0.002          # straight up, within 2 mm
    # It took time: the stream capped the speed (0.10 m/s: 0.2 s for 2 cm).
    targets = list(double.joint_targets)
    changed = [t for (t, q), (_, q0) in zip(targets[1:], targets) if not np.array_equal(q, q0)]
    assert changed[-1] - changed[0] >= 0.15


def test_a_setpoint_past_a_joint_limit_is_refused_and_nothing_moves(rig_factory):
    # A 10 deg margin: joint 5 (48 deg at home) may go to 60 deg of its 70.
    rig = rig_factory(joint_limit_margin_deg=10.0)
    driver, double = rig.drivers["piper"], rig.doubles["piper"]
    X = driver.read().X_WT
    # Tilting the tool-down wrist toward the base about world y: 20 deg needs
    # joint 5 at 62 deg, 10 deg about 55.
    tilted = lambda deg: moved(X, R=RotationMatrix.MakeYRotation(np.radians(deg)) @ X.rotation())
    with pytest.raises(SetpointRefused, match="piper_joint5"):
        driver.command_pose(tilted(20))
    time.sleep(0.2)
    assert np.allclose(double.q, rig.scenario.arms[0].home, atol=1e-4)
    driver.command_pose(tilted(10))
    assert wait_until(lambda: np.max(np.abs(double.q - rig.scenario.arms[0].home)) > 0.05, 2.0)
    assert double.clamped_targets == 0


def test_a_setpoint_whose_only_solution_flips_the_wrist_is_refused_and_nothing_moves(rig_factory):
    # Found by a search over the driver's plant: from these joints the only
    # solution 4 cm straight down (found from home, the IK's fallback seed)
    # turns joint 4 by 113 deg and joint 6 by 110 deg: a wrist flip the
    # stream would have swept through.
    q0 = np.radians([-34.7, 72.0, -7.9, -61.5, 19.2, 76.8])
    rig = rig_factory(start=q0)
    driver, double = rig.drivers["piper"], rig.doubles["piper"]
    with pytest.raises(SetpointRefused, match=r"joint jump: .* turns piper_joint4 113\.\d deg in one unit"):
        driver.command_pose(moved(driver.read().X_WT, (0.0, 0.0, -0.04)))
    time.sleep(0.2)
    assert np.allclose(double.q, q0, atol=1e-4)


def test_a_setpoint_jump_past_the_driver_limit_is_refused(rig_factory):
    rig = rig_factory()
    driver, double = rig.drivers["piper"], rig.doubles["piper"]
    too_far = moved(driver.read().X_WT, (0.07, 0.0, 0.0))
    for _ in range(2):       # passed again (a station's next period): refused again
        with pytest.raises(SetpointRefused, match=r"7\.0 cm"):
            driver.command_pose(too_far)
    with pytest.raises(SetpointRefused, match="nan"):
        driver.command_pose(moved(driver.read().X_WT, (float("nan"), 0.0, 0.0)))
    time.sleep(0.2)
    assert np.allclose(double.q, rig.scenario.arms[0].home, atol=1e-4)


@pytest.mark.parametrize("limits, bound", [
    ({"max_joint_speed_deg": 20.0, "max_tool_speed": 1.0}, "joint"),
    ({"max_joint_speed_deg": 180.0, "max_tool_speed": 0.03}, "tool"),
])
def test_streamed_targets_keep_the_speed_limits(rig_factory, limits, bound):
    rig = rig_factory(**limits)
    driver, double = rig.drivers["piper"], rig.doubles["piper"]
    arm = rig.scenario.arms[0]
    X_goal = moved(driver.read().X_WT, (0.0, 0.03, 0.0))
    driver.command_pose(X_goal)
    time.sleep(0.1)
    speeds = []
    for _ in range(20):                                  # mid-motion
        speeds.append(np.degrees(np.max(np.abs(driver.read().v))))
        time.sleep(0.01)
    assert settle(driver, X_goal, timeout=5.0)
    assert np.max(np.abs(driver.read().v)) < 1e-3
    if bound == "joint":                                 # the measured speed is the cap's
        assert 0.8 * limits["max_joint_speed_deg"] < np.median(speeds) < 1.2 * limits["max_joint_speed_deg"]
    targets = np.array([q for _, q in double.joint_targets])
    period = 1.0 / arm.driver.stream_rate
    if bound == "joint":
        steps = np.degrees(np.max(np.abs(np.diff(targets, axis=0)), axis=1))
        cap = limits["max_joint_speed_deg"] * period
    else:
        tool = np.array([flange_pose(q)[:3, 3] + flange_pose(q)[:3, 2] * TCP_OFFSET for q in targets])
        steps = np.linalg.norm(np.diff(tool, axis=0), axis=1)
        cap = limits["max_tool_speed"] * period
    resolution = 2e-3 if bound == "joint" else 2e-5      # 0.001 deg frames
    assert steps.max() <= cap + resolution
    assert steps.max() >= 0.8 * cap                      # the cap is what set the pace


def test_the_gripper_opens_and_closes_with_the_configured_effort(rig_factory):
    rig = rig_factory()
    driver, double = rig.drivers["piper"], rig.doubles["piper"]
    driver.command_gripper(0.07)
    assert wait_until(lambda: abs(driver.read().gripper_width - 0.07) < 1e-4, 2.0)
    assert abs(double.gripper_width - 0.07) < 1e-4
    driver.command_gripper(0.0)
    assert wait_until(lambda: driver.read().gripper_width < 1e-4, 2.0)
    _, stroke, effort, code = double.gripper_commands[-1]
    assert (stroke, effort, code) == (0.0, 1000, 0x01)      # 1.0 N m in 0.001 N m, enabled
    with pytest.raises(SetpointRefused, match="gripper width"):
        driver.command_gripper(0.09)


def _targets_after(double, t0: float) -> np.ndarray:
    return np.array([q for t, q in list(double.joint_targets) if t > t0])


def test_dropped_feedback_is_a_fault_and_the_stream_holds(rig_factory):
    rig = rig_factory(max_joint_speed_deg=10.0)
    driver, double = rig.drivers["piper"], rig.doubles["piper"]
    X = driver.read().X_WT
    driver.command_pose(moved(X, (0.0, 0.0, 0.03)))
    time.sleep(0.3)                                       # mid-motion
    double.stop_feedback()
    assert wait_until(lambda: _faulted(driver), 1.5)
    with pytest.raises(DriverFault, match="no joint feedback"):
        driver.read()
    with pytest.raises(DriverFault, match="no joint feedback"):
        driver.command_pose(moved(X, (0.0, 0.0, 0.01)))
    t_fault = time.monotonic()
    time.sleep(0.3)
    held = _targets_after(double, t_fault)
    assert len(held) > 20 and np.all(held == held[0])    # still streamed, and the same target
    q_stopped = double.q
    assert np.allclose(held[0], q_stopped, atol=np.radians(0.1))
    # Feedback back: the fault is recoverable after hold().
    double.resume_feedback()
    time.sleep(0.1)
    driver.hold()
    assert wait_until(lambda: not _faulted(driver), 1.0)


def test_a_stalled_process_is_not_taken_for_lost_feedback(rig_factory):
    """The double kept nothing from being sent; this process could not listen
    for 0.8 s (longer than the 0.5 s limit): neither read() nor the stream
    thread may call that a lost link, and the arm goes on tracking."""
    rig = rig_factory()
    driver = rig.drivers["piper"]
    X = driver.read().X_WT
    for _ in range(3):
        hold_the_gil(0.8)
        assert driver.read().X_WT.IsNearlyEqualTo(X, 1e-3)
    time.sleep(0.1)
    assert not _faulted(driver)
    driver.command_pose(moved(X, (0.0, 0.0, 0.01)))
    assert settle(driver, moved(X, (0.0, 0.0, 0.01)))


@pytest.mark.parametrize("inject, words", [("press_estop", "emergency stop"),
                                           ("drop_enable", "lost their enable")])
def test_an_estop_or_lost_enable_is_a_fault_and_motion_stops(rig_factory, inject, words):
    rig = rig_factory(max_joint_speed_deg=10.0)
    driver, double = rig.drivers["piper"], rig.doubles["piper"]
    driver.command_pose(moved(driver.read().X_WT, (0.0, 0.0, 0.03)))
    time.sleep(0.3)
    getattr(double, inject)()
    assert wait_until(lambda: _faulted(driver), 1.0)
    with pytest.raises(DriverFault, match=words):
        driver.read()
    q_stopped = double.q
    t_fault = time.monotonic()
    time.sleep(0.3)
    assert np.allclose(double.q, q_stopped, atol=1e-9)
    held = _targets_after(double, t_fault)
    assert len(held) > 20 and np.all(held == held[0])
    if inject == "drop_enable":                           # enable() recovers
        driver.enable()
        assert not _faulted(driver) and double.enabled
    else:                                                 # not while the e-stop is on
        with pytest.raises(DriverFault, match="emergency stop"):
            driver.enable()


def _faulted(driver) -> bool:
    try:
        driver.read()
    except DriverFault:
        return True
    return False


def test_two_arms_on_two_channels_move_independently(rig_factory):
    rig = rig_factory("agilex_dual_hardware")
    left, right = rig.drivers["left"], rig.drivers["right"]
    assert rig.doubles["left"].channel != rig.doubles["right"].channel
    # Each driver's world poses carry its own base (left at y +0.22, right at -0.22).
    assert left.read().X_WT.translation()[1] == pytest.approx(0.22, abs=1e-3)
    assert right.read().X_WT.translation()[1] == pytest.approx(-0.22, abs=1e-3)
    right_before = rig.doubles["right"].tool_pose(TCP_OFFSET)[:3, 3]
    left_before = rig.doubles["left"].tool_pose(TCP_OFFSET)[:3, 3]
    X_goal = moved(left.read().X_WT, (0.02, 0.0, 0.0))
    left.command_pose(X_goal)
    right.command_gripper(0.05)
    assert settle(left, X_goal)
    assert wait_until(lambda: abs(right.read().gripper_width - 0.05) < 1e-4, 2.0)
    assert np.linalg.norm(rig.doubles["left"].tool_pose(TCP_OFFSET)[:3, 3] - left_before) \
        == pytest.approx(0.02, abs=0.003)
    assert np.allclose(rig.doubles["right"].tool_pose(TCP_OFFSET)[:3, 3], right_before, atol=1e-4)
    assert rig.doubles["left"].gripper_width == 0.0


def test_close_holds_then_disables_the_motors(rig_factory):
    rig = rig_factory()
    driver, double = rig.drivers["piper"], rig.doubles["piper"]
    driver.close()
    assert wait_until(lambda: not double.enabled, 1.0)
    driver.close()                                        # idempotent
    with pytest.raises(DriverFault, match="not connected"):
        driver.command_gripper(0.0)


def test_a_second_session_on_the_same_channel_needs_the_arm_again(rig_factory):
    # piper_sdk hands the same interface (and its last readings) to a second
    # driver on a channel: it must still wait for fresh feedback.
    rig = rig_factory()
    arm = rig.scenario.arms[0]
    rig.drivers["piper"].close()
    again = make_arm_driver(rig.scenario, arm)
    again.connect()
    again.enable()
    assert np.allclose(again.read().q, rig.doubles["piper"].q, atol=1e-4)
    again.close()
    rig.doubles["piper"].stop_feedback()
    with pytest.raises(DriverFault, match="no feedback from the arm"):
        make_arm_driver(rig.scenario, arm).connect()


def test_a_silent_bus_or_a_missing_can_interface_is_a_clear_error():
    scenario = load_scenario(resolve_scenario("piper_hardware"))
    arm = scenario.arms[0]
    arm.driver = dataclasses.replace(arm.driver, interface="virtual", channel=_channel())
    with pytest.raises(DriverFault, match="no feedback from the arm"):
        make_arm_driver(scenario, arm).connect()          # nothing answers on the channel
    arm.driver = dataclasses.replace(arm.driver, interface="socketcan", channel="can-absent9")
    with pytest.raises(DriverFault, match="no CAN interface 'can-absent9'.*ip link set"):
        make_arm_driver(scenario, arm).connect()


def test_the_models_joint_limits_are_the_sdks():
    # The driver checks targets against the model's limits, the double (as
    # the arm) holds the SDK's: the same, so the driver refuses before the
    # arm would clamp.
    scenario = load_scenario(resolve_scenario("piper_hardware"))
    plant = make_control_plant(scenario, scenario.arms[0])
    lower, upper = np.array(JOINT_LIMITS_DEG, float).T
    assert np.allclose(np.degrees(plant.GetPositionLowerLimits()), lower, atol=0.1)
    assert np.allclose(np.degrees(plant.GetPositionUpperLimits()), upper, atol=0.1)


# -- through the unchanged harness: showharness run on the double -------------------------

def _on_doubles(name: str, tmp_path):
    """A hardware scenario file with each arm on a virtual channel and a
    double behind it, its cameras reading PNG folders: (path, scenario, doubles)."""
    text = (DIAGRAMS_DIR / f"{name}.yaml").read_text()
    channels = {}
    for can in re.findall(r"interface: socketcan\n    channel: (can\d)", text):
        channels[can] = _channel()
        text = text.replace(f"interface: socketcan\n    channel: {can}\n",
                            f"interface: virtual\n    channel: {channels[can]}\n")
    drivers = text[text.index("camera_drivers:"):text.index("decision:")]
    folders = ""
    for i, view in enumerate(re.findall(r"(?m)^  (\w+): !", drivers)):
        write_frames(tmp_path / "frames" / view, ((60, 120, 200), (200, 120, 60))[i % 2])
        folders += f"  {view}: !ImageFolderCamera {{folder: {tmp_path / 'frames' / view}, loop: true}}\n"
    text = text.replace(drivers, "camera_drivers:\n" + folders + "\n")
    path = tmp_path / f"{name}_on_doubles.yaml"
    path.write_text(text)
    scenario = load_scenario(path)
    doubles = {arm.name: PiperCanDouble(arm.driver.channel, arm.home).start() for arm in scenario.arms}
    return path, scenario, doubles


@pytest.fixture
def hardware_file(tmp_path):
    path, scenario, doubles = _on_doubles("piper_hardware", tmp_path)
    yield path, scenario, doubles["piper"]
    doubles["piper"].close()


def _rows(out):
    return read_episode(out).steps


def test_a_scripted_episode_runs_on_the_double_through_the_unchanged_harness(hardware_file, tmp_path):
    path, scenario, double = hardware_file
    before = double.tool_pose(TCP_OFFSET)[:3, 3]
    out = tmp_path / "episode"
    code = cli.main(["run", "--scenario", str(path), "--policy", "scripted", "--tokens",
                     "MV_UP", "MV_FWD", "GRASP", "DONE", "--yes", "--out", str(out)])
    assert code == 0
    rows = _rows(out)
    assert [r["token"] for r in rows] == ["MV_UP", "MV_FWD", "GRASP", "DONE"]
    assert not any(r["timed_out"] for r in rows[:3])
    # Up 2 cm, then forward 2 cm (forward is -x on this rig), by the double's kinematics.
    moved = double.tool_pose(TCP_OFFSET)[:3, 3] - before
    assert np.allclose(moved, [-0.02, 0.0, 0.02], atol=0.003)
    assert double.gripper_width < 1e-3                    # GRASP closed the open hand
    assert double.gripper_commands[0][1] == pytest.approx(0.07)   # opened first
    meta = read_metadata(out)
    assert meta["station"] == "hardware"
    piper = meta["drivers"]["piper"]
    assert piper["driver"] == "piper_can" and piper["piper_firmware"] == "S-V1.6-3"
    assert {"piper_sdk", "python-can"} <= set(piper)
    assert wait_until(lambda: not double.enabled, 1.0)   # closed: motors disabled


def test_a_tasks_step_reaches_the_rig_as_it_reaches_the_policy(hardware_file, tmp_path):
    # block_stacking plays 1 cm units (its embodiment override): the rig
    # grounds them so too, not at the scenario's 2 cm.
    path, scenario, double = hardware_file
    before = double.tool_pose(TCP_OFFSET)[:3, 3]
    out = tmp_path / "episode"
    assert cli.main(["run", "--scenario", str(path), "--task", "block_stacking", "--policy",
                     "scripted", "--tokens", "MV_UP", "DONE", "--yes", "--out", str(out)]) == 0
    moved = double.tool_pose(TCP_OFFSET)[:3, 3] - before
    assert np.allclose(moved, [0.0, 0.0, 0.01], atol=0.003), moved
    assert read_metadata(out)["task"] == "block_stacking"


def test_dry_run_on_the_double_prints_the_state_and_moves_nothing(hardware_file, tmp_path, capsys):
    path, scenario, double = hardware_file
    code = cli.main(["run", "--scenario", str(path), "--tokens", "MV_UP", "--dry-run",
                     "--out", str(tmp_path / "dry")])
    assert code == 0
    printed = capsys.readouterr().out
    assert "port contract: ok" in printed
    assert re.search(r"piper: tool xyz \[0\.4400 -?0\.0000 0\.1800\] m", printed)   # home
    assert "piper_firmware=S-V1.6-3" in printed and "nothing moved" in printed
    assert (tmp_path / "dry" / "agentview.png").stat().st_size > 0
    assert double.received[ENABLE] == 0 and not double.joint_targets   # never enabled, no target
    assert np.allclose(double.q, scenario.arms[0].home, atol=1e-9)


def test_feedback_lost_mid_episode_ends_it_clearly_with_every_step_kept(hardware_file, tmp_path):
    path, scenario, double = hardware_file
    out = tmp_path / "episode"

    def silence_after_first(record):
        if record.step == 0:
            double.stop_feedback()
    task = get_task("block_to_plate")
    policy = make_policy("scripted", prepare_trial(scenario, task),
                         tokens=["MV_UP", "MV_DOWN", "MV_UP", "DONE"])
    result = HardwareEpisode(scenario, task, policy, out, progress=silence_after_first).run()
    assert result.reason == END_DRIVER_FAULT and "no joint feedback" in result.detail
    rows = _rows(out)
    assert rows[0]["token"] == "MV_UP" and not rows[0].get("info", {}).get("cut_short")
    assert rows[-1]["info"]["cut_short"].startswith("driver fault")
    assert read_metadata(out)["steps_recorded"] == len(rows) >= 2


def test_a_camera_that_stops_delivering_ends_the_episode_clearly_with_every_step_kept(
        hardware_file, tmp_path):
    path, scenario, double = hardware_file
    out = tmp_path / "episode"
    episode = None

    def freeze_after_first(record):
        if record.step == 0:    # the capture thread stops: the last frame only ages from here
            episode.station.camera_drivers["agentview"].close()
    task = get_task("block_to_plate")
    policy = make_policy("scripted", prepare_trial(scenario, task),
                         tokens=["MV_UP", "MV_DOWN"] * 4 + ["DONE"])
    episode = HardwareEpisode(scenario, task, policy, out, progress=freeze_after_first)
    result = episode.run()
    assert result.reason == END_DRIVER_FAULT
    assert "camera agentview: no new frame for" in result.detail   # not a frozen frame
    rows = _rows(out)
    assert rows[0]["token"] == "MV_UP" and len(rows) < 9
    assert read_metadata(out)["steps_recorded"] == len(rows)
    assert wait_until(lambda: not double.enabled, 1.0)    # motion stopped, motors off


def test_dry_run_of_the_two_arm_rig_reads_both_doubles(tmp_path, capsys):
    path, scenario, doubles = _on_doubles("agilex_dual_hardware", tmp_path)
    try:
        code = cli.main(["run", "--scenario", str(path), "--tokens", "MV_UP", "--dry-run",
                         "--out", str(tmp_path / "dry")])
        captured = capsys.readouterr()
    finally:
        for double in doubles.values():
            double.close()
    printed = captured.out
    assert code == 0 and "nothing moved" in printed, captured.err
    assert re.search(r"left: tool xyz \[0\.4400 0\.2200 0\.1800\] m", printed)
    assert re.search(r"right: tool xyz \[0\.4400 -0\.2200 0\.1800\] m", printed)
    for view in ("agentview", "left_wrist", "right_wrist"):
        assert (tmp_path / "dry" / f"{view}.png").stat().st_size > 0
    assert all(d.received[ENABLE] == 0 for d in doubles.values())


def test_a_scripted_episode_drives_both_arms_of_the_two_arm_rig(tmp_path):
    """Every decision is one unit per arm: both doubles take each unit, and
    the folder has one row per arm per decision."""
    path, scenario, doubles = _on_doubles("agilex_dual_hardware", tmp_path)
    before = {name: d.tool_pose(TCP_OFFSET)[:3, 3] for name, d in doubles.items()}
    out = tmp_path / "episode"
    try:
        code = cli.main(["run", "--scenario", str(path), "--policy", "scripted", "--tokens",
                         "MV_UP", "MV_FWD", "GRASP", "DONE", "--yes", "--out", str(out)])
        assert code == 0
        for name, double in doubles.items():
            moved = double.tool_pose(TCP_OFFSET)[:3, 3] - before[name]
            assert np.allclose(moved, [-0.02, 0.0, 0.02], atol=0.003), name
            assert double.gripper_width < 1e-3, name
            assert wait_until(lambda: not double.enabled, 1.0), name
    finally:
        for double in doubles.values():
            double.close()
    rows = _rows(out)
    for arm in ("left", "right"):
        assert [r["token"] for r in rows if r["arm"] == arm] == ["MV_UP", "MV_FWD", "GRASP", "DONE"]
    meta = read_metadata(out)
    assert all(meta["drivers"][arm]["driver"] == "piper_can" for arm in ("left", "right"))
    assert meta["steps_recorded"] == len(rows)


def test_a_fine_tuned_model_drives_the_double_through_showharness_run(tmp_path):
    """--policy ft on hardware: the tiny model (trained here on two simulated
    Franka demonstrations) picks the units from the double rig's camera frames."""
    pytest.importorskip("torch")
    from ft_helpers import record_demos, tiny_checkpoint, tiny_config

    from showharness_drake.paths import DEFAULT_SCENARIO
    from showharness_drake.train.loop import train

    demos = record_demos(load_scenario(DEFAULT_SCENARIO), tmp_path / "demos", [0, 1])
    run = tmp_path / "ft_run"
    train(tiny_config(tiny_checkpoint(tmp_path / "tiny"), [demos], run, max_steps=30,
                      learning_rate=5e-3, modules_to_save=["lm_head"]))
    path, scenario, doubles = _on_doubles("piper_hardware", tmp_path)
    path.write_text(path.read_text().replace("max_steps: 50", "max_steps: 4"))
    out = tmp_path / "episode"
    try:
        code = cli.main(["run", "--scenario", str(path), "--policy", "ft", "--model-path", str(run),
                         "--yes", "--out", str(out)])
    finally:
        doubles["piper"].close()
    assert code in (0, 1)          # DONE, or the 4-unit cap
    rows = _rows(out)
    calls = [json.loads(line) for line in (out / "calls.jsonl").read_text().splitlines()]
    meta = read_metadata(out)
    assert meta["policy"] == "ft" and meta["station"] == "hardware"
    assert meta["result"]["reason"] in ("done", "step_cap")
    assert 1 <= len(rows) == len(calls) <= 4
    for row, call in zip(rows, calls):
        assert call["chosen"] == row["token"] == max(call["candidates"], key=call["candidates"].get)
        assert call["frame_pixel_sha256"] == row["frame_pixel_sha256"]   # the double rig's frames


def test_run_with_the_ft_policy_needs_its_run_folder(hardware_file, capsys):
    path, _, _ = hardware_file
    assert cli.main(["run", "--scenario", str(path), "--policy", "ft", "--yes"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "--model-path" in err


def test_gumi_keeps_the_arm_enabled_from_one_episode_to_the_next(tmp_path):
    """GUMI on hardware connects once: a new episode enables the arm again and
    opens the hand, but the motors never go off in between (a Piper's close
    would disable them); stopping GUMI closes the devices."""
    import threading

    from showharness_drake.gumi.controller import GumiController
    from showharness_drake.gumi.keys import parse_command

    _, scenario, doubles = _on_doubles("piper_hardware", tmp_path)
    double = doubles["piper"]
    controller = GumiController(scenario, get_task("block_to_plate"), tmp_path / "gumi")
    watching, went_limp = threading.Event(), threading.Event()

    def watch():
        while watching.is_set():
            if not double.enabled:
                went_limp.set()
            time.sleep(0.002)
    try:
        controller.start()
        first = controller.submit("step", units=parse_command("q")).result(timeout=60)
        assert first["history"][0]["token"] == "MV_UP" and first["history"][0]["status"] == "ok"
        assert double.enabled
        watching.set()
        watcher = threading.Thread(target=watch)
        watcher.start()
        second = controller.submit("new").result(timeout=60)
        after = controller.submit("step", units=parse_command("e")).result(timeout=60)
        watching.clear()
        watcher.join()
        assert second["episode"] != first["episode"] and after["history"][0]["token"] == "MV_DOWN"
        assert not went_limp.is_set(), "the motors went off between two episodes"
    finally:
        watching.clear()
        controller.stop()
        assert wait_until(lambda: not double.enabled, 1.0)    # stopped: devices closed
        double.close()
    first_folder = read_metadata(Path(first["episode"]))
    assert first_folder["status"] == "interrupted" and first_folder["station"] == "hardware"


def test_gumi_ends_the_episode_on_a_fault_while_the_person_thinks(tmp_path):
    """No unit runs while GUMI waits for a key, yet lost feedback then ends the
    episode within a few idle refreshes, as a driver fault with the reason."""
    from showharness_drake.gumi.controller import GumiController
    from showharness_drake.gumi.keys import parse_command

    _, scenario, doubles = _on_doubles("piper_hardware", tmp_path)
    double = doubles["piper"]
    controller = GumiController(scenario, get_task("block_to_plate"), tmp_path / "gumi")
    try:
        controller.start()
        first = controller.submit("step", units=parse_command("q")).result(timeout=60)
        assert first["history"][0]["status"] == "ok" and first["running"]
        double.stop_feedback()
        assert wait_until(lambda: not controller.snapshot()[0]["running"], 3.0)
        state = controller.snapshot()[0]
        assert state["outcome"]["reason"] == END_DRIVER_FAULT
        assert "no joint feedback" in state["outcome"]["detail"]
        assert len(state["history"]) == 1                   # nothing else was executed
    finally:
        controller.stop()
        double.close()
    metadata = read_metadata(Path(first["episode"]))
    assert metadata["status"] == END_DRIVER_FAULT and metadata["steps_recorded"] == 1
