"""Evaluation suites: named lists of cells, one (task, condition) pair each.

A suite is a function returning its cells, registered in SUITES; adding one
is one line:

    SUITES["plate_tasks"] = lambda: [Cell(t) for t in TASKS if t.endswith("_to_plate")]

A condition other than "default" names an environment variation of
tasks/variations.py (background, lighting, viewpoint, distractors, the
workspace-shift levels) or an interface condition (diagonal_moves), which
each trial's preparation (tasks/trial.py) applies.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

from showharness_drake.tasks.capability import CAPABILITY_TASKS
from showharness_drake.tasks.pick_place import CROSS_TASK_OBJECTS
from showharness_drake.tasks.registry import get_task
from showharness_drake.tasks.variations import (
    CONDITIONS, INTERFACE_CONDITIONS, SHIFT_LEVELS, VARIATIONS)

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


# The environment suite runs block_to_plate under every variation.
CROSS_ENV_TASKS = ("block_to_plate",)
PLATE_TASKS = tuple(f"{o}_to_plate" for o in CROSS_TASK_OBJECTS)
EMBODIMENT_SCENARIOS = ("franka_sim", "piper_sim")
MULTI_ARM_TASKS = ("tidy_the_table", "pass_the_banana")


def _composition() -> list[Cell]:
    """Sec. 5.3 action composition: the five Plate tasks with and without diagonals."""
    return [Cell(t, c) for t in PLATE_TASKS for c in ("default", *INTERFACE_CONDITIONS)]


SUITES: dict[str, Callable[[], list[Cell]]] = {
    "cross_task": lambda: [Cell(f"{o}_to_{r}") for o in CROSS_TASK_OBJECTS for r in ("plate", "bowl")],
    # Every Sec. 5.3 scenario: fine-grained, rotation, reasoning, in-context
    # order, and the composition cells.
    "capability": lambda: [Cell(name) for name in CAPABILITY_TASKS] + _composition(),
    "composition": _composition,
    "cross_env": lambda: [Cell(t, v) for t in CROSS_ENV_TASKS for v in VARIATIONS],
    "smoke": lambda: [Cell("block_to_plate")],
    # Table 2's cross-embodiment rows: the five Plate tasks on each arm.
    "cross_embodiment": lambda: [Cell(t, scenario=s) for s in EMBODIMENT_SCENARIOS for t in PLATE_TASKS],
    # Sec. 5.3 multi-arm coordination on the two-Piper rig.
    "multi_arm": lambda: [Cell(t, scenario="agilex_dual_sim") for t in MULTI_ARM_TASKS],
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
