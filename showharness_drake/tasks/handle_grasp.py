"""The Visual Prompt scenario (Sec. 5.4): pick a mug up by its handle.

Success is judged in the hand: the mug is off the table and the fingers are
closed on its handle. A mug lifted by its rim or its body fails, however
high it is held: where the grasp is, is the point of the task.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from showharness_drake.tasks.catalogue import OBJECTS
from showharness_drake.tasks.layout import fixed_layout_check, goal_for
from showharness_drake.tasks.task_types import TaskSpec, WorldState

MUG = OBJECTS["mug"]
MUG_RADIUS = 0.035
# Where the tool centre sits, in the mug's frame, when the fingers hold the
# handle (models/objects/mug.sdf: a loop from the wall at x = 0.035 out to
# 0.085, 12 mm thick in y, z 0.018..0.072): out from the wall by more than
# a rim grasp reaches, across the handle's plane, from the bottom bar to a
# little above the top one.
HANDLE_GRIP_BOX = (np.array([0.045, -0.012, 0.012]), np.array([0.095, 0.012, 0.095]))
LIFTED = 0.03           # the mug's lowest point this far above the table (m)
HOLD_LIFT = 0.08        # the oracle lifts the handle this far and holds it
EMPTY_WIDTH = 0.004     # fingers closer than this hold nothing


def mug_lowest_point(X_mug: RigidTransform) -> float:
    """Height of the bottom rim's lowest point (the mug may hang tilted)."""
    tilt_sin = float(np.sqrt(max(0.0, 1.0 - X_mug.rotation().matrix()[2, 2] ** 2)))
    return float(X_mug.translation()[2]) - MUG_RADIUS * tilt_sin


def held_by_handle(state: WorldState) -> bool:
    """Off the table, the fingers closed on something, the tool centre on the handle."""
    X_mug = state.poses[MUG.body]
    closed = EMPTY_WIDTH < state.gripper_width < 0.85 * state.gripper_open_width
    p = X_mug.inverse() @ state.tcp.translation()
    lo, hi = HANDLE_GRIP_BOX
    on_handle = bool(np.all(p >= lo) and np.all(p <= hi))
    return closed and on_handle and mug_lowest_point(X_mug) >= LIFTED


def mug_by_handle_task() -> TaskSpec:
    check_region = fixed_layout_check("mug_by_handle")

    def placement(rng, region=None):
        check_region(region)
        # The handle points toward the agent camera, give or take 60 deg, so
        # that it shows in the agent view, and stays within the arm's reach.
        xy = rng.uniform([0.40, -0.18], [0.54, 0.18])
        yaw = rng.uniform(-np.pi / 3, np.pi / 3)
        return {MUG.body: RigidTransform(RollPitchYaw(0, 0, yaw), [*xy, 1e-4])}

    return TaskSpec(
        name="mug_by_handle",
        instruction="Pick up the mug by its handle and lift it.",
        models={MUG.name: MUG.file}, bodies=(MUG.body,), sample_placement=placement,
        success=held_by_handle,
        goal=dataclasses.replace(goal_for(MUG, None), hold_lift=HOLD_LIFT),
        fixed_layout=True)


def handle_grasp_tasks() -> dict[str, TaskSpec]:
    task = mug_by_handle_task()
    return {task.name: task}
