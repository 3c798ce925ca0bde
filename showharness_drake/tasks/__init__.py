"""Task specs: objects, placement sampler, instruction, success predicate."""

from showharness_drake.tasks.spec import TASKS, TaskSpec, get_task

__all__ = ["TASKS", "TaskSpec", "get_task"]
