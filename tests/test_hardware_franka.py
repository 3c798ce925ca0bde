"""The Franka hardware station against franky-sim: the real franky client,
the real libfranka protocol, a simulated FR3 on a loopback address.

franky-sim runs at 0.4-0.8x real time on this machine's cores, so the
episodes here are a few units each. It enforces no joint limits and raises
no reflexes: the refusals tested here are this project's own checks.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import threading
import time

import numpy as np
import pytest
from pydrake.math import RigidTransform

pytest.importorskip("franky")
pytest.importorskip("franky_sim")

from process_stall import hold_the_gil  # noqa: E402
from franky_sim_helpers import (  # noqa: E402,F401 (sim: the server fixture)
    FRANKY_SIM_SCENARIO, free_loopback, franky_sim, franky_sim_scenario, sim,
    write_franky_sim_scenario)

from showharness_drake import cli  # noqa: E402
from showharness_drake.commands import run as run_command  # noqa: E402
from showharness_drake.data.episodes import read_episode, read_metadata
from showharness_drake.hardware_episode import END_DRIVER_FAULT, HardwareEpisode  # noqa: E402
from showharness_drake.paths import DIAGRAMS_DIR  # noqa: E402
from showharness_drake.policy_registry import make_policy  # noqa: E402
from config_helpers import load_scenario_text  # noqa: E402
from showharness_drake.scenario import load_scenario  # noqa: E402
from showharness_drake.station import ports  # noqa: E402
from showharness_drake.station.arm_models import make_control_plant  # noqa: E402
from showharness_drake.station.factory import make_station  # noqa: E402
from showharness_drake.station.hardware.drivers import DriverFault, SetpointRefused  # noqa: E402
from showharness_drake.station.hardware.franka import FrankaArm  # noqa: E402
from showharness_drake.station.hardware.station import HardwareStation  # noqa: E402
from showharness_drake.tasks.registry import get_task  # noqa: E402
from showharness_drake.tasks.trial import prepare_trial  # noqa: E402


@pytest.fixture
def scenario(sim, tmp_path):
    return franky_sim_scenario(sim.host, tmp_path / "frames")


def _episode(scenario, tokens, out=None, progress=None):
    task = get_task("block_to_plate")
    policy = make_policy("scripted", prepare_trial(scenario, task), tokens=tokens)
    return HardwareEpisode(scenario, task, policy, out, progress=progress)


def _rows(out):
    return read_episode(out).steps


def _driver(scenario):
    arm = scenario.arms[0]
    driver = FrankaArm(scenario, arm, arm.driver)
    driver.connect()
    return driver


def _reading(scenario):
    """The arm's state through a connection of its own (the robot takes one at a time)."""
    driver = _driver(scenario)
    try:
        return driver.read()
    finally:
        driver.close()


def test_a_stalled_process_is_not_taken_for_a_lost_connection(scenario):
    """This process could not run for 0.8 s (over the 0.5 s limit) while the
    robot went on sending: read() waits for the arm loop's judgement."""
    driver = _driver(scenario)
    try:
        q = driver.read().q
        for _ in range(3):
            hold_the_gil(0.8)
            assert np.allclose(driver.read().q, q, atol=1e-4)
    finally:
        driver.close()


def test_hardware_station_has_the_port_contract_and_no_privileged_port(scenario):
    station = make_station(scenario)
    assert isinstance(station, HardwareStation)
    ports.check_station_ports(station, ["franka"], ["agentview", "wrist"], hardware=True)
    outputs = {station.get_output_port(i).get_name() for i in range(station.num_output_ports())}
    assert not outputs & set(ports.PRIVILEGED_OUTPUTS)
    with pytest.raises(ports.PortContractError, match="missing outputs"):
        ports.check_station_ports(station, ["franka"], ["agentview", "wrist"], hardware=False)


