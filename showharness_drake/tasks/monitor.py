"""TaskSuccessMonitor: evaluates a task's success predicate inside the diagram.

It reads privileged ports (body poses and velocities) and is evaluated only
when the DecisionSystem asks, i.e. once per decision.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.framework import BasicVector, LeafSystem

from showharness_drake.station import ports
from showharness_drake.tasks.spec import TaskSpec, WorldState


class TaskSuccessMonitor(LeafSystem):
    def __init__(self, task: TaskSpec, arm: str, body_indices: dict[str, int],
                 gripper_open_width: float):
        super().__init__()
        self._task = task
        self._bodies = {name: body_indices[name] for name in task.bodies}
        self._open = gripper_open_width
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._velocities = self.DeclareAbstractInputPort(
            "body_spatial_velocities", AbstractValue.Make([SpatialVelocity()]))
        self._tcp = self.DeclareAbstractInputPort(
            ports.arm_port(arm, "ee_pose_measured"), AbstractValue.Make(RigidTransform()))
        self._width = self.DeclareVectorInputPort(ports.arm_port(arm, "gripper_width_measured"), 1)
        self.DeclareVectorOutputPort("task_success", BasicVector(1), self._calc)

    def world_state(self, context) -> WorldState:
        poses = self._poses.Eval(context)
        velocities = self._velocities.Eval(context)
        return WorldState(
            poses={n: poses[i] for n, i in self._bodies.items()},
            speeds={n: float(np.linalg.norm(velocities[i].translational()))
                    for n, i in self._bodies.items()},
            tcp=self._tcp.Eval(context), gripper_width=float(self._width.Eval(context)[0]),
            gripper_open_width=self._open)

    def _calc(self, context, output):
        output.SetAtIndex(0, 1.0 if self._task.success(self.world_state(context)) else 0.0)
