"""Every task by name: the cross-task set, the capability scenarios and the
two-arm tasks, built once on import."""

from __future__ import annotations

from showharness_drake.tasks.capability import capability_tasks
from showharness_drake.tasks.dual import dual_arm_tasks
from showharness_drake.tasks.handle_grasp import handle_grasp_tasks
from showharness_drake.tasks.pick_place import cross_task_tasks
from showharness_drake.tasks.task_types import TaskSpec
from showharness_drake.tasks.xiangqi import xiangqi_tasks

TASKS: dict[str, TaskSpec] = {**cross_task_tasks(), **capability_tasks(), **dual_arm_tasks()}
TASKS.update(handle_grasp_tasks())
TASKS.update(xiangqi_tasks())


class UnknownTaskError(KeyError):
    def __str__(self):
        return self.args[0]


def get_task(name: str) -> TaskSpec:
    try:
        return TASKS[name]
    except KeyError:
        raise UnknownTaskError(
            f"unknown task {name!r}; known tasks: {', '.join(sorted(TASKS))}") from None
