"""Cartesian impedance control with gravity compensation (operational-space form).

    tau = J^T Lambda (Kp e - Kd V) - tau_g(q) + N^T (Kn (q_home - q) - Dn v)

e is the 6-vector pose error of the tool frame (rotation as 2 * the vector part
of the error quaternion, position as p_d - p), V its spatial velocity, Lambda
the task-space inertia (J M^-1 J^T)^-1, so the error obeys a decoupled
second-order system with natural frequency w and damping ratio zeta in every
direction: Kp = w^2, Kd = 2 zeta w. N is the dynamically consistent null-space
projector; the null-space term holds the elbow near the home posture.

Drake has no Cartesian impedance controller; this one is templated on the
scalar type (only arithmetic and pydrake.math.inv), so it can be linearized.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import inv
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import BasicVector_, LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from showharness_drake.station.controllers.scalars import SCALAR_PAIRS, SCALARS


def quaternion_error(q_desired, q_actual):
    """2 * vec(q_d * conj(q)), with the sign chosen for the short way round.

    Quaternions are (w, x, y, z). For small errors this is the rotation vector
    that takes the actual orientation onto the desired one, in the world frame.
    """
    w1, x1, y1, z1 = q_desired
    w2, x2, y2, z2 = q_actual[0], -q_actual[1], -q_actual[2], -q_actual[3]
    w = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    x = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
    y = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
    z = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
    sign = 1.0 if w >= 0 else -1.0
    return np.array([2 * sign * x, 2 * sign * y, 2 * sign * z])


@TemplateSystem.define("CartesianImpedanceController_", T_list=SCALARS, T_pairs=SCALAR_PAIRS)
def CartesianImpedanceController_(T):

    class Impl(LeafSystem_[T]):
        """Inputs: ``arm_state`` [q; v] of the arm, ``pose_desired``
        [qw qx qy qz x y z] of the tool frame in the world. Output: ``arm_torque``.

        `plant` is the arm's control plant (arm joints only, see
        station.control_plant), `tool_frame` a frame name in it.
        """

        def _construct(self, plant, tool_frame: str, config, home, converter=None):
            LeafSystem_[T].__init__(self, converter=converter)
            self._plant = plant
            self._plant_context = plant.CreateDefaultContext()
            self._frame = plant.GetFrameByName(tool_frame)
            self._tool_frame_name = tool_frame
            self._config = config
            self._home = np.asarray(home, dtype=float)
            n = plant.num_positions()
            self._n = n
            self._origin = np.zeros(3)
            wt, wr, zeta = (config.translational_frequency, config.rotational_frequency,
                            config.damping_ratio)
            self._kp = np.array([wr**2] * 3 + [wt**2] * 3)
            self._kd = np.array([2 * zeta * wr] * 3 + [2 * zeta * wt] * 3)
            self.DeclareVectorInputPort("arm_state", BasicVector_[T](2 * n))
            self.DeclareVectorInputPort("pose_desired", BasicVector_[T](7))
            self.DeclareVectorOutputPort("arm_torque", BasicVector_[T](n), self._calc_torque)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other._plant.ToScalarType[T](), other._tool_frame_name,
                            other._config, other._home, converter=converter)

        def _calc_torque(self, context, output):
            plant, ctx, n = self._plant, self._plant_context, self._n
            x = self.get_input_port(0).Eval(context)
            pose = self.get_input_port(1).Eval(context)
            q, v = x[:n], x[n:]
            plant.SetPositionsAndVelocities(ctx, x)
            world = plant.world_frame()
            X = self._frame.CalcPoseInWorld(ctx)
            J = plant.CalcJacobianSpatialVelocity(
                ctx, JacobianWrtVariable.kV, self._frame, self._origin, world, world)
            M = plant.CalcMassMatrix(ctx)
            tau_g = plant.CalcGravityGeneralizedForces(ctx)

            q_actual = X.rotation().ToQuaternion().wxyz()
            e = np.concatenate([quaternion_error(pose[:4], q_actual),
                                pose[4:] - X.translation()])
            JM_inv = J @ inv(M)
            Lambda = inv(JM_inv @ J.T)
            tau_0 = (self._config.nullspace_stiffness * (self._home - q)
                     - self._config.nullspace_damping * v)
            # J^T Lambda (Kp e - Kd V) + N^T tau_0 with the dynamically consistent
            # null-space projector N^T = I - J^T Lambda J M^-1, in fewer products.
            wrench = Lambda @ (self._kp * e - self._kd * (J @ v) - JM_inv @ tau_0)
            output.SetFromVector(J.T @ wrench + tau_0 - tau_g)

    return Impl


CartesianImpedanceController = CartesianImpedanceController_[None]
