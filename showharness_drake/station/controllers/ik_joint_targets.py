"""Per-unit inverse kinematics for a position-controlled arm (the Piper).

Each new pose command is solved once with Drake's InverseKinematics, seeded
at the joint targets the arm holds, so the solution keeps the arm's
configuration; the joint targets then ramp to it (smoothstep over
`move_time`) for the joints' position servos, the plant's PD actuators.

Why not Drake's differential-IK integrator (it stuck at the tool-down wrist
singularity): docs/architecture.md, "Per-unit IK for the Piper".

The solve and the check of the joint line the ramp follows are the
interpreter's (station/unit_motion.py): no branch flip, the tool centre in
the workspace box all along the line, not only at its end.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from showharness_drake.station.unit_motion import UnitMotion


@dataclasses.dataclass(frozen=True)
class _Ramp:
    pose: RigidTransform | None     # the command the ramp leads to (None: none yet)
    q_from: np.ndarray
    q_to: np.ndarray
    t0: float

    def __deepcopy__(self, memo):
        return self   # immutable


def _smoothstep(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * (3.0 - 2.0 * s)


class IkJointTargets(LeafSystem):
    """Inputs ``X_desired`` (RigidTransform, the tool pose command) and
    ``arm_state`` [q; v]; output ``joint_positions``, the servos' targets."""

    def __init__(self, control_plant, motion: UnitMotion, move_time: float,
                 poll_period: float = 0.01):
        """`motion`: the arm's unit plan (station/safety_projection.arm_unit_motion:
        its joint limits and margin, self-collision model, workspace box and
        joint-step bound), the one the interpreter's reach check asks."""
        super().__init__()
        self._n = control_plant.num_positions()
        self._move_time = float(move_time)
        self._motion = motion
        self._pose = self.DeclareAbstractInputPort("X_desired", AbstractValue.Make(RigidTransform()))
        self._state_port = self.DeclareVectorInputPort("arm_state", 2 * self._n)
        initial = _Ramp(None, np.zeros(self._n), np.zeros(self._n), 0.0)
        self._ramp = self.DeclareAbstractState(AbstractValue.Make(initial))
        self.DeclareVectorOutputPort(
            "joint_positions", BasicVector(self._n), self._calc_targets,
            prerequisites_of_calc={self.time_ticket(), self.abstract_state_ticket(self._ramp)})
        self.DeclareInitializationUnrestrictedUpdateEvent(self._hold_where_it_is)
        self.DeclarePeriodicUnrestrictedUpdateEvent(poll_period, 0.0, self._follow)

    def _targets(self, ramp: _Ramp, t: float) -> np.ndarray:
        s = _smoothstep((t - ramp.t0) / self._move_time) if self._move_time > 0 else 1.0
        return ramp.q_from + s * (ramp.q_to - ramp.q_from)

    def _hold_where_it_is(self, context, state):
        q = np.array(self._state_port.Eval(context)[:self._n])
        state.get_mutable_abstract_state(self._ramp).set_value(_Ramp(None, q, q, context.get_time()))
        return EventStatus.Succeeded()

    def _follow(self, context, state):
        ramp: _Ramp = context.get_abstract_state(self._ramp).get_value()
        X = self._pose.Eval(context)
        if ramp.pose is not None and X.IsExactlyEqualTo(ramp.pose):
            return EventStatus.DidNothing()
        t = context.get_time()
        held = self._targets(ramp, t)
        q = self._motion.plan(X, held, ramp.q_to).q
        if q is None:
            # The interpreter's reach check blocks such units; a command that
            # slips through (it sees measured joints) keeps the last targets.
            q = ramp.q_to
        # A copy: the input's value lives in a cache entry that is overwritten in place.
        state.get_mutable_abstract_state(self._ramp).set_value(_Ramp(RigidTransform(X), held, q, t))
        return EventStatus.Succeeded()

    def _calc_targets(self, context, output):
        ramp = context.get_abstract_state(self._ramp).get_value()
        output.SetFromVector(self._targets(ramp, context.get_time()))
