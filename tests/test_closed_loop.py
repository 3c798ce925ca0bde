"""Closed-loop episodes through the whole diagram: DecisionSystem -> interpreter
-> controllers -> MultibodyPlant -> cameras -> DecisionSystem."""

import dataclasses

import cv2
import numpy as np
import pytest

from showharness_drake.agent.policies import OraclePolicy, ScriptedPolicy
from showharness_drake.data.episodes import read_episode, read_metadata
from showharness_drake.episode import run_episode
from showharness_drake.scenario import DiffIkJointPd
from showharness_drake.tasks import get_task
from showharness_drake.tasks.trial import prepare_trial


def rows_of(folder):
    return read_episode(folder).steps


def test_oracle_puts_the_block_on_the_plate_and_leaves_a_complete_folder(scenario, tmp_path):
    task = get_task("block_to_plate")
    out = tmp_path / "episode"
    result = run_episode(prepare_trial(scenario, task, seed=3),
                         OraclePolicy(scenario.embodiment, task.goal), out)
    assert result.success and result.reason == "success"
    assert result.steps <= 1.2 * result.shortest_steps

    rows = rows_of(out)
    assert len(rows) == result.steps
    assert [r["step"] for r in rows] == list(range(len(rows)))
    tokens = [r["token"] for r in rows]
    assert "GRASP" in tokens and tokens.index("GRASP") < tokens.index("RELEASE")
    for r in rows:
        for view in ("agentview", "wrist"):
            frame = cv2.imread(str(out / r["frames"][view]))
            assert frame is not None and frame.shape == (256, 256, 3)
        assert {"ee_pose", "gripper_width", "blocked", "clipped", "settle_time",
                "decision_wall_time", "step_size"} <= set(r)
    # The frame of a step is taken before its unit: the first frame shows the
    # start pose, the grasp step's frame shows open fingers.
    grasp = rows[tokens.index("GRASP")]
    assert grasp["gripper_width"] > 0.07 and grasp["gripper_width_after"] < 0.045

    meta = read_metadata(out)
    assert meta["status"] == "finished" and meta["result"]["success"] is True
    assert meta["seed"] == 3 and meta["task"] == "block_to_plate" and "drake" in meta["versions"]
    assert meta["result"]["renderer"] in ("vtk", "gl")  # the choice: tests/test_station.py
    video = cv2.VideoCapture(str(out / "video.mp4"))
    assert video.isOpened() and int(video.get(cv2.CAP_PROP_FRAME_COUNT)) == len(rows) + 1
    ok, frame = video.read()
    assert ok and frame.shape[:2] == (256, 512)


def test_scripted_units_move_two_centimetres_and_floor_blocks(scenario, tmp_path):
    task = get_task("block_to_plate")
    tokens = ["MV_FWD", "MV_LEFT+MV_UP@coarse", "ROTATE_CW"] + ["MV_DOWN@0.06"] * 9
    scenario.embodiment.composite_moves = True
    out = tmp_path / "scripted"
    result = run_episode(prepare_trial(scenario, task), ScriptedPolicy(tokens), out)
    assert not result.success and result.reason == "done"
    rows = rows_of(out)
    fwd = np.subtract(rows[0]["ee_pose_after"][:3], rows[0]["ee_pose"][:3])
    assert fwd[0] == pytest.approx(0.02, abs=0.002) and np.abs(fwd[1:]).max() < 0.003
    diag = np.subtract(rows[1]["ee_pose_after"][:3], rows[1]["ee_pose"][:3])
    np.testing.assert_allclose(diag, [0.0, -0.04, 0.04], atol=0.003)
    assert rows[2]["result"]["applied_rotation_deg"] == pytest.approx(-15.0)
    downs = rows[3:-1]
    assert any(r["blocked"] and "table floor" in r["reason"] for r in downs)
    assert min(r["ee_pose_after"][2] for r in downs) >= scenario.embodiment.table_floor - 0.003
    assert all(r["settle_time"] <= 0.6 for r in rows[:2])


def test_diff_ik_controller_path_tracks_units_too(scenario, tmp_path):
    # The Panda's joint gains for this controller, as the scenario's comment gives them.
    scenario.arms[0].controller = DiffIkJointPd(
        time_step=0.005, joint_kp=[600, 600, 600, 600, 250, 150, 50], joint_kd=[50, 50, 50, 50, 15, 12, 5])
    result = run_episode(prepare_trial(scenario, get_task("block_to_plate")),
                         ScriptedPolicy(["MV_BACK", "MV_RIGHT"]), tmp_path / "ik")
    rows = rows_of(tmp_path / "ik")
    d0 = np.subtract(rows[0]["ee_pose_after"][:3], rows[0]["ee_pose"][:3])
    d1 = np.subtract(rows[1]["ee_pose_after"][:3], rows[1]["ee_pose"][:3])
    np.testing.assert_allclose(d0, [-0.02, 0, 0], atol=0.003)
    np.testing.assert_allclose(d1, [0, 0.02, 0], atol=0.003)
    assert result.steps == 3


