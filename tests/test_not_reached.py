"""A unit's row says what the arm did (agent/execution.py): a motion unit the
tool did not follow within its budget is `not_reached`, with the measured
move, and the policy sees it next step; `ok` means the measured move matches
the applied one within the settle tolerance at each end. Checked on the pure
judgement and, over random unit sequences, on the simulated Piper and the
two-Piper rig."""

import copy

import numpy as np
import pytest
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RotationMatrix

from showharness_drake.tasks.trial import prepare_trial
from showharness_drake.actions import parse_action
from showharness_drake.agent.execution import judge_motion, pose_from_vector
from showharness_drake.agent.policies import ScriptedPolicy
from showharness_drake.agent.policies.independent import IndependentArms
from showharness_drake.data.episodes import read_episode
from showharness_drake.episode import run_episode
from showharness_drake.interpreter import ground
from showharness_drake.scenario import DecisionConfig, load_scenario
from showharness_drake.tasks import get_task

CFG = DecisionConfig()
X0 = RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0.5, 0.0, 0.2])


def _judged(scenario, token, step, moved=(0.0, 0.0, 0.0), turn_deg=0.0, turn_axis=(0, 0, 1),
            start_off=(0.0, 0.0, 0.0)):
    """Ground `token` from X0 and judge a tool that started `start_off` from
    X0 and then moved by `moved` and turned `turn_deg` about world `turn_axis`."""
    spec = scenario.arms[0].embodiment
    action = parse_action(token)
    setpoint, result = ground(spec, X0, action, step, np.array([0.0, 0.0, -1.0]))
    before = RigidTransform(X0.rotation(), X0.translation() + start_off)
    R = RotationMatrix(AngleAxis(np.radians(turn_deg), np.asarray(turn_axis, float)))
    after = RigidTransform(R @ before.rotation(), before.translation() + moved)
    return result, judge_motion(spec, action, result, before, after, setpoint, CFG, 1.5)


@pytest.fixture(scope="module")
def piper():
    scenario = copy.deepcopy(load_scenario("piper_sim"))
    for camera in scenario.cameras:      # the rows are under test, not the pictures
        camera.width = camera.height = 32
    return scenario


@pytest.fixture(scope="module")
def rig():
    scenario = copy.deepcopy(load_scenario("agilex_dual_sim"))
    for camera in scenario.cameras:
        camera.width = camera.height = 32
    return scenario


@pytest.mark.parametrize("token, step", [("MV_LEFT", 0.04), ("MV_DOWN", 0.02), ("MV_FWD", 0.08)])
def test_a_move_the_tool_followed_within_the_tolerance_is_ok(piper, token, step):
    grounded, _ = _judged(piper, token, step)
    applied = np.asarray(grounded.applied_translation)
    _, judged = _judged(piper, token, step, moved=applied + [0.0008, -0.0005, 0.0])
    assert judged.status == grounded.status and judged.status in ("ok", "clipped")
    assert np.allclose(judged.measured_translation, applied + [0.0008, -0.0005, 0.0])


@pytest.mark.parametrize("fraction", [0.0, 0.5, 0.9])
@pytest.mark.parametrize("token, step", [("MV_LEFT", 0.04), ("MV_UP", 0.02), ("MV_FWD", 0.08)])
def test_a_move_the_tool_did_not_make_is_not_reached_with_the_measured_move(
        piper, token, step, fraction):
    grounded, _ = _judged(piper, token, step)
    moved = fraction * np.asarray(grounded.applied_translation)
    _, judged = _judged(piper, token, step, moved=moved)
    assert judged.status == "not_reached" and judged.not_reached
    assert np.allclose(judged.measured_translation, moved)
    assert judged.applied_translation == grounded.applied_translation   # the command is kept
    assert judged.reason.startswith("not reached: the tool moved")
    assert "from its setpoint after 1.50 s" in judged.reason
    if grounded.clipped:   # the clip is not lost
        assert "clipped to the per-step limit" in judged.reason


def test_a_turn_the_tool_did_not_make_is_not_reached(piper):
    # ROTATE_CW about semantic z; the Piper's R_E mirrors x, so world z is the axis.
    grounded, ok = _judged(piper, "ROTATE_CW", 15.0, turn_deg=-15.0)
    assert ok.status == "ok" and ok.measured_rotation_deg == pytest.approx(-15.0)
    _, half = _judged(piper, "ROTATE_CW", 15.0, turn_deg=-7.0)
    assert half.status == "not_reached" and half.measured_rotation_deg == pytest.approx(-7.0)
    _, wrong_way = _judged(piper, "ROTATE_CW", 15.0, turn_deg=15.0)
    assert wrong_way.status == "not_reached" and wrong_way.measured_rotation_deg == pytest.approx(15.0)
    _, moved_too = _judged(piper, "ROTATE_CW", 15.0, turn_deg=-15.0, moved=(0.0, 0.01, 0.0))
    assert moved_too.status == "not_reached"


