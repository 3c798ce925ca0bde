"""Evaluation suites: named lists of cells, one (task, condition) pair each.

A suite is a function returning its cells, registered in SUITES; adding one
is one line:

    SUITES["plate_tasks"] = lambda: [Cell(t) for t in TASKS if t.endswith("_to_plate")]

A condition other than "default" names an environment variation of
tasks/variations.py (background, lighting, viewpoint, distractors, the
workspace-shift levels), an interface condition (diagonal_moves, step_2cm)
or a prompt cue (target_bbox), which each trial's preparation
(tasks/trial.py) applies.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

from showharness_drake.tasks.capability import CAPABILITY_TASKS
from showharness_drake.tasks.cues import CUE_CONDITIONS
from showharness_drake.tasks.pick_place import CROSS_TASK_OBJECTS
from showharness_drake.tasks.registry import get_task
from showharness_drake.tasks.variations import CONDITIONS, SHIFT_LEVELS, VARIATIONS

DEFAULT_CONDITION = "default"


@dataclasses.dataclass(frozen=True)
class Cell:
    """One row of the results table: a task under one environment condition,
    on the run's scenario or on the one the cell names (a scenario name in
    diagrams/ or a path: the cross-embodiment rows)."""

    task: str
    condition: str = DEFAULT_CONDITION
    scenario: str = ""


class UnknownSuiteError(ValueError):
    pass


class UnknownConditionError(ValueError):
    pass


# Table 2's cross-environment rows: Block and Banana to Plate under the
# default scene and each environment variation (the workspace shift is its
# own Sec. 5.3 study, on the five Plate tasks).
CROSS_ENV_TASKS = ("block_to_plate", "banana_to_plate")
ENVIRONMENT_VARIATIONS = tuple(v for v in VARIATIONS if v not in SHIFT_LEVELS)
# Sec. 5.3 fine-grained control: each task at its 1 cm step and at 2 cm.
FINE_GRAINED_TASKS = ("block_stacking", "peg_insertion")
PLATE_TASKS = tuple(f"{o}_to_plate" for o in CROSS_TASK_OBJECTS)
EMBODIMENT_SCENARIOS = ("franka_sim", "piper_sim")
MULTI_ARM_TASKS = ("tidy_the_table", "pass_the_banana")
# Sec. 5.4's bimanual demo (not a table row of the paper): open a drawer, place inside.
BIMANUAL_DEMO_TASKS = ("open_drawer_place",)


def _composition() -> list[Cell]:
    """Sec. 5.3 action composition: the five Plate tasks with and without diagonals."""
    return [Cell(t, c) for t in PLATE_TASKS for c in ("default", "diagonal_moves")]


def _workspace_shift() -> list[Cell]:
    """Sec. 5.3 workspace shift: the five Plate tasks at S@1, S@2, S@3."""
    return [Cell(t, level) for t in PLATE_TASKS for level in SHIFT_LEVELS]


def _capability() -> list[Cell]:
    """Every Sec. 5.3 scenario: fine-grained (1 cm, and the 2 cm arm),
    rotation, reasoning, in-context order, composition, workspace shift."""
    return ([Cell(name) for name in CAPABILITY_TASKS]
            + [Cell(t, "step_2cm") for t in FINE_GRAINED_TASKS]
            + _composition() + _workspace_shift())


SUITES: dict[str, Callable[[], list[Cell]]] = {
    "cross_task": lambda: [Cell(f"{o}_to_{r}") for o in CROSS_TASK_OBJECTS for r in ("plate", "bowl")],
    "capability": _capability,
    "composition": _composition,
    "cross_env": lambda: [Cell(t, v) for t in CROSS_ENV_TASKS for v in ENVIRONMENT_VARIATIONS],
    "workspace_shift": _workspace_shift,
    "fine_grained": lambda: [Cell(t, c) for t in FINE_GRAINED_TASKS for c in ("default", "step_2cm")],
    "smoke": lambda: [Cell("block_to_plate")],
    # Table 2's cross-embodiment rows: the five Plate tasks on each arm.
    "cross_embodiment": lambda: [Cell(t, scenario=s) for s in EMBODIMENT_SCENARIOS for t in PLATE_TASKS],
    # Sec. 5.3 multi-arm coordination on the two-Piper rig.
    "multi_arm": lambda: [Cell(t, scenario="agilex_dual_sim") for t in MULTI_ARM_TASKS],
    # Sec. 5.4 dedicated scenarios: the Visual Prompt mug (run a vlm: policy
    # with and without --plugins=+visual_prompt) and the chess-cannon
    # placement without and with the target bounding-box cue.
    "scenarios": lambda: [Cell("mug_by_handle"), Cell("chess_cannon"),
                          Cell("chess_cannon", "target_bbox")],
    "bimanual_demo": lambda: [Cell(t, scenario="agilex_dual_sim") for t in BIMANUAL_DEMO_TASKS],
}


def suite_cells(name: str) -> list[Cell]:
    try:
        make = SUITES[name]
    except KeyError:
        raise UnknownSuiteError(
            f"unknown suite {name!r}; known suites: {', '.join(sorted(SUITES))}") from None
    return list(make())


def check_condition(condition: str, task: str | None = None) -> None:
    """Raise UnknownConditionError unless `condition` is a known condition
    (that `task`, if named, can be played under)."""
    if condition not in CONDITIONS:
        raise UnknownConditionError(
            f"unknown condition {condition!r}; choose one of {', '.join(CONDITIONS)}")
    if task is not None and condition in SHIFT_LEVELS and get_task(task).fixed_layout:
        raise UnknownConditionError(
            f"task {task!r} has a fixed layout: it has no workspace-shift condition {condition!r}")
    if task is not None and condition in CUE_CONDITIONS and get_task(task).cue_box is None:
        raise UnknownConditionError(
            f"task {task!r} names no target: it has no bounding-box cue condition {condition!r}")
