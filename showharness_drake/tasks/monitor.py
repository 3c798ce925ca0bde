"""TaskSuccessMonitor: evaluates a task's success predicate inside the diagram.

It reads privileged ports (body poses and velocities) and is evaluated only
when the DecisionSystem asks, i.e. once per decision. For an order-sensitive
task (TaskSpec.arrivals) it also keeps, in its Context, the order in which
objects were first put away, sampled every ARRIVAL_PERIOD of simulated time.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from showharness_drake.station import ports
from showharness_drake.tasks.task_types import HandState, TaskSpec, WorldState

# Objects are put away many seconds apart; a coarse sample keeps it cheap.
ARRIVAL_PERIOD = 0.1


class TaskSuccessMonitor(LeafSystem):
    def __init__(self, task: TaskSpec, gripper_open_widths: dict[str, float],
                 body_indices: dict[str, int]):
        """`gripper_open_widths`: each arm's name -> its open finger width, in
        the rig's arm order (the first arm is WorldState.tcp / gripper_width)."""
        super().__init__()
        self._task = task
        self._bodies = {name: body_indices[name] for name in task.bodies}
        self._open = dict(gripper_open_widths)
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._velocities = self.DeclareAbstractInputPort(
            "body_spatial_velocities", AbstractValue.Make([SpatialVelocity()]))
        self._hands = {arm: (
            self.DeclareAbstractInputPort(ports.arm_port(arm, "ee_pose_measured"),
                                          AbstractValue.Make(RigidTransform())),
            self.DeclareVectorInputPort(ports.arm_port(arm, "gripper_width_measured"), 1))
            for arm in self._open}
        self._arrivals = None
        if task.arrivals is not None:
            self._arrivals = self.DeclareAbstractState(AbstractValue.Make(()))
            self.DeclarePeriodicUnrestrictedUpdateEvent(ARRIVAL_PERIOD, 0.0, self._record_arrivals)
        self.DeclareVectorOutputPort("task_success", BasicVector(1), self._calc)

    def world_state(self, context) -> WorldState:
        poses = self._poses.Eval(context)
        velocities = self._velocities.Eval(context)
        arrivals = () if self._arrivals is None else context.get_abstract_state(
            self._arrivals).get_value()
        hands = {arm: HandState(tcp.Eval(context), float(width.Eval(context)[0]), self._open[arm])
                 for arm, (tcp, width) in self._hands.items()}
        first = next(iter(hands.values()))
        return WorldState(
            poses={n: poses[i] for n, i in self._bodies.items()},
            speeds={n: float(np.linalg.norm(velocities[i].translational()))
                    for n, i in self._bodies.items()},
            tcp=first.tcp, gripper_width=first.gripper_width,
            gripper_open_width=first.gripper_open_width, arrivals=arrivals, hands=hands)

    def _record_arrivals(self, context, state):
        seen = context.get_abstract_state(self._arrivals).get_value()
        new = self._task.arrivals(self.world_state(context)) - set(seen)
        if new:
            state.get_mutable_abstract_state(self._arrivals).set_value(seen + tuple(sorted(new)))
        return EventStatus.Succeeded()

    def _calc(self, context, output):
        output.SetAtIndex(0, 1.0 if self._task.success(self.world_state(context)) else 0.0)
