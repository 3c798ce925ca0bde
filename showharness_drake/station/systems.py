"""The simulated station's small LeafSystems: re-encodings of the plant's
signals into what the controllers, the port contract and the render scene
graph take."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import FramePoseVector
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import BasicVector, LeafSystem


class PoseToVector(LeafSystem):
    """RigidTransform -> [qw qx qy qz x y z], for the vector-valued controller."""

    def __init__(self):
        super().__init__()
        self.DeclareAbstractInputPort("pose", AbstractValue.Make(RigidTransform()))
        # Only the input: the default (all sources, time included) would
        # recompute it at every plant step.
        self.DeclareVectorOutputPort("vector", BasicVector(7), self._calc,
                                     prerequisites_of_calc={self.all_input_ports_ticket()})

    def _calc(self, context, output):
        X = self.get_input_port(0).Eval(context)
        output.SetFromVector(np.concatenate(
            [X.rotation().ToQuaternion().wxyz(), X.translation()]))


class FramePoseOutput(LeafSystem):
    """World pose of a fixed frame on a body, from the plant's body_poses."""

    def __init__(self, body_index, X_BF: RigidTransform):
        super().__init__()
        self._body_index = body_index
        self._X_BF = X_BF
        self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareAbstractOutputPort(
            "pose", lambda: AbstractValue.Make(RigidTransform()), self._calc)

    def _calc(self, context, output):
        poses = self.get_input_port(0).Eval(context)
        output.set_value(poses[int(self._body_index)] @ self._X_BF)


class PoseMirror(LeafSystem):
    """The plant's frame poses, re-keyed to the frame ids of the render scene graph."""

    def __init__(self, frame_map: dict):
        super().__init__()
        self._frame_map = dict(frame_map)
        self.DeclareAbstractInputPort("plant_poses", AbstractValue.Make(FramePoseVector()))
        self.DeclareAbstractOutputPort(
            "render_poses", lambda: AbstractValue.Make(FramePoseVector()), self._calc,
            prerequisites_of_calc={self.all_input_ports_ticket()})

    def _calc(self, context, output):
        poses = self.get_input_port(0).Eval(context)
        mirrored = output.get_mutable_value()
        mirrored.clear()
        for plant_id, render_id in self._frame_map.items():
            mirrored.set_value(render_id, poses.value(plant_id))


class WrenchEstimator(LeafSystem):
    """External wrench at the tool frame from the arm's joint contact torques:
    F = pinv(J^T) tau_contact. It is what a torque-sensing arm reports."""

    def __init__(self, control_plant: MultibodyPlant, tool_frame: str):
        super().__init__()
        self._kV = JacobianWrtVariable.kV
        self._plant = control_plant
        self._ctx = control_plant.CreateDefaultContext()
        self._frame = control_plant.GetFrameByName(tool_frame)
        n = control_plant.num_positions()
        self._n = n
        self.DeclareVectorInputPort("arm_state", BasicVector(2 * n))
        self.DeclareVectorInputPort("contact_torque", BasicVector(n))
        self.DeclareVectorOutputPort("wrench", BasicVector(6), self._calc)

    def _calc(self, context, output):
        x = self.get_input_port(0).Eval(context)
        tau = self.get_input_port(1).Eval(context)
        self._plant.SetPositions(self._ctx, x[:self._n])
        world = self._plant.world_frame()
        J = self._plant.CalcJacobianSpatialVelocity(
            self._ctx, self._kV, self._frame, np.zeros(3), world, world)
        output.SetFromVector(np.linalg.pinv(J.T, rcond=1e-3) @ tau)