class _Interrupting(ScriptedPolicy):
    def decide(self, observation):
        if observation.step == 3:
            raise KeyboardInterrupt
        return super().decide(observation)


class _Broken(ScriptedPolicy):
    def decide(self, observation):
        if observation.step == 2:
            raise RuntimeError("model server went away")
        return super().decide(observation)


def test_interrupted_episode_keeps_every_executed_step(scenario, tmp_path):
    out = tmp_path / "interrupted"
    with pytest.raises(KeyboardInterrupt):
        run_episode(prepare_trial(scenario, get_task("block_to_plate")), _Interrupting(["MV_UP"] * 5),
                    out)
    assert len(rows_of(out)) == 3
    meta = read_metadata(out)
    assert meta["status"] == "interrupted" and meta["steps_recorded"] == 3
    assert cv2.VideoCapture(str(out / "video.mp4")).read()[0]


def test_policy_error_ends_the_episode_with_a_reason(scenario, tmp_path):
    result = run_episode(prepare_trial(scenario, get_task("block_to_plate")), _Broken(["MV_UP"] * 5),
                         tmp_path / "broken")
    assert result.reason == "policy_error" and "model server went away" in result.detail
    assert len(rows_of(tmp_path / "broken")) == 2


@pytest.mark.parametrize("name", ["block_stacking", "carrot_grasp_90"])
def test_oracle_plays_capability_tasks_with_their_step_and_rotations(scenario, tmp_path, name):
    from showharness_drake.policy_registry import make_policy
    task = get_task(name)
    trial = prepare_trial(scenario, task, seed=3)
    result = run_episode(trial, make_policy("oracle", trial), tmp_path / name)
    assert result.success, result
    rows = rows_of(tmp_path / name)
    moves = {r["step_size"] for r in rows if r["kind"] == "move"}
    if name == "block_stacking":
        assert moves <= {0.01, 0.02}  # never the default 4 cm coarse step
    else:
        assert sum(r["kind"] == "rotate" for r in rows) >= 5


def test_a_task_cap_past_the_scenarios_keeps_the_simulation_going(scenario, tmp_path):
    # The scenario's cap would give under 7 s of simulation; the task allows 40
    # units, and 30 moves of about 0.3 s each, then DONE, need more.
    scenario.decision.max_steps = 2
    task = dataclasses.replace(get_task("block_to_plate"), max_steps=40)
    tokens = ["MV_UP", "MV_DOWN"] * 15 + ["DONE"]
    result = run_episode(prepare_trial(scenario, task), ScriptedPolicy(tokens), tmp_path / "long")
    assert result.reason == "done" and result.steps == 31, result
    assert result.sim_time > scenario.decision.horizon(2, scenario.decision.done_settle_time)


def test_the_decision_system_ends_the_simulation_itself(scenario):
    from pydrake.systems.analysis import Simulator, SimulatorStatus
    from showharness_drake.episode import build_harness
    task = get_task("block_to_plate")
    harness = build_harness(scenario, task, ScriptedPolicy(["MV_UP", "DONE"]))
    root = harness.diagram.CreateDefaultContext()
    harness.station.set_arm_home(root, "franka")
    simulator = Simulator(harness.diagram, root)
    status = simulator.AdvanceTo(100.0)
    assert status.reason() == SimulatorStatus.ReturnReason.kReachedTerminationCondition
    context = harness.decision.GetMyContextFromRoot(simulator.get_context())
    outcome = harness.decision.outcome(context)
    assert outcome.reason == "done" and simulator.get_context().get_time() == outcome.time


def test_same_seed_same_placement_and_same_oracle_units(scenario, tmp_path):
    task = get_task("tennis_ball_to_plate")
    runs = []
    for name in ("a", "b"):
        run_episode(prepare_trial(scenario, task, seed=11), OraclePolicy(scenario.embodiment, task.goal),
                    tmp_path / name)
        meta = read_metadata(tmp_path / name)
        runs.append((meta["placement"], [r["token"] for r in rows_of(tmp_path / name)]))
    assert runs[0] == runs[1]


def test_the_peg_held_a_little_off_its_prediction_is_not_placed_in_fewer_units_than_the_shortest(
        scenario):
    # The seed where the measured hold put the place a cell lower than the
    # count predicted (56 units against a "shortest" of 57).
    from showharness_drake.policy_registry import make_policy
    task = get_task("peg_insertion")
    trial = prepare_trial(scenario, task, seed=833699576)
    result = run_episode(trial, make_policy("oracle", trial), None)
    # The shortest sequence, then the oracle's DONE (the paper's protocol ends there).
    assert result.success and result.steps == result.shortest_steps + 1
