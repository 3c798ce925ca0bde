"""The closed loop of one arm, as a small continuous Drake diagram to linearize
and simulate: the arm alone (a continuous MultibodyPlant, fingers welded, no
objects, no cameras), its controller stack built by the station's own builder
(station/controllers/builders.py), and a constant setpoint that holds the arm
at an operating point.

What each controller's loop contains, and what it leaves out, is stated in
`ClosedLoop.model` / `ClosedLoop.omitted`, so a report never claims more than
the linear model holds.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.plant import MultibodyPlant
from pydrake.solvers import Solve
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource, MatrixGain

from showharness_drake.scenario import ArmConfig, Scenario
from showharness_drake.station.arm_models import make_control_plant
from showharness_drake.station.controllers.builders import controller_stack
from showharness_drake.station.safety_projection import arm_unit_motion


@dataclasses.dataclass
class ClosedLoop:
    diagram: Diagram
    plant: MultibodyPlant          # the simulated arm inside `diagram`
    model: str                     # what the loop is, in words
    omitted: list[str]             # what the real station has that this loop leaves out


def tool_pose(plant: MultibodyPlant, tool_frame: str, q) -> RigidTransform:
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    return plant.GetFrameByName(tool_frame).CalcPoseInWorld(context)


def pose_vector(X: RigidTransform) -> np.ndarray:
    return np.concatenate([X.rotation().ToQuaternion().wxyz(), X.translation()])


def equilibrium_configuration(plant: MultibodyPlant, tool_frame: str, X_target: RigidTransform,
                              home) -> np.ndarray | None:
    """The joint vector that puts the tool exactly at X_target and is nearest
    home, or None. Nearest home matters for a redundant arm: there the
    impedance controller's null-space pull toward home vanishes (the cost's
    gradient lies in the range of J^T), so the point is a true equilibrium."""
    context = plant.CreateDefaultContext()
    ik = InverseKinematics(plant, context, with_joint_limits=True)
    q = ik.q()
    tool = plant.GetFrameByName(tool_frame)
    p = X_target.translation()
    ik.AddPositionConstraint(tool, np.zeros(3), plant.world_frame(), p, p)
    ik.AddOrientationConstraint(plant.world_frame(), X_target.rotation(), tool,
                                RotationMatrix(), 0.0)
    home = np.asarray(home, float)
    ik.prog().AddQuadraticErrorCost(np.eye(len(home)), home, q)
    ik.prog().SetInitialGuess(q, home)
    result = Solve(ik.prog())
    if not result.is_success():
        return None
    solution = result.GetSolution(q)
    X = tool_pose(plant, tool_frame, solution)
    if (np.linalg.norm(X.translation() - p) > 1e-5
            or abs(X.rotation().inverse().multiply(X_target.rotation()).ToAngleAxis().angle()) > 1e-4):
        return None
    return solution


def build_closed_loop(scenario: Scenario, arm: ArmConfig, q_op,
                      pose_command: RigidTransform | None = None) -> ClosedLoop:
    """The arm's loop holding the tool at the pose it has at q_op (v = 0 there).

    `pose_command`: the loop commanded to that pose instead, through the
    station's whole controller stack (the diff-IK integrator included), for
    simulating a unit; such a loop is not for linearizing."""
    stack = controller_stack(arm.controller)
    control_plant = make_control_plant(scenario, arm)
    builder = DiagramBuilder()
    plant = builder.AddSystem(make_control_plant(scenario, arm, shared=False))
    # Generalized forces -> the plant's actuation vector (actuator order).
    to_actuation = builder.AddSystem(MatrixGain(plant.MakeActuationMatrix().T))
    builder.Connect(to_actuation.get_output_port(), plant.get_actuation_input_port())
    q_op = np.asarray(q_op, float)
    omitted = ["contact and objects", "the gripper (fingers welded)",
               f"the station plant's discrete step ({scenario.plant_config.time_step:.4g} s)"]

    pose_stage = False
    if stack.pose_setpoint:
        # The pose stage only re-encodes the pose: the servo takes it as a vector.
        X_setpoint = (pose_command if pose_command is not None
                      else tool_pose(control_plant, arm.tcp_frame, q_op))
        setpoint, source = ConstantVectorSource(pose_vector(X_setpoint)), "constant pose setpoint"
    elif pose_command is None:
        # The IK stage (Drake's diff-IK integrator, a discrete C++ system, or
        # the per-unit IK of IkJointTargets, a solver call) has no AutoDiffXd
        # form: the loop takes its output, the joint targets, as the setpoint.
        omitted.append("the IK stage (DifferentialInverseKinematicsIntegrator, or IkJointTargets' "
                       "per-unit InverseKinematics: neither converts to AutoDiffXd; treated as a "
                       "pass-through of the IK target)")
        setpoint, source = ConstantVectorSource(q_op), "constant joint targets"
    else:
        pose_stage = True
        setpoint = ConstantValueSource(AbstractValue.Make(pose_command))
        source = f"{stack.pose_stage_text} for a constant pose command"
    # The station's own stack; a servo the station's plant runs implicitly
    # (IkJointTargets' joint PD) as the same law in explicit gains.
    control = stack.add(builder, arm, control_plant, plant.get_state_output_port(),
                        pose_stage=pose_stage, continuous=True,
                        unit_motion=functools.partial(arm_unit_motion, scenario, arm))
    builder.Connect(builder.AddSystem(setpoint).get_output_port(), control.command)
    builder.Connect(control.torque, to_actuation.get_input_port())
    omitted += stack.continuous_omits(arm.controller)
    model = f"continuous arm plant + {stack.servo_text(arm.controller)}, {source}"
    return ClosedLoop(builder.Build(), plant, model, omitted)