def test_a_unit_that_caught_up_with_an_earlier_one_is_not_ok(piper):
    # The tool started 4 cm short of the setpoint (an earlier unit not
    # reached) and ended at this unit's setpoint: it moved 6 cm for 2.
    _, judged = _judged(piper, "MV_UP", 0.02, start_off=(0.0, -0.04, 0.0), moved=(0.0, 0.04, 0.02))
    assert judged.status == "not_reached" and "started about 40.0 mm off the previous" in judged.reason


@pytest.mark.parametrize("token", ["GRASP", "RELEASE", "STILL", "DONE"])
def test_units_that_do_not_move_the_tool_pass_unchanged(piper, token):
    grounded, judged = _judged(piper, token, 0.02, moved=(0.0, 0.03, 0.0))
    assert judged == grounded


def test_a_blocked_unit_stays_blocked(piper):
    spec = piper.arms[0].embodiment
    action = parse_action("MV_LEFT")
    X_edge = RigidTransform(X0.rotation(), [0.5, spec.workspace_bounds()[1][1], 0.2])
    setpoint, result = ground(spec, X_edge, action, 0.02, np.array([0.0, 0.0, -1.0]))
    assert result.status == "blocked"
    moved = RigidTransform(X_edge.rotation(), X_edge.translation() + [0.0, -0.03, 0.0])
    assert judge_motion(spec, action, result, X_edge, moved, setpoint, CFG, 1.5) == result


class _Watching(ScriptedPolicy):
    """A scripted policy that keeps the history it was shown at each decision."""

    def __init__(self, tokens):
        super().__init__(tokens)
        self.seen = []

    def decide(self, observation):
        self.seen.append(observation.history)
        return super().decide(observation)


def test_units_cut_short_by_their_budget_are_not_reached_and_the_policy_sees_it(piper, tmp_path):
    # A 0.1 s budget: shorter than the Piper's 0.15 s joint ramp.
    scenario = copy.deepcopy(piper)
    scenario.decision.move_time_budget = 0.1
    tokens = ["MV_FWD@coarse", "MV_LEFT", "ROTATE_CW", "GRASP"]
    policy = _Watching(tokens)
    run_episode(prepare_trial(scenario, get_task("block_to_plate")), policy, tmp_path / "ep")
    rows = read_episode(tmp_path / "ep").steps
    assert [r["status"] for r in rows[:4]] == ["not_reached"] * 3 + ["gripper"]
    for row in rows[:3]:
        assert row["timed_out"]
        measured = np.subtract(row["ee_pose_after"][:3], row["ee_pose"][:3])
        assert np.allclose(row["result"]["measured_translation"], measured, atol=1e-9)
        assert row["reason"].startswith("not reached: ")
    # The next decision's history carries the status.
    assert policy.seen[1][-1].result.status == "not_reached"
    assert [e.result.status for e in policy.seen[3]] == ["not_reached"] * 3


@pytest.mark.parametrize("blocked", ["MV_FWD+MV_LEFT", "MV_BACK+MV_UP"])
def test_a_blocked_unit_after_a_not_reached_one_costs_no_settle_wait(piper, tmp_path, blocked):
    # A 2 s joint ramp against a 0.4 s budget: the arm is still on its way to
    # the first unit's setpoint when the blocked unit (a composite, off on the
    # Piper) comes, and the blocked unit left that setpoint where it was.
    scenario = copy.deepcopy(piper)
    scenario.arms[0].controller.move_time = 2.0
    scenario.decision.move_time_budget = 0.4
    tokens = ["MV_UP", blocked, blocked, "MV_LEFT"]
    run_episode(prepare_trial(scenario, get_task("block_to_plate")), ScriptedPolicy(tokens),
                tmp_path / "ep")
    rows = read_episode(tmp_path / "ep").steps
    assert [r["status"] for r in rows[:4]] == ["not_reached", "blocked", "blocked", "not_reached"]
    for row in rows[1:3]:
        # It moved nothing: closed as soon as the interpreter took it.
        assert not row["timed_out"] and row["settle_time"] <= 2 * scenario.decision.check_period
    assert rows[0]["timed_out"] and rows[3]["timed_out"]


def _random_tokens(rng, n):
    units = ["MV_FWD", "MV_BACK", "MV_LEFT", "MV_RIGHT", "MV_UP", "MV_DOWN", "ROTATE_CW",
             "ROTATE_CCW", "ROTATE_CW:x", "ROTATE_CCW:x", "ROTATE_CW:y", "ROTATE_CCW:y"]
    tokens = []
    for _ in range(n):
        unit = units[rng.integers(len(units))]
        tokens.append(f"{unit}@{('fine', 'coarse')[rng.integers(2)]}" if unit.startswith("MV_")
                      else unit)
    return tokens


