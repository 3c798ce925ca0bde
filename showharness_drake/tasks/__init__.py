"""Task specs: objects, placement sampler, instruction, success predicate."""

from showharness_drake.tasks.registry import TASKS, get_task
from showharness_drake.tasks.task_types import TaskSpec

__all__ = ["TASKS", "TaskSpec", "get_task"]
