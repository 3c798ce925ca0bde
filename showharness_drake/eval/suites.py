"""Evaluation suites: named lists of cells, one (task, condition) pair each.

A suite is a function returning its cells, registered in SUITES; adding one
is one line:

    SUITES["plate_tasks"] = lambda: [Cell(t) for t in TASKS if t.endswith("_to_plate")]

A condition other than "default" names an environment variation (background,
lighting, viewpoint, distractors, ...) that `apply_condition` applies to the
scenario of each trial.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

from showharness_drake.scenario import Scenario
from showharness_drake.tasks.spec import TASKS

DEFAULT_CONDITION = "default"


@dataclasses.dataclass(frozen=True)
class Cell:
    """One row of the results table: a task under one environment condition."""

    task: str
    condition: str = DEFAULT_CONDITION

    @property
    def label(self) -> str:
        return self.task if self.condition == DEFAULT_CONDITION else f"{self.task} [{self.condition}]"


class UnknownSuiteError(ValueError):
    pass


class UnknownConditionError(ValueError):
    pass


SUITES: dict[str, Callable[[], list[Cell]]] = {
    "cross_task": lambda: [Cell(name) for name in TASKS],
    "smoke": lambda: [Cell("block_to_plate")],
}


def suite_cells(name: str) -> list[Cell]:
    try:
        make = SUITES[name]
    except KeyError:
        raise UnknownSuiteError(
            f"unknown suite {name!r}; known suites: {', '.join(sorted(SUITES))}") from None
    return list(make())


def apply_condition(scenario: Scenario, condition: str, seed: int) -> Scenario:
    """The scenario of one trial under `condition` (seeded, for randomized variations).

    Only "default" (the scenario unchanged) exists so far; the environment
    variations module replaces this function."""
    if condition == DEFAULT_CONDITION:
        return scenario
    raise UnknownConditionError(
        f"unknown condition {condition!r}; only {DEFAULT_CONDITION!r} is implemented so far")
