"""The AgileX Piper in the station (diagrams/piper_sim.yaml): units to their
targets through IK and the joints' position servos, reach-checked units, the
oracle playing it unchanged, and no joint ever past its limit."""


import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from showharness_drake.agent.policies import ScriptedPolicy
from showharness_drake.data.episodes import read_episode
from showharness_drake.episode import run_episode
from showharness_drake.policy_registry import make_policy
from showharness_drake.scenario import load_scenario
from showharness_drake.station.arm_models import make_control_plant
from showharness_drake.tasks import get_task
from showharness_drake.tasks.trial import prepare_trial


@pytest.fixture(scope="module")
def piper():
    return load_scenario("piper_sim")


def rows_of(folder):
    return read_episode(folder).steps


def test_each_unit_moves_its_step_along_its_axis(piper, tmp_path):
    tokens = ["MV_FWD", "MV_BACK", "MV_LEFT", "MV_RIGHT", "MV_DOWN", "MV_UP", "ROTATE_CCW", "ROTATE_CW"]
    run_episode(prepare_trial(piper, get_task("block_to_plate")), ScriptedPolicy(tokens),
                tmp_path / "units")
    rows = rows_of(tmp_path / "units")
    R_E = piper.embodiment.R_E
    semantic = {"MV_FWD": (1, 0, 0), "MV_BACK": (-1, 0, 0), "MV_LEFT": (0, 1, 0),
                "MV_RIGHT": (0, -1, 0), "MV_UP": (0, 0, 1), "MV_DOWN": (0, 0, -1)}
    for row in rows[:6]:
        axis = R_E @ np.array(semantic[row["token"]], float)
        moved = np.subtract(row["ee_pose_after"][:3], row["ee_pose"][:3])
        along = moved @ axis
        assert along == pytest.approx(0.02, abs=0.002), row["token"]
        assert np.linalg.norm(moved - along * axis) <= 0.003, row["token"]
        assert row["status"] == "ok" and row["settle_time"] <= 0.6, row["token"]
    for row in rows[6:8]:
        yaw = (np.degrees(row["ee_pose_after"][5] - row["ee_pose"][5]) + 180.0) % 360.0 - 180.0
        assert abs(yaw) == pytest.approx(15.0, abs=1.5) and row["settle_time"] <= 0.6


def test_a_unit_the_arm_cannot_reach_is_blocked_with_the_reason(piper, tmp_path):
    # Tilting the tool toward the base: the six joints run out of range after
    # two 15 degree units, well inside the 45 degree tilt the interpreter allows.
    result = run_episode(prepare_trial(piper, get_task("block_to_plate")),
                         ScriptedPolicy(["ROTATE_CW:y"] * 3), tmp_path / "tilt")
    rows = rows_of(tmp_path / "tilt")
    assert [r["status"] for r in rows[:3]] == ["ok", "ok", "blocked"]
    assert rows[2]["reason"].startswith("the arm cannot reach it: joint limit: piper_joint")
    # Blocked means the setpoint stayed: the hand did not turn.
    assert rows[2]["result"]["applied_rotation_deg"] == 0.0
    assert abs(np.degrees(rows[2]["ee_pose_after"][4] - rows[2]["ee_pose"][4])) < 1.0
    assert result.steps == 4


def test_the_oracle_plays_the_piper_unchanged(piper, tmp_path):
    task = get_task("block_to_plate")
    trial = prepare_trial(piper, task, seed=2)
    result = run_episode(trial, make_policy("oracle", trial), tmp_path / "oracle")
    # The shortest sequence, then the oracle's DONE (the paper's protocol ends there).
    assert result.success and result.steps == result.shortest_steps + 1


UNITS = ["MV_FWD", "MV_BACK", "MV_LEFT", "MV_RIGHT", "MV_UP", "MV_DOWN", "ROTATE_CW", "ROTATE_CCW",
         "ROTATE_CW:x", "ROTATE_CCW:x", "ROTATE_CW:y", "ROTATE_CCW:y", "GRASP", "RELEASE"]


def test_a_ball_is_judged_once_it_has_stopped_rolling_on_the_plate(piper, tmp_path):
    # cross_embodiment's Piper tennis_ball_to_plate trial 1: the ball still
    # rolls at 3.4 cm/s on the plate a second after DONE, and rests on it at 3 s.
    task = get_task("tennis_ball_to_plate")
    assert task.settle_time(piper.decision.done_settle_time) == 3.0
    assert get_task("block_to_plate").settle_time(piper.decision.done_settle_time) == 1.0
    seed = 237112061
    trial = prepare_trial(piper, task, seed=seed)
    result = run_episode(trial, make_policy("oracle", trial), tmp_path / "ball")
    assert result.success, result.detail
    assert result.final_state["bodies"]["tennis_ball::tennis_ball"]["speed"] <= 0.03


@settings(max_examples=4, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.sampled_from(UNITS), min_size=8, max_size=8),
       st.lists(st.sampled_from(["fine", "coarse"]), min_size=8, max_size=8))
def test_no_joint_ever_passes_its_limit(piper, tmp_path_factory, units, sizes):
    out = tmp_path_factory.mktemp("random") / "ep"
    tokens = [f"{u}@{s}" if u.startswith("MV_") else u for u, s in zip(units, sizes)]
    run_episode(prepare_trial(piper, get_task("block_to_plate")), ScriptedPolicy(tokens), out)
    plant = make_control_plant(piper, piper.arms[0])
    lo, hi = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    for row in rows_of(out):
        q = np.array(row["joint_positions"])
        assert np.all(q >= lo - 1e-3) and np.all(q <= hi + 1e-3), (row["step"], row["token"], q)


def test_units_through_the_wrist_singularity_settle_without_spinning_the_wrist(piper, tmp_path):
    # Low over the table near the base the tool-down wrist passes j5 = 0, where
    # j4 and j6 line up (a differential-IK integrator got stuck spinning them).
    tokens = ["MV_DOWN@coarse"] * 3 + ["MV_FWD"] * 2 + ["MV_BACK"] * 3
    run_episode(prepare_trial(piper, get_task("block_to_plate")), ScriptedPolicy(tokens),
                tmp_path / "wrist")
    rows = rows_of(tmp_path / "wrist")[:len(tokens)]
    j5 = [np.degrees(r["joint_positions"][4]) for r in rows]
    assert min(j5) < 0.0 < max(j5)                 # it did cross the singularity
    assert all(r["status"] == "ok" and not r["timed_out"] for r in rows)
    for r in rows:
        assert abs(np.degrees(r["joint_positions"][3])) < 10 and abs(np.degrees(r["joint_positions"][5])) < 30
