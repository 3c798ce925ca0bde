"""Fit a scenario to a task: keep the robot and the fixed furniture, keep only
the free objects the task uses, add the models it needs, and apply the
task's embodiment overrides (e.g. a 1 cm step)."""

from __future__ import annotations

import dataclasses

from pydrake.multibody.parsing import AddModel, ModelDirective

from showharness_drake.scenario import Scenario
from showharness_drake.tasks.task_types import TaskSpec


def scenario_for_task(scenario: Scenario, task: TaskSpec) -> Scenario:
    arms = {a.model_instance for a in scenario.arms}
    welded = {d.add_weld.child.split("::", 1)[0] for d in scenario.directives if d.add_weld}
    kept, present = [], set()
    for d in scenario.directives:
        if d.add_model:
            name = d.add_model.name
            if name not in arms and name not in welded and name not in task.models:
                continue  # a free object this task does not use
            present.add(name)
        kept.append(d)
    for name, file in task.models.items():
        if name not in present:
            kept.append(ModelDirective(add_model=AddModel(name=name, file=file)))
    scenario = dataclasses.replace(scenario, directives=kept)
    if task.embodiment_overrides:
        scenario = scenario.with_embodiments(**task.embodiment_overrides)
    return scenario