def test_the_hardware_scenario_carries_the_fr3_limits_not_the_pandas():
    for path in (FRANKY_SIM_SCENARIO, DIAGRAMS_DIR / "franka_hardware.yaml"):
        scenario = load_scenario(path)
        plant = make_control_plant(scenario, scenario.arms[0])
    # FR3 datasheet: joint 6 in [0.5445, 4.5169] rad, joint 7 +-3.0159 (the Panda: [-0.0175, 3.7525], +-2.8973).
        assert plant.GetPositionLowerLimits()[5] == pytest.approx(0.5445)
        assert plant.GetPositionUpperLimits()[5] == pytest.approx(4.5169)
        assert plant.GetPositionUpperLimits()[6] == pytest.approx(3.0159)
        assert plant.GetVelocityUpperLimits()[4] == pytest.approx(5.26)


def test_the_fr3_model_agrees_with_the_robot_on_the_tool_pose(scenario):
    driver = _driver(scenario)
    try:
        # tcp_frame -> franky's end effector, from the model's forward kinematics
        # and the robot's own O_T_EE at the same joints: the same frame.
        assert np.linalg.norm(driver.X_T_EE.translation()) < 1e-4
        assert driver.X_T_EE.rotation().ToAngleAxis().angle() < 1e-3
    finally:
        driver.close()


def test_the_base_placement_comes_from_the_scenarios_weld(scenario):
    """A base 10 cm / -20 cm off and turned 90 deg: poses in and out are in the world."""
    weld = "    child: fr3::panda_link0\n"
    text = FRANKY_SIM_SCENARIO.read_text().replace(weld, weld + (
        "    X_PC: { translation: [0.1, -0.2, 0.0], rotation: !Rpy { deg: [0, 0, 90] } }\n"))
    # The box turns with the base: the robot's safety envelope is in its base frame.
    text = (text.replace("min: [0.30, -0.35, 0.05]", "min: [-0.25, 0.10, 0.05]")
            .replace("max: [0.75, 0.35, 0.60]", "max: [0.45, 0.55, 0.60]"))
    placed = load_scenario_text(text)
    driver = _driver(dataclasses.replace(scenario, directives=placed.directives))
    try:
        driver.enable()
        before = driver.read()
        # The robot's own end-effector position in its base frame, turned and shifted.
        x, y, z = np.array(driver._robot.state.O_T_EE.translation)
        np.testing.assert_allclose(before.X_WT.translation(), [0.1 - y, -0.2 + x, z], atol=1e-3)
        assert np.linalg.norm(driver.X_T_EE.translation()) < 1e-4
        target = RigidTransform(before.X_WT.rotation(), before.X_WT.translation() + [0.02, 0, 0])
        driver.command_pose(target)              # world +x is the robot's -y here
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and np.linalg.norm(
                driver.read().X_WT.translation() - target.translation()) > 1e-3:
            time.sleep(0.05)
        moved = driver.read().X_WT.translation() - before.X_WT.translation()
        np.testing.assert_allclose(moved, [0.02, 0.0, 0.0], atol=1.5e-3)
    finally:
        driver.close()


def test_a_scripted_episode_moves_the_tool_and_the_gripper_and_records_it(scenario, tmp_path):
    out = tmp_path / "episode"
    episode = _episode(scenario, ["MV_UP", "GRASP", "RELEASE", "DONE"], out)
    result = episode.run()
    assert result.reason == "done" and result.steps == 4
    assert result.success is None       # nothing on a real rig checks the task
    rows = _rows(out)
    assert [r["token"] for r in rows] == ["MV_UP", "GRASP", "RELEASE", "DONE"]
    up = np.subtract(rows[0]["ee_pose_after"][:3], rows[0]["ee_pose"][:3])
    assert up[2] == pytest.approx(0.02, abs=0.003)           # a 2 cm unit: 2.0 +- 0.3 cm
    assert np.linalg.norm(up[:2]) < 0.003
    assert not rows[0]["timed_out"]
    assert rows[1]["gripper_width_after"] < 0.01              # closed (no object)
    assert rows[2]["gripper_width_after"] > 0.07              # open again
    meta = read_metadata(out)
    assert meta["status"] == "finished" and meta["station"] == "hardware"
    assert meta["drivers"]["franka"]["driver"] == "franky"
    assert meta["drivers"]["franka"]["franky-control"] == "2.0.0"
    assert meta["result"]["success"] is None and meta["steps_recorded"] == 4
    assert meta["video"] == "video.mp4" and (out / "video.mp4").stat().st_size > 0
    for view in ("agentview", "wrist"):
        assert sorted(p.name for p in (out / "frames" / view).iterdir()) == [
            "0000.png", "0001.png", "0002.png", "0003.png", "final.png"]


