import cv2
import numpy as np
import pytest

from showharness_drake.agent.policies import ScriptedPolicy
from showharness_drake.data.episodes import read_episode, read_metadata
from showharness_drake.episode import run_episode
from showharness_drake.tasks import get_task
from showharness_drake.tasks.trial import prepare_trial
from showharness_drake.tasks.variations import (
    SHIFT_LEVELS, SHIFT_REFERENCE, UnknownVariationError, VISUAL_VARIATIONS, apply_variation)

TOKENS = ["MV_DOWN@coarse", "MV_FWD", "MV_LEFT", "GRASP"]


def run(scenario, tmp_path, condition):
    out = tmp_path / condition
    run_episode(prepare_trial(scenario, get_task("block_to_plate"), condition, 4),
                ScriptedPolicy(TOKENS), out)
    rows = read_episode(out).steps
    return rows, out


@pytest.fixture(scope="module")
def baseline(tmp_path_factory):
    from showharness_drake.paths import DEFAULT_SCENARIO
    from showharness_drake.scenario import load_scenario
    return run(load_scenario(DEFAULT_SCENARIO), tmp_path_factory.mktemp("base"), "default")


@pytest.mark.parametrize("condition", VISUAL_VARIATIONS)
def test_visual_variation_changes_the_image_and_nothing_in_the_physics(scenario, tmp_path,
                                                                      condition, baseline):
    rows, out = run(scenario, tmp_path, condition)
    base_rows, base_out = baseline
    for a, b in zip(rows, base_rows):
        np.testing.assert_allclose(a["ee_pose_after"], b["ee_pose_after"], atol=1e-9)
        assert a["gripper_width_after"] == pytest.approx(b["gripper_width_after"], abs=1e-9)
    frame = cv2.imread(str(out / "frames/agentview/0000.png")).astype(float)
    base = cv2.imread(str(base_out / "frames/agentview/0000.png")).astype(float)
    assert np.abs(frame - base).mean() > 3.0
    meta = read_metadata(out)
    assert meta["condition"] == condition and meta["placement"] == read_metadata(base_out)["placement"]


@pytest.mark.parametrize("level", sorted(SHIFT_LEVELS))
def test_workspace_shift_levels_place_objects_in_their_ring(scenario, level):
    inner, outer = SHIFT_LEVELS[level]
    lo, hi = SHIFT_REFERENCE
    centre, half = (lo + hi) / 2, (hi - lo) / 2
    for seed in range(20):
        _, placement = apply_variation(scenario, get_task("block_to_plate"), level, seed)
        for X in placement.values():
            r = np.max(np.abs((X.translation()[:2] - centre) / half))
            assert inner - 1e-9 <= r <= outer + 1e-9


def test_unknown_condition_is_a_clear_error(scenario):
    with pytest.raises(UnknownVariationError, match="choose one of default"):
        apply_variation(scenario, get_task("block_to_plate"), "fog", 0)
