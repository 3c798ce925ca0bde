"""Sec. 5.3 capability scenarios played closed loop by the oracle, through
the whole diagram: what the task predicates and plans promise holds in the
simulated physics too."""



from showharness_drake.data.episodes import read_episode
from showharness_drake.episode import run_episode
from showharness_drake.policy_registry import make_policy
from showharness_drake.tasks import get_task
from showharness_drake.tasks.trial import prepare_trial


def tokens_of(folder):
    return read_episode(folder).tokens


def play(scenario, task_name, seed, out, condition="default"):
    trial = prepare_trial(scenario, get_task(task_name), condition, seed)
    return run_episode(trial, make_policy("oracle", trial), out)


def test_diagonals_shorten_the_same_episode(scenario, tmp_path):
    axis = play(scenario, "block_to_plate", 5, tmp_path / "axis")
    diagonal = play(scenario, "block_to_plate", 5, tmp_path / "diagonal", "diagonal_moves")
    assert axis.success and diagonal.success
    assert not any("+" in t for t in tokens_of(tmp_path / "axis"))
    assert any("+" in t for t in tokens_of(tmp_path / "diagonal"))
    assert diagonal.steps < axis.steps
    # The shortest sequence, then the oracle's DONE (the paper's protocol ends there).
    assert diagonal.steps == diagonal.shortest_steps + 1 and axis.steps == axis.shortest_steps + 1


def test_peg_goes_into_the_hole_with_a_one_centimetre_step(scenario, tmp_path):
    result = play(scenario, "peg_insertion", 0, tmp_path / "peg")
    assert result.success, result.detail
    moves = read_episode(tmp_path / "peg").steps
    assert {round(r["step_size"], 3) for r in moves if r["token"].startswith("MV_")} <= {0.01, 0.02}


def test_objects_are_put_away_in_the_demonstrated_order(scenario, tmp_path):
    result = play(scenario, "put_away_in_order", 2, tmp_path / "tidy")
    assert result.success, result.detail
    assert [t for t in tokens_of(tmp_path / "tidy") if t in ("GRASP", "RELEASE")] == \
        ["GRASP", "RELEASE"] * 3


def test_a_vlm_is_offered_rotations_where_the_task_needs_them(scenario):
    from showharness_drake.agent.vlm_settings import VlmSettings
    units = lambda task: make_policy("vlm", prepare_trial(scenario, get_task(task)),
                                     vlm=VlmSettings(backend="ollama")).representation.units
    assert "ROTATE_CW:z" in units("carrot_grasp_90") and not any(u.startswith("ROTATE") for u in units("block_to_plate"))
    diagonal = make_policy("vlm", prepare_trial(scenario, get_task("block_to_plate"), "diagonal_moves"),
                           vlm=VlmSettings(backend="ollama")).representation.units
    assert "MV_FWD+MV_LEFT" in diagonal and "MV_FWD+MV_LEFT" not in units("block_to_plate")
