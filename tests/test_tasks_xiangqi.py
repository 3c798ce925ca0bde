"""The chess-cannon placement and its optional target bounding-box cue."""

import dataclasses

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from showharness_drake.tasks.trial import prepare_trial
from showharness_drake.agent.policy import Decision, Policy
from showharness_drake.actions import Unit, single
from showharness_drake.episode import EpisodeSession, run_episode
from showharness_drake.eval.suites import UnknownConditionError, check_condition, suite_cells
from showharness_drake.eval import Cell
from showharness_drake.policy_registry import make_policy
from showharness_drake.tasks import get_task
from showharness_drake.tasks.cues import box_in_view
from showharness_drake.tasks.task_types import WorldState
from showharness_drake.tasks.xiangqi import (
    BOARD, MOVED, OTHER, XIANGQI_SPACING, cannon_on_centre_file, point_xy)

BOARD_AT = RigidTransform(RollPitchYaw(0, 0, 0.1), [0.52, 0.01, 0.0])


def world(moved_rank_file=(3, 5), offset=(0.0, 0.0), other=(3, 8), tcp_z=0.08, width=0.08,
          tilt_deg=0.0, lift=0.0, speed=0.0):
    """The moved cannon at a board point (plus an offset in the board's frame)."""
    def at(point, extra=(0.0, 0.0), z=0.0, tilt=0.0):
        xy = point_xy(*point) + np.asarray(extra)
        return BOARD_AT @ RigidTransform(RollPitchYaw(np.radians(tilt), 0, 0), [*xy, z])
    moved = at(moved_rank_file, offset, lift, tilt_deg)
    return WorldState(
        poses={MOVED.body: moved, OTHER.body: at(other), BOARD.body: BOARD_AT},
        speeds={MOVED.body: speed, OTHER.body: 0.0, BOARD.body: 0.0},
        tcp=RigidTransform([*moved.translation()[:2], tcp_z]), gripper_width=width,
        gripper_open_width=0.08)


half = XIANGQI_SPACING / 2


@pytest.mark.parametrize("kwargs,ok", [
    ({}, True),
    ({"offset": (half - 0.002, -(half - 0.002))}, True),   # still nearest the point
    ({"offset": (0.0, half + 0.002)}, False),              # nearer file six
    ({"moved_rank_file": (3, 4)}, False),                  # the wrong file
    ({"moved_rank_file": (4, 5)}, False),                  # the wrong rank
    ({"moved_rank_file": (3, 2)}, False),                  # never moved
    ({"other": (3, 7)}, False),                            # knocked the other cannon
    ({"tilt_deg": 60.0}, False),                           # fallen over
    ({"lift": 0.03, "tcp_z": 0.05, "width": 0.028}, False),   # still held above it
    ({"tcp_z": 0.03}, False),                              # the hand not clear
    ({"speed": 0.1}, False),                               # still sliding
])
def test_success_is_the_cannon_standing_on_the_centre_file(kwargs, ok):
    assert cannon_on_centre_file(world(**kwargs)) is ok


def test_the_layout_is_seeded_and_fixed():
    task = get_task("chess_cannon")
    a, b = (task.sample_placement(np.random.default_rng(7), None) for _ in range(2))
    assert all(np.allclose(a[k].GetAsMatrix4(), b[k].GetAsMatrix4()) for k in a)
    # The cannons start on their points (file two and file eight of rank three).
    state = WorldState(poses=a, speeds={k: 0.0 for k in a}, tcp=RigidTransform([0.3, 0, 0.3]),
                       gripper_width=0.08, gripper_open_width=0.08)
    assert not cannon_on_centre_file(state)
    with pytest.raises(ValueError, match="fixed layout"):
        task.sample_placement(np.random.default_rng(0), object())


def test_only_a_task_with_a_target_takes_the_bbox_cue():
    check_condition("target_bbox", "chess_cannon")
    with pytest.raises(UnknownConditionError, match="no bounding-box cue"):
        check_condition("target_bbox", "block_to_plate")
    assert suite_cells("scenarios") == [Cell("mug_by_handle"), Cell("chess_cannon"),
                                       Cell("chess_cannon", "target_bbox")]


class Reader(Policy):
    """Reads the instruction the episode hands a policy, then says DONE."""
    name = "reader"

    def reset(self, task, seed):
        self.reset_with = task

    def decide(self, obs):
        self.seen = obs.task
        return Decision((single(Unit.DONE),))


def test_the_cue_reaches_the_policy_only_under_its_condition(scenario):
    task = get_task("chess_cannon")
    seen = {}
    for condition in ("default", "target_bbox"):
        policy = Reader()
        run_episode(prepare_trial(scenario, task, condition, 3), policy, None)
        assert policy.seen == policy.reset_with
        seen[condition] = policy.seen
    assert seen["default"] == task.instruction
    cue = seen["target_bbox"][len(task.instruction):]
    assert seen["target_bbox"].startswith(task.instruction) and "agentview image" in cue
    x0, y0, x1, y1 = (int(v) for v in cue.split("[")[-1].rstrip("].").split(", "))
    assert 0 <= x0 < x1 <= 1000 and 0 <= y0 < y1 <= 1000


def red_pixels(image):
    rgb = image[..., :3].astype(int)
    return np.argwhere((rgb[..., 0] > 150) & (rgb[..., 1] < 80) & (rgb[..., 2] < 80))


def test_the_box_frames_what_the_camera_shows(scenario):
    """Boxed the way the cue boxes the target, each cannon's red top lies
    inside its box in the rendered agent view (the pieces set apart
    unevenly, so that a mirrored or shifted projection boxes empty table)."""
    task = get_task("chess_cannon")
    where = {MOVED.body: RigidTransform([0.60, -0.16, 0.0]),
             OTHER.body: RigidTransform([0.44, 0.06, 0.0]), BOARD.body: RigidTransform([0.52, 0, 0])}
    task = dataclasses.replace(task, sample_placement=lambda rng, region: dict(where))
    trial = prepare_trial(scenario, task, seed=5)
    policy = make_policy("scripted", trial, tokens=["MV_UP"])
    with EpisodeSession(trial, policy, None) as session:
        image = session.frames()[scenario.reference_view]
    h, w = image.shape[:2]
    red = red_pixels(image) * [1000 / h, 1000 / w]        # (row, col) in 0..1000
    for piece in (MOVED, OTHER):
        X = where[piece.body]
        corners = [X @ np.array([dx, dy, z]) for dx in (-0.014, 0.014) for dy in (-0.014, 0.014)
                   for z in (0.0, 0.028)]
        x0, y0, x1, y1 = box_in_view(scenario, corners)
        inside = ((red[:, 1] >= x0) & (red[:, 1] <= x1) & (red[:, 0] >= y0) & (red[:, 0] <= y1))
        assert inside.sum() >= 3, (piece.name, (x0, y0, x1, y1))
        assert x1 - x0 < 60 and y1 - y0 < 60


@pytest.mark.slow
def test_the_oracle_plays_cannon_two_to_five(scenario, tmp_path):
    task = get_task("chess_cannon")
    trial = prepare_trial(scenario, task, "target_bbox", 1000)
    result = run_episode(trial, make_policy("oracle", trial), tmp_path / "cannon")
    assert result.success, result.detail