def test_the_driver_refuses_a_setpoint_jump_and_a_joint_limit_and_nothing_moves(scenario):
    arm = scenario.arms[0]
    # Any turn passes the jump check here, so the joint limit is what refuses.
    limits = dataclasses.replace(arm.driver.limits, max_setpoint_rotation_jump_deg=180.0)
    arm = dataclasses.replace(arm, driver=dataclasses.replace(arm.driver, limits=limits))
    driver = _driver(dataclasses.replace(scenario, arms=[arm]))
    try:
        driver.enable()
        before = driver.read()
        far = RigidTransform(before.X_WT.rotation(), before.X_WT.translation() + [0, 0, 0.10])
        with pytest.raises(SetpointRefused, match="10.0 cm from the measured tool position; the limit is 6.0 cm"):
            driver.command_pose(far)
        # The tool turned so far about its axis that joint 7 would sit 1 deg
        # inside the FR3's limit (3.0159 rad): within the 2 deg margin.
        q = before.q.copy()
        q[6] = 3.0159 - np.radians(1.0)
        plant = make_control_plant(scenario, arm)
        context = plant.CreateDefaultContext()
        plant.SetPositions(context, q)
        X_turned = plant.GetFrameByName(arm.tcp_frame).CalcPoseInWorld(context)
        with pytest.raises(SetpointRefused, match=r"panda_joint7 target 17\d.\d deg is outside \[-172.8, 172.8\]"):
            driver.command_pose(X_turned)
        after = driver.read()
        assert np.linalg.norm(after.X_WT.translation() - before.X_WT.translation()) < 1e-3
    finally:
        driver.close()


def test_enabling_again_after_a_fault_reconnects_and_the_arm_moves(scenario):
    """GUMI's next episode on the same connection: a fault stopped the
    driver's threads; enable() starts over on a fresh connection."""
    driver = _driver(scenario)
    try:
        driver.enable()
        X = driver.read().X_WT
        driver._fail(DriverFault(driver.device, "the robot state stopped advancing (injected)"))
        with pytest.raises(DriverFault, match="injected"):
            driver.read()
        driver.enable()
        goal = RigidTransform(X.rotation(), X.translation() + [0.0, 0.0, 0.02])
        driver.command_pose(goal)
        deadline = time.monotonic() + 10.0
        while np.linalg.norm(driver.read().X_WT.translation() - goal.translation()) > 2e-3:
            assert time.monotonic() < deadline, "the reconnected arm did not move"
            time.sleep(0.05)
    finally:
        driver.close()


def test_a_refused_setpoint_is_logged_on_its_step_and_the_arm_holds(sim, tmp_path):
    scenario = franky_sim_scenario(sim.host, tmp_path / "frames", move_time_budget=1.0)
    arm = scenario.arms[0]
    tight = dataclasses.replace(arm.driver.limits, max_setpoint_jump=0.01)
    scenario = dataclasses.replace(scenario, arms=[dataclasses.replace(
        arm, driver=dataclasses.replace(arm.driver, limits=tight))])
    out = tmp_path / "episode"
    result = _episode(scenario, ["MV_UP", "DONE"], out).run()
    assert result.reason == "done"
    first = _rows(out)[0]
    assert first["timed_out"] and first["status"] == "not_reached"   # the decision saw no motion
    assert "limit is 1.0 cm" in first["info"]["driver_refused"][0]
    moved = np.subtract(first["ee_pose_after"][:3], first["ee_pose"][:3])
    assert np.linalg.norm(moved) < 1e-3


