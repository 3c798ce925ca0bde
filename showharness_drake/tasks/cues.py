"""Prompt cues: conditions that add to a task's instruction and change
nothing in the scene. `target_bbox` appends the target's bounding box in
the reference view (Sec. 5.4: target bounding boxes as an explicit visual
grounding cue), computed from the trial's placement and that camera, in the
0..1000 image coordinates the Visual Prompt plugin uses too. Off unless the
condition is named; only tasks with a `cue_box` take it."""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.math import RigidTransform

from showharness_drake.scenario import Scenario
from showharness_drake.tasks.task_types import TaskSpec

CUE_CONDITIONS = ("target_bbox",)


def box_in_view(scenario: Scenario, points) -> tuple[int, int, int, int]:
    """The image box (x_min, y_min, x_max, y_max, each 0..1000) around world
    `points` as the reference camera sees them."""
    camera = scenario.camera(scenario.reference_view)
    if camera.X_PB.base_frame not in (None, "world"):
        raise ValueError(f"camera {camera.name!r} rides on {camera.X_PB.base_frame!r}: "
                         "a bounding-box cue needs a fixed camera")
    X_WC = camera.X_PB.GetDeterministicValue() @ camera.X_BC.GetDeterministicValue()
    p_C = np.array([X_WC.inverse() @ np.asarray(p, dtype=float) for p in points])
    if np.any(p_C[:, 2] <= camera.clipping_near):
        raise ValueError(f"the cue's target is behind camera {camera.name!r}")
    cx, cy = camera.principal_point()
    u = camera.focal_x() * p_C[:, 0] / p_C[:, 2] + cx
    v = camera.focal_y() * p_C[:, 1] / p_C[:, 2] + cy
    scale = lambda values, side: np.clip(np.round(values / side * 1000), 0, 1000).astype(int)
    us, vs = scale(u, camera.width), scale(v, camera.height)
    return int(us.min()), int(vs.min()), int(us.max()), int(vs.max())


def cue_text(scenario: Scenario, box) -> str:
    return (f"Target bounding box in the {scenario.reference_view} image "
            f"([x_min, y_min, x_max, y_max], 0-1000): [{', '.join(str(v) for v in box)}].")


def cued_task(task: TaskSpec, condition: str, scenario: Scenario,
              placement: dict[str, RigidTransform]) -> TaskSpec:
    """The task with the condition's cue in its instruction (unchanged for
    any other condition)."""
    if condition != "target_bbox":
        return task
    if task.cue_box is None:
        raise ValueError(f"task {task.name!r} has no target for a bounding-box cue")
    box = box_in_view(scenario, task.cue_box(placement))
    return dataclasses.replace(task, instruction=f"{task.instruction} {cue_text(scenario, box)}")
