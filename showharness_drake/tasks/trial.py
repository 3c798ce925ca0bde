"""One trial, prepared once: the scenario it is played with and where the
objects start. The policy is made from it (`make_policy(name, trial)`) and
the episode session plays it (`run_episode(trial, policy)`), so the two can
never disagree about the embodiment (an interface condition, a task's 1 cm
step).

    trial = prepare_trial(load_scenario("franka_sim"), get_task("block_to_plate"), seed=0)
"""

from __future__ import annotations

import dataclasses

from pydrake.math import RigidTransform

from showharness_drake.scenario import Scenario
from showharness_drake.tasks.task_types import TaskSpec
from showharness_drake.tasks.cues import cued_task
from showharness_drake.tasks.variations import apply_variation, task_under


@dataclasses.dataclass(frozen=True)
class Trial:
    # The played scenario: the interface condition's embodiment, the task's
    # scene and overrides, then the condition's variation. The visual ones
    # change only scenery, lights and camera poses, never what a policy reads
    # (arms, embodiments, views, camera names), so the policy takes it too.
    scenario: Scenario
    task: TaskSpec       # as the condition plays it (its step, its cue)
    condition: str
    seed: int
    placement: dict[str, RigidTransform]    # "model::body" -> its start pose


def prepare_trial(scenario: Scenario, task: TaskSpec, condition: str = "default",
                  seed: int = 0) -> Trial:
    """Trial `seed` of `task` under `condition` (tasks/variations.py) on
    `scenario`: the condition's step laid over the task's own, its variation,
    and its prompt cue (tasks/cues.py) in the instruction."""
    task = task_under(task, condition)
    played, placement = apply_variation(scenario, task, condition, seed)
    return Trial(played, cued_task(task, condition, played, placement), condition, seed, placement)