def _assert_rows_say_what_happened(rows, cfg):
    """No ok row whose measured move differs from its command by more than
    the settle tolerance at each end (so none that stopped short)."""
    statuses = []
    for row in rows:
        statuses.append(row["status"])
        if row["status"] not in ("ok", "clipped", "not_reached"):
            continue
        what = (row["arm"], row["step"], row["token"], row["status"], row["reason"])
        before, after = pose_from_vector(row["ee_pose"]), pose_from_vector(row["ee_pose_after"])
        target = pose_from_vector(row["ee_target"])
        moved = after.translation() - before.translation()
        turned = np.degrees((after.rotation() @ before.rotation().inverse()).ToAngleAxis().angle())
        result = row["result"]
        if row["status"] != "not_reached":
            assert np.linalg.norm(moved - result["applied_translation"]) \
                <= 2 * cfg.position_tolerance, what
            assert abs(turned - abs(result["applied_rotation_deg"])) \
                <= 2 * cfg.rotation_tolerance_deg, what
            assert np.linalg.norm(after.translation() - target.translation()) \
                <= cfg.position_tolerance, what
            off = np.degrees((target.rotation().inverse() @ after.rotation()).ToAngleAxis().angle())
            assert off <= cfg.rotation_tolerance_deg, what
        assert np.allclose(result["measured_translation"], moved, atol=1e-6), what
        assert abs(abs(result["measured_rotation_deg"]) - turned) <= 1e-3 or \
            row["kind"] == "rotate", what
    return statuses


@pytest.mark.slow
@pytest.mark.parametrize("seed, budget", [(1, None), (2, None), (3, 0.2)])
def test_random_units_on_the_piper_no_ok_row_misstates_the_move(piper, tmp_path, seed, budget):
    scenario = copy.deepcopy(piper)
    if budget is not None:   # units that cannot finish in time are among them
        scenario.decision.move_time_budget = budget
    tokens = _random_tokens(np.random.default_rng(seed), 12)
    run_episode(prepare_trial(scenario, get_task("block_to_plate")), ScriptedPolicy(tokens), tmp_path / "ep")
    statuses = _assert_rows_say_what_happened(read_episode(tmp_path / "ep").steps, scenario.decision)
    assert "ok" in statuses
    if budget is not None:
        assert "not_reached" in statuses


@pytest.mark.slow
@pytest.mark.parametrize("seed", [4, 6])
def test_random_units_on_the_rig_no_ok_row_misstates_the_move(rig, tmp_path, seed):
    rng = np.random.default_rng(seed)
    policy = IndependentArms({arm: ScriptedPolicy(_random_tokens(rng, 10)) for arm in ("left", "right")})
    run_episode(prepare_trial(rig, get_task("tidy_the_table")), policy, tmp_path / "ep")
    statuses = _assert_rows_say_what_happened(read_episode(tmp_path / "ep").steps, rig.decision)
    assert "ok" in statuses


@pytest.mark.slow
def test_the_issue_episode_blocks_the_wrist_roll_then_turns_the_banana_round_and_places_it(piper, tmp_path):
    # banana_to_plate seed 77127 (the oracle): carrying left turns piper_joint6
    # toward its 120 deg limit. Once the reach check and the arm's IK differed,
    # MV_LEFT / MV_DOWN / MV_UP were logged ok from there while the joints never
    # moved, and the banana was released from 6 cm.
    # Blocked there, with no way round at that grasp yaw, the oracle turns the
    # banana round in the hand (180 deg, its grasp symmetry) and places it.
    from showharness_drake.policy_registry import make_policy
    task, seed = get_task("banana_to_plate"), 77127
    trial = prepare_trial(piper, task, seed=seed)
    result = run_episode(trial, make_policy("oracle", trial), tmp_path / "ep")
    rows = read_episode(tmp_path / "ep").steps
    _assert_rows_say_what_happened(rows, piper.decision)
    blocked = [r for r in rows if r["status"] == "blocked"]
    assert blocked and all("piper_joint6 would need" in r["reason"] for r in blocked)
    assert not any(r["timed_out"] and r["status"] == "ok" for r in rows)
    after = [r["token"] for r in rows[rows.index(blocked[-1]):]]
    assert "RELEASE" in after, after
    turns = [t for t in after[:after.index("RELEASE")] if t.startswith("ROTATE")]
    assert len(set(turns)) == 1 and len(turns) * 15 == 180, after
    assert after.count("RELEASE") == 1 and result.success, result.reason