def test_killing_the_robot_mid_episode_ends_it_clearly_with_every_step_kept(tmp_path):
    with franky_sim(tmp_path) as own:
        scenario = franky_sim_scenario(own.host, tmp_path / "frames")
        out = tmp_path / "episode"

        def kill_after_first(record):
            if record.step == 0:
                own.kill()
        episode = _episode(scenario, ["MV_UP", "MV_DOWN", "MV_UP", "MV_DOWN", "DONE"], out,
                           progress=kill_after_first)
        result = episode.run()
    assert result.reason == END_DRIVER_FAULT
    assert "connection" in result.detail or "NetworkException" in result.detail
    rows = _rows(out)
    assert rows[0]["token"] == "MV_UP" and not rows[0].get("info", {}).get("cut_short")
    assert rows[-1]["info"]["cut_short"].startswith("driver fault")   # the unit in flight
    meta = read_metadata(out)
    assert meta["status"] == END_DRIVER_FAULT and meta["steps_recorded"] == len(rows) >= 2
    assert meta["result"]["reason"] == END_DRIVER_FAULT


@pytest.mark.parametrize("signum, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_ctrl_c_or_sigterm_holds_the_arm_closes_the_folder_and_exits_128_plus_signal(
        scenario, tmp_path, monkeypatch, signum, status):
    path = tmp_path / "scenario.yaml"
    out = tmp_path / "episode"
    write_franky_sim_scenario(scenario, path)
    drivers = []
    original_hold = FrankaArm.hold
    monkeypatch.setattr(FrankaArm, "hold", lambda self: (drivers.append(self), original_hold(self)))

    def interrupt_after_first(record):
        if record.step == 0:
            threading.Timer(0.3, os.kill, (os.getpid(), signum)).start()
    monkeypatch.setattr(run_command, "progress_printer", lambda max_steps, arms=(): interrupt_after_first)
    code = cli.main(["run", "--scenario", str(path), "--policy", "scripted", "--tokens",
                     "MV_UP", "MV_DOWN", "MV_UP", "MV_DOWN", "DONE", "--yes", "--out", str(out)])
    assert code == status
    # The arm was told to hold, and its loop carried it out (the stop motion
    # finished) before the connection closed.
    assert drivers and drivers[0].holds
    meta = read_metadata(out)
    assert meta["status"] == "interrupted"
    rows = _rows(out)
    assert rows[0]["token"] == "MV_UP" and meta["steps_recorded"] == len(rows) >= 1


def test_dry_run_prints_the_state_writes_frames_and_moves_nothing(scenario, tmp_path, capsys):
    path = tmp_path / "scenario.yaml"
    write_franky_sim_scenario(scenario, path)
    before = _reading(scenario)
    code = cli.main(["run", "--scenario", str(path), "--dry-run", "--out", str(tmp_path / "dry")])
    after = _reading(scenario)
    assert code == 0
    printed = capsys.readouterr().out
    assert "port contract: ok" in printed and "franka: tool xyz [" in printed
    assert "nothing moved" in printed
    for view in ("agentview", "wrist"):
        assert (tmp_path / "dry" / f"{view}.png").stat().st_size > 0
    assert not (tmp_path / "dry" / "steps.jsonl").exists()
    assert np.linalg.norm(after.X_WT.translation() - before.X_WT.translation()) < 5e-4
    assert abs(after.gripper_width - before.gripper_width) < 5e-4


def test_run_refuses_a_simulated_scenario_and_a_privileged_policy(scenario, tmp_path, capsys):
    assert cli.main(["run", "--scenario", "franka_sim", "--dry-run"]) == 2
    assert "a simulated scenario" in capsys.readouterr().err
    path = tmp_path / "scenario.yaml"
    write_franky_sim_scenario(scenario, path)
    assert cli.main(["run", "--scenario", str(path), "--policy", "oracle", "--yes"]) == 2
    assert "a hardware station has none" in capsys.readouterr().err


def test_a_robot_that_does_not_answer_is_a_clear_error_and_nothing_is_recorded(
        scenario, tmp_path, capsys):
    path = tmp_path / "scenario.yaml"
    nobody = dataclasses.replace(scenario.arms[0].driver, host=free_loopback())
    write_franky_sim_scenario(dataclasses.replace(scenario, arms=[dataclasses.replace(
        scenario.arms[0], driver=nobody)]), path)
    out = tmp_path / "episode"
    assert cli.main(["run", "--scenario", str(path), "--tokens", "MV_UP", "--yes",
                     "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert f"error: franka (Franka at {nobody.host}): cannot connect" in err
    assert not (out / "steps.jsonl").exists()
