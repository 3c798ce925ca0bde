"""The interpreter's reach check knows the driver's jump limits
(limits.max_setpoint_jump, limits.max_setpoint_rotation_jump_deg): a unit
whose setpoint the Piper driver would refuse is blocked before it is sent,
with the reason naming the limit, instead of being refused by the driver
and logged `not_reached` while the arm stands still. On the CAN double,
through the unchanged hardware harness (`showharness run`)."""

import re

import numpy as np
import pytest

from pydrake.math import RigidTransform, RotationMatrix

from showharness_drake import cli
from showharness_drake.data.episodes import read_episode
from showharness_drake.paths import resolve_scenario
from showharness_drake.scenario import load_scenario
from showharness_drake.station.hardware.drivers import SetpointRefused
from showharness_drake.station.hardware.safety import check_setpoint
from showharness_drake.station.safety_projection import JUMP_SLACK, JUMP_SLACK_DEG, arm_unit_motion
from test_hardware_piper import TCP_OFFSET, _on_doubles


def _admitted_and_driven(arm, motion, X_new, q):
    """(the interpreter's check admits X_new, the driver's own check accepts it)."""
    admitted = motion.reach_check()(X_new, q) == ""
    try:
        check_setpoint("piper", motion.ik.tool_pose(q), X_new, arm.driver.limits)
        return admitted, True
    except SetpointRefused:
        return admitted, False


@pytest.mark.parametrize("direction", [(1, 0, 0), (0, 1, 0), (0.6, -0.8, 0)])
def test_what_the_check_admits_the_driver_accepts_and_it_blocks_only_past_the_limit(direction):
    scenario = load_scenario(resolve_scenario("piper_hardware"))
    arm = scenario.arms[0]
    motion = arm_unit_motion(scenario, arm)
    limit = arm.driver.limits.max_setpoint_jump
    # The setpoint measured from the tool where the arm is (not from the
    # interpreter's last setpoint): an arm that fell behind is checked too.
    q = np.array(arm.home)
    X = motion.ik.tool_pose(q)
    for jump in (0.02, limit - JUMP_SLACK - 1e-4, limit - JUMP_SLACK / 2, limit + 0.01):
        X_new = RigidTransform(X.rotation(), X.translation() + jump * np.asarray(direction))
        admitted, accepted = _admitted_and_driven(arm, motion, X_new, q)
        assert admitted == (jump <= limit - JUMP_SLACK), jump
        assert accepted or not admitted, jump
        if not admitted:
            assert "limits.max_setpoint_jump" in motion.reach_check()(X_new, q)
    turn_limit = arm.driver.limits.max_setpoint_rotation_jump_deg
    for turn in (15.0, turn_limit - JUMP_SLACK_DEG - 0.1, turn_limit + 1.0):
        R = RotationMatrix.MakeZRotation(np.radians(turn)) @ X.rotation()
        admitted, accepted = _admitted_and_driven(arm, motion, RigidTransform(R, X.translation()), q)
        assert admitted == (turn <= turn_limit - JUMP_SLACK_DEG) and (accepted or not admitted), turn


def test_an_arm_without_a_driver_has_no_jump_limit():
    scenario = load_scenario(resolve_scenario("piper_sim"))
    arm = scenario.arms[0]
    motion = arm_unit_motion(scenario, arm)
    X = motion.ik.tool_pose(arm.home)
    far = RigidTransform(X.rotation(), X.translation() + [0.07, 0.0, 0.0])
    assert motion.reach_check()(far, np.array(arm.home)) == ""


@pytest.mark.slow       # a real-time episode on the CAN double
@pytest.mark.parametrize("limit, value, small, large, words", [
    # 2 cm units past a 1.5 cm limit; a 1 cm unit within it.
    ("max_setpoint_jump", "0.015", "MV_UP@0.01", "MV_UP", r"limits\.max_setpoint_jump"),
    # The Piper's 15 deg turns past a 10 deg limit; a move turns nothing.
    ("max_setpoint_rotation_jump_deg", "10.0", "MV_UP", "ROTATE_CW",
     r"limits\.max_setpoint_rotation_jump_deg"),
])
def test_a_unit_past_the_drivers_jump_limit_is_blocked_before_it_is_sent(
        tmp_path, limit, value, small, large, words):
    path, scenario, doubles = _on_doubles("piper_hardware", tmp_path)
    default = {"max_setpoint_jump": "0.06", "max_setpoint_rotation_jump_deg": "30.0"}[limit]
    text = path.read_text()
    assert f"{limit}: {default}\n" in text
    path.write_text(text.replace(f"{limit}: {default}\n", f"{limit}: {value}\n"))
    double = doubles["piper"]
    try:
        before = double.tool_pose(TCP_OFFSET)[:3, 3]
        out = tmp_path / "episode"
        assert cli.main(["run", "--scenario", str(path), "--policy", "scripted", "--tokens",
                         small, large, small, "DONE", "--yes", "--out", str(out)]) == 0
        rows = read_episode(out).steps
        assert [r["status"] for r in rows[:3]] == ["ok", "blocked", "ok"], [r["reason"] for r in rows]
        assert re.search(words, rows[1]["reason"]), rows[1]["reason"]
        blocked = rows[1]["result"]
        assert blocked["applied_translation"] == [0.0, 0.0, 0.0] and blocked["applied_rotation_deg"] == 0
        # Only the two small units moved the arm: by the double's kinematics.
        up = 0.02 if small == "MV_UP@0.01" else 0.04
        moved = double.tool_pose(TCP_OFFSET)[:3, 3] - before
        assert np.allclose(moved, [0.0, 0.0, up], atol=0.003), moved
    finally:
        double.close()
