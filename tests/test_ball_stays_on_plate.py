"""tennis_ball_to_plate on the Franka: let go 2.6 cm above the plate (the
release cell on a 2 cm lattice), the ball bounced over the plate's low rim
and rolled off after DONE (cross_task trials 3 and 5, workspace shift S@1
trial 8). A rolling object on a low-rimmed receptacle is set down instead."""

import pytest

from showharness_drake.episode import run_episode
from showharness_drake.policy_registry import make_policy
from showharness_drake.scenario import load_scenario
from showharness_drake.tasks import get_task
from showharness_drake.tasks.pick_place import ROLLING_RIM, cross_task_tasks
from showharness_drake.tasks.trial import prepare_trial


def test_only_rolling_objects_on_low_rims_are_set_down():
    from showharness_drake.tasks.catalogue import OBJECTS, RECEPTACLES
    for task in cross_task_tasks().values():
        obj = OBJECTS[task.goal.object_body.split("::")[0]]
        rim = RECEPTACLES[task.goal.target_body.split("::")[0]].rim
        set_down = task.goal.place_clearance is not None
        assert set_down == (obj.trait == "rolls" and rim < ROLLING_RIM), task.name


@pytest.mark.slow
@pytest.mark.parametrize("condition, seed", [("default", 1613523921), ("shift_s1", 1674261171)])
def test_the_ball_stays_on_the_plate_after_done(condition, seed):
    trial = prepare_trial(load_scenario("franka_sim"), get_task("tennis_ball_to_plate"), condition, seed)
    result = run_episode(trial, make_policy("oracle", trial))
    assert result.reason == "success" and result.success
