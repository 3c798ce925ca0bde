"""One trial preparation (tasks/trial.py): the policy is made from the very
Trial the episode plays, so a condition's variation never reaches one and
not the other."""

import numpy as np
import pytest

from showharness_drake.agent.policies import ScriptedPolicy
from showharness_drake.agent.vlm_settings import VlmSettings
from showharness_drake.data.episodes import read_metadata
from showharness_drake.episode import EpisodeSession
from showharness_drake.policy_registry import make_policy
from showharness_drake.tasks import get_task
from showharness_drake.tasks.trial import prepare_trial
from showharness_drake.tasks.variations import CONDITIONS, INTERFACE_CONDITIONS, trial_scenario


def policy_view(scenario):
    """Every field of a scenario a policy factory reads (policy_registry.py)."""
    return (repr([(a.name, a.embodiment, list(a.views)) for a in scenario.arms]),
            scenario.reference_view, [c.name for c in scenario.cameras])


@pytest.mark.parametrize("task_name", ["block_to_plate", "block_stacking"])
@pytest.mark.parametrize("condition", CONDITIONS)
def test_a_trials_variation_changes_nothing_a_policy_reads(scenario, condition, task_name):
    task = get_task(task_name)
    if task.fixed_layout and condition.startswith("shift_"):
        pytest.skip("a fixed layout has no workspace shift")
    trial = prepare_trial(scenario, task, condition, seed=3)
    assert policy_view(trial.scenario) == policy_view(trial_scenario(scenario, task, condition))
    units = make_policy("vlm", trial, vlm=VlmSettings(backend="ollama")).representation.units
    default = make_policy("vlm", prepare_trial(scenario, task, seed=3),
                          vlm=VlmSettings(backend="ollama")).representation.units
    assert (units != default) == (condition in INTERFACE_CONDITIONS)
    # The task's overrides reach the policy through the trial: block_stacking's 1 cm step.
    assert trial.scenario.embodiment.fine_step == (0.01 if task_name == "block_stacking" else 0.02)


def test_the_session_plays_the_trials_scenario_and_placement(scenario, tmp_path):
    task = get_task("block_to_plate")
    trial = prepare_trial(scenario, task, "distractors", seed=5)
    assert len(trial.placement) == len(prepare_trial(scenario, task, seed=5).placement) + 2
    with EpisodeSession(trial, ScriptedPolicy(["DONE"]), tmp_path / "ep") as session:
        assert session.scenario is trial.scenario and session.condition == "distractors"
        session.advance()
        session.finish()
    placed = read_metadata(tmp_path / "ep")["placement"]
    assert set(placed) == set(trial.placement)
    for name, X in trial.placement.items():
        np.testing.assert_allclose(placed[name]["translation"], X.translation())
