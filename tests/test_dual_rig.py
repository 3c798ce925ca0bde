"""The two-arm AgileX rig (diagrams/agilex_dual_sim.yaml): one unit per arm
per decision, the joint oracle on the two-arm tasks, arm-arm collisions
counted from contact results."""


import pytest

from showharness_drake.agent.policies import ScriptedPolicy
from showharness_drake.agent.policies.independent import IndependentArms
from showharness_drake.data.episodes import read_episode, read_metadata
from showharness_drake.episode import run_episode
from showharness_drake.policy_registry import UnknownPolicyError, make_policy
from showharness_drake.scenario import load_scenario
from showharness_drake.tasks import get_task
from showharness_drake.tasks.trial import prepare_trial


@pytest.fixture(scope="module")
def rig():
    return load_scenario("agilex_dual_sim")


def rows_of(folder):
    return read_episode(folder).steps


def test_the_joint_oracle_tidies_the_table_with_both_arms_at_once(rig, tmp_path):
    task = get_task("tidy_the_table")
    out = tmp_path / "tidy"
    trial = prepare_trial(rig, task)
    result = run_episode(trial, make_policy("oracle", trial), out)
    assert result.success and result.collisions == 0
    rows = rows_of(out)
    # One row per arm per step, both arms acting in the same steps.
    assert len(rows) == 2 * result.steps
    by_step = {}
    for row in rows:
        by_step.setdefault(row["step"], {})[row["arm"]] = row["token"]
    assert all(set(units) == {"left", "right"} for units in by_step.values())
    both_moving = [s for s, u in by_step.items() if u["left"].startswith("MV") and u["right"].startswith("MV")]
    assert len(both_moving) >= 10
    assert {r["arm"] for r in rows if r["token"] == "GRASP"} == {"left", "right"}
    # Each decision's frames were saved once, for the three cameras.
    assert sorted(p.name for p in (out / "frames").iterdir()) == ["agentview", "left_wrist", "right_wrist"]
    meta = read_metadata(out)
    assert set(meta["arms"]) == {"left", "right"} and meta["result"]["collisions"] == 0


def test_arms_driven_into_each_other_count_collisions(rig, tmp_path):
    # Both hands sideways toward the middle (semantic left is +y for both):
    # they meet between the arms.
    task = get_task("tidy_the_table")
    policy = IndependentArms({"left": ScriptedPolicy(["MV_DOWN@coarse"] + ["MV_RIGHT@coarse"] * 6),
                              "right": ScriptedPolicy(["MV_DOWN@coarse"] + ["MV_LEFT@coarse"] * 6)})
    out = tmp_path / "crash"
    result = run_episode(prepare_trial(rig, task), policy, out)
    assert result.collisions >= 1
    rows = rows_of(out)
    # Each step's count is the rig's, in both arms' rows of that step.
    per_step = {r["step"]: r["collisions"] for r in rows}
    assert all(r["collisions"] == per_step[r["step"]] for r in rows)
    assert sum(per_step.values()) == result.collisions
    assert all(r["collisions"] == 0 for r in rows if r["step"] == 0)


def test_two_arm_tasks_need_the_two_arm_rig(tmp_path):
    franka = load_scenario("franka_sim")
    task = get_task("pass_the_banana")
    with pytest.raises(UnknownPolicyError, match="rig with arms"):
        make_policy("oracle", prepare_trial(franka, task))
    with pytest.raises(ValueError, match="written for arms"):
        run_episode(prepare_trial(franka, task), ScriptedPolicy(["DONE"]))


def test_the_fine_step_oracle_is_refused_on_the_rig(rig):
    from showharness_drake.policy_registry import OracleOptions
    with pytest.raises(UnknownPolicyError, match="oracle:fine is for one arm"):
        make_policy("oracle", prepare_trial(rig, get_task("tidy_the_table")), OracleOptions(fine_only=True))


def test_a_one_arm_policy_cannot_drive_two_arms(rig):
    with pytest.raises(ValueError, match="give it a joint policy"):
        run_episode(prepare_trial(rig, get_task("tidy_the_table")), ScriptedPolicy(["DONE"]))
