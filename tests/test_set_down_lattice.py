"""A set-down goal (peg_insertion: let go just above the hole's floor) on a
lattice of either step. On the fine-grained study's 2 cm arm the cell under
the set-down height pressed the peg up to 1.6 cm into the floor: the arm,
stopped short, reported not_reached, took the unit back and gave up with
the peg in its fingers (0/10 under the paper's protocol)."""


import numpy as np
import pytest

from showharness_drake.agent.policies.oracle import MAX_PRESS, OraclePolicy
from showharness_drake.data.episodes import read_episode
from showharness_drake.episode import run_episode
from showharness_drake.policy_registry import make_policy
from showharness_drake.scenario import load_scenario
from showharness_drake.tasks import get_task
from showharness_drake.tasks.trial import prepare_trial


@pytest.fixture(scope="module")
def franka():
    return load_scenario("franka_sim")


@pytest.mark.parametrize("condition", ["default", "step_2cm"])
def test_the_set_down_presses_a_few_millimetres_at_most_on_either_lattice(franka, condition):
    trial = prepare_trial(franka, get_task("peg_insertion"), condition, seed=3)
    spec = trial.scenario.arms[0].embodiment
    oracle = OraclePolicy.for_task(spec, trial.task)
    goal = trial.task.next_goal(dict(trial.placement), ())
    rng = np.random.default_rng(7)
    for _ in range(200):
        oracle._origin = spec.R_E.T @ np.array([0.4, 0.0, rng.uniform(0.40, 0.50)])
        hold = rng.uniform(0.040, 0.055)      # tool centre above the peg's bottom
        place = oracle._targets(goal, trial.placement, hold)[2]
        z = oracle._origin[2] + place[2] * spec.fine_step
        press = goal.spot(trial.placement)[2] + hold - z     # below touching the floor
        assert -spec.fine_step + MAX_PRESS - 1e-9 <= press <= MAX_PRESS + 1e-9


@pytest.mark.slow
def test_the_peg_goes_into_the_hole_on_the_2cm_lattice(franka, tmp_path):
    # fine_grained step_2cm trial 0 (seed 0 of the suite).
    trial = prepare_trial(franka, get_task("peg_insertion"), "step_2cm", seed=683175746)
    result = run_episode(trial, make_policy("oracle", trial), tmp_path / "ep")
    rows = read_episode(tmp_path / "ep").steps
    assert "RELEASE" in [r["token"] for r in rows]
    assert result.success
