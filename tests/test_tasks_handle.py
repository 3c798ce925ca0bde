"""The Visual Prompt mug scenario: success needs the mug lifted by its
handle; a grasp on its body fails, in the predicate and in the physics."""

import dataclasses

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from showharness_drake.tasks.trial import prepare_trial
from showharness_drake.episode import run_episode
from showharness_drake.policy_registry import make_policy
from showharness_drake.tasks import get_task
from showharness_drake.tasks.handle_grasp import LIFTED, MUG, held_by_handle, mug_lowest_point
from showharness_drake.tasks.task_types import WorldState

MUG_AT = RigidTransform(RollPitchYaw(0, 0, 0.5), [0.5, 0.1, 0.0])


def world(tcp_in_mug, lift=0.0, width=0.012, tilt_deg=0.0):
    """The mug lifted by `lift`, tilted about its y axis, the tool centre at
    `tcp_in_mug` in the mug's frame."""
    X = RigidTransform([0, 0, lift]) @ MUG_AT @ RigidTransform(
        RollPitchYaw(0, np.radians(tilt_deg), 0), [0, 0, 0])
    tcp = RigidTransform(X @ np.asarray(tcp_in_mug, dtype=float))
    return WorldState(poses={MUG.body: X}, speeds={MUG.body: 0.0}, tcp=tcp,
                      gripper_width=width, gripper_open_width=0.08)


HANDLE = (0.060, 0.0, 0.072)    # tool centre over the handle's top bar


@pytest.mark.parametrize("tcp,lift,width,tilt,held", [
    (HANDLE, 0.06, 0.012, 0.0, True),
    ((0.050, 0.004, 0.065), 0.06, 0.012, 0.0, True),    # a lattice cell in, off centre
    ((0.080, 0.0, 0.045), 0.06, 0.010, 0.0, True),      # the outer bar
    (HANDLE, 0.08, 0.012, 15.0, True),                  # hanging tilted, still clear
    (HANDLE, 0.0, 0.012, 0.0, False),                   # on the table
    (HANDLE, 0.06, 0.08, 0.0, False),                   # fingers open
    (HANDLE, 0.06, 0.002, 0.0, False),                  # closed on nothing
    ((0.0, 0.0, 0.065), 0.06, 0.07, 0.0, False),        # across the body
    ((0.032, 0.0, 0.08), 0.06, 0.006, 0.0, False),      # the rim on the handle's side
    ((-0.032, 0.0, 0.08), 0.06, 0.006, 0.0, False),     # the far rim
    ((0.060, 0.03, 0.072), 0.06, 0.012, 0.0, False),    # beside the handle
])
def test_success_needs_the_lifted_mug_held_by_its_handle(tcp, lift, width, tilt, held):
    assert held_by_handle(world(tcp, lift, width, tilt)) is held


def test_the_lowest_point_counts_the_tilt():
    flat = mug_lowest_point(RigidTransform([0, 0, 0.05]))
    tilted = mug_lowest_point(RigidTransform(RollPitchYaw(0, np.radians(30), 0), [0, 0, 0.05]))
    assert flat == pytest.approx(0.05) and tilted == pytest.approx(0.05 - 0.035 * 0.5)
    assert tilted < LIFTED + 0.01 < flat


def test_placements_are_seeded_and_face_the_handle_to_the_camera():
    task = get_task("mug_by_handle")
    for seed in range(20):
        X = task.sample_placement(np.random.default_rng(seed), None)[MUG.body]
        yaw = X.rotation().ToRollPitchYaw().yaw_angle()
        assert abs(yaw) <= np.pi / 3 and 0.40 <= X.translation()[0] <= 0.54
    with pytest.raises(ValueError, match="fixed layout"):
        task.sample_placement(np.random.default_rng(0), object())


def play(scenario, task, seed, out):
    trial = prepare_trial(scenario, task, seed=seed)
    return run_episode(trial, make_policy("oracle", trial), out)


@pytest.mark.slow
def test_the_oracle_lifts_the_mug_by_its_handle(scenario, tmp_path):
    result = play(scenario, get_task("mug_by_handle"), 1000, tmp_path / "handle")
    assert result.success, result.detail


@pytest.mark.slow
def test_a_mug_lifted_by_its_body_fails(scenario, tmp_path):
    task = get_task("mug_by_handle")
    # The same oracle, its fingers closing across the body instead of the handle.
    body = dataclasses.replace(task, goal=dataclasses.replace(task.goal, grasp_point=(0.0, 0.0, 0.05)))
    result = play(scenario, body, 1000, tmp_path / "body")
    assert not result.success and result.reason == "done", result.detail
    mug = result.final_state["bodies"][MUG.body]
    assert mug["xyz"][2] > LIFTED + 0.02       # it was lifted, by the wrong part
