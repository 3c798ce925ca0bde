"""The suites hold the paper's cells: Table 2's cross-environment rows, the
Sec. 5.3 workspace shift and fine-grained 1 cm / 2 cm arms, and the
Sec. 5.4 scenarios; an interface condition reaches the episode and the
policy alike."""

import pytest

from showharness_drake.tasks.trial import prepare_trial
from showharness_drake.data.episodes import read_episode
from showharness_drake.eval import Cell, run_suite, suite_cells
from showharness_drake.policy_registry import make_policy
from showharness_drake.tasks import get_task
from showharness_drake.tasks.variations import task_under, trial_scenario

PLATE = ["block_to_plate", "banana_to_plate", "tennis_ball_to_plate", "teddy_bear_to_plate",
         "chess_piece_to_plate"]


def test_cross_env_is_block_and_banana_to_plate_under_each_environment():
    cells = suite_cells("cross_env")
    assert cells == [Cell(t, v) for t in ("block_to_plate", "banana_to_plate")
                     for v in ("default", "background", "lighting", "viewpoint", "distractors")]


def test_workspace_shift_runs_the_five_plate_tasks_at_each_level():
    cells = suite_cells("workspace_shift")
    assert cells == [Cell(t, s) for t in PLATE for s in ("shift_s1", "shift_s2", "shift_s3")]
    assert set(cells) <= set(suite_cells("capability"))


def test_fine_grained_has_the_2cm_arm_next_to_1cm():
    cells = suite_cells("fine_grained")
    assert cells == [Cell(t, c) for t in ("block_stacking", "peg_insertion")
                     for c in ("default", "step_2cm")]
    assert set(cells) <= set(suite_cells("capability"))


@pytest.mark.parametrize("task,condition,fine,coarse", [
    ("block_stacking", "default", 0.01, 0.02),
    ("block_stacking", "step_2cm", 0.02, 0.04),
    ("peg_insertion", "step_2cm", 0.02, 0.04),
    ("block_to_plate", "step_2cm", 0.02, 0.04),     # already 2 cm: unchanged
    ("block_stacking", "diagonal_moves", 0.01, 0.02),
])
def test_a_step_condition_reaches_the_scene_and_the_policy(scenario, task, condition, fine, coarse):
    played = task_under(get_task(task), condition)
    spec = trial_scenario(scenario, played, condition).arms[0].embodiment
    oracle = make_policy("oracle", prepare_trial(scenario, get_task(task), condition))
    assert (spec.fine_step, spec.coarse_step) == (fine, coarse)
    assert (oracle.embodiment.fine_step, oracle.embodiment.coarse_step) == (fine, coarse)
    assert spec.composite_moves == (condition == "diagonal_moves")


def test_the_2cm_arm_moves_by_2cm_in_the_episode(tmp_path):
    rows = run_suite([Cell("block_stacking", "step_2cm"), Cell("block_stacking")],
                     ["scripted:MV_UP,DONE"], 1, 0, 1, tmp_path / "run", progress=False)
    sizes = {r["condition"]: read_episode(tmp_path / "run" / r["episode"]).steps[0]["step_size"]
             for r in rows}
    assert sizes == {"step_2cm": pytest.approx(0.02), "default": pytest.approx(0.01)}
