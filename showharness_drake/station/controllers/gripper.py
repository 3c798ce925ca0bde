"""Force-limited width control for a two-finger parallel gripper.

The width w = q1 + q2 (each finger's joint opens positively) servos to the
commanded width with a force that saturates at the grasp force limit, so a
GRASP on an object squeezes it with at most that force instead of crushing it.
A second, stiffer loop keeps the fingers symmetric (q1 = q2), as the Franka
hand's mechanical coupling does; closing on an off-centre object therefore
pulls it to the centre.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import max as dmax
from pydrake.math import min as dmin
from pydrake.systems.framework import BasicVector_, LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from showharness_drake.station.controllers.scalars import SCALAR_PAIRS, SCALARS


@TemplateSystem.define("GripperWidthController_", T_list=SCALARS, T_pairs=SCALAR_PAIRS)
def GripperWidthController_(T):

    class Impl(LeafSystem_[T]):
        """Inputs ``finger_state`` [q1 q2 v1 v2] and ``width_desired`` [w];
        output ``finger_force`` [f1 f2] (N, positive opens)."""

        def _construct(self, kp, kd, force_limit, centering_kp=800.0, centering_kd=8.0,
                       converter=None):
            LeafSystem_[T].__init__(self, converter=converter)
            self._gains = (float(kp), float(kd), float(force_limit),
                           float(centering_kp), float(centering_kd))
            self.DeclareVectorInputPort("finger_state", BasicVector_[T](4))
            self.DeclareVectorInputPort("width_desired", BasicVector_[T](1))
            self.DeclareVectorOutputPort("finger_force", BasicVector_[T](2), self._calc_force)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, *other._gains, converter=converter)

        def _calc_force(self, context, output):
            kp, kd, limit, ckp, ckd = self._gains
            q1, q2, v1, v2 = self.get_input_port(0).Eval(context)
            w_d = self.get_input_port(1).Eval(context)[0]
            f = kp * (w_d - (q1 + q2)) - kd * (v1 + v2)
            f = dmin(dmax(f, -limit), limit)  # works for double and AutoDiffXd
            c = -ckp * (q1 - q2) - ckd * (v1 - v2)
            output.SetFromVector(np.array([f + c, f - c]))

    return Impl


GripperWidthController = GripperWidthController_[None]
