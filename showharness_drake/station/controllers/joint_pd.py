"""Joint PD with gravity compensation: the back end of the diff-IK control path.

    tau = Kp (q_d - q) - Kd v - tau_g(q)

q_d comes from Drake's DifferentialInverseKinematicsIntegrator, which turns the
Cartesian setpoint into joint positions. Templated so it can be linearized.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector_, LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from showharness_drake.station.controllers.scalars import SCALAR_PAIRS, SCALARS


@TemplateSystem.define("JointPdController_", T_list=SCALARS, T_pairs=SCALAR_PAIRS)
def JointPdController_(T):

    class Impl(LeafSystem_[T]):
        """Inputs ``arm_state`` [q; v], ``q_desired``; output ``arm_torque``."""

        def _construct(self, plant, kp, kd, converter=None):
            LeafSystem_[T].__init__(self, converter=converter)
            self._plant = plant
            self._plant_context = plant.CreateDefaultContext()
            n = plant.num_positions()
            self._n = n
            self._kp = np.asarray(kp, dtype=float)
            self._kd = np.asarray(kd, dtype=float)
            if self._kp.shape != (n,) or self._kd.shape != (n,):
                raise ValueError(f"joint_kp and joint_kd need {n} values each")
            self.DeclareVectorInputPort("arm_state", BasicVector_[T](2 * n))
            self.DeclareVectorInputPort("q_desired", BasicVector_[T](n))
            self.DeclareVectorOutputPort("arm_torque", BasicVector_[T](n), self._calc_torque)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other._plant.ToScalarType[T](), other._kp, other._kd,
                            converter=converter)

        def _calc_torque(self, context, output):
            n = self._n
            x = self.get_input_port(0).Eval(context)
            q_d = self.get_input_port(1).Eval(context)
            self._plant.SetPositions(self._plant_context, x[:n])
            tau_g = self._plant.CalcGravityGeneralizedForces(self._plant_context)
            output.SetFromVector(self._kp * (q_d - x[:n]) - self._kd * x[n:] - tau_g)

    return Impl


JointPdController = JointPdController_[None]
