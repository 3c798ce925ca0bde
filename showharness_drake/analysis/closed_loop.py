"""The closed loop of one arm, as a small continuous Drake diagram to linearize
and simulate: the arm alone (a continuous MultibodyPlant, fingers welded, no
objects, no cameras), its controller from the scenario, and a constant
setpoint that holds the arm at an operating point.

What each controller's loop contains, and what it leaves out, is stated in
`ClosedLoop.model` / `ClosedLoop.omitted`, so a report never claims more than
the linear model holds.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.plant import MultibodyPlant
from pydrake.solvers import Solve
from pydrake.common.value import AbstractValue
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantValueSource, ConstantVectorSource, MatrixGain

from showharness_drake.scenario import (
    ArmConfig, CartesianImpedance, DiffIkJointPd, IkJointTargets, Scenario)
from showharness_drake.station import sim_station
from showharness_drake.station.controllers import (
    CartesianImpedanceController, JointPdController)
from showharness_drake.station.controllers.ik_joint_targets import IkJointTargets as IkJointRamp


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
    cfg = arm.controller
    control_plant = sim_station.make_control_plant(scenario, arm)
    builder = DiagramBuilder()
    plant = builder.AddSystem(sim_station.make_control_plant(scenario, arm, shared=False))
    # Generalized forces -> the plant's actuation vector (actuator order).
    to_actuation = builder.AddSystem(MatrixGain(plant.MakeActuationMatrix().T))
    builder.Connect(to_actuation.get_output_port(), plant.get_actuation_input_port())
    state = plant.get_state_output_port()
    q_op = np.asarray(q_op, float)
    n = plant.num_positions()
    omitted = ["contact and objects", "the gripper (fingers welded)",
               f"the station plant's discrete step ({scenario.plant_config.time_step:.4g} s)"]

    if isinstance(cfg, CartesianImpedance):
        controller = builder.AddSystem(
            CartesianImpedanceController(control_plant, arm.tcp_frame, cfg, arm.home))
        X_setpoint = (pose_command if pose_command is not None
                      else tool_pose(control_plant, arm.tcp_frame, q_op))
        setpoint = builder.AddSystem(ConstantVectorSource(pose_vector(X_setpoint)))
        builder.Connect(setpoint.get_output_port(), controller.GetInputPort("pose_desired"))
        builder.Connect(state, controller.GetInputPort("arm_state"))
        builder.Connect(controller.GetOutputPort("arm_torque"), to_actuation.get_input_port())
        model = ("continuous arm plant + CartesianImpedanceController (the station's own "
                 "AutoDiffXd-templated system), constant pose setpoint")
        return ClosedLoop(builder.Build(), plant, model, omitted)

    if pose_command is None:
        # The IK stage (Drake's diff-IK integrator, a discrete C++ system, or
        # the per-unit IK of IkJointTargets, a solver call) has no AutoDiffXd
        # form: the loop takes its output, the joint targets, as the setpoint.
        omitted.append("the IK stage (DifferentialInverseKinematicsIntegrator, or IkJointTargets' "
                       "per-unit InverseKinematics: neither converts to AutoDiffXd; treated as a "
                       "pass-through of the IK target)")
        setpoint = builder.AddSystem(ConstantVectorSource(q_op))
        targets = setpoint.get_output_port()
        source = "constant joint targets"
    elif isinstance(cfg, IkJointTargets):
        ik = builder.AddSystem(IkJointRamp(control_plant, arm.tcp_frame, arm.home, cfg.move_time,
                                             arm.embodiment))
        setpoint = builder.AddSystem(ConstantValueSource(AbstractValue.Make(pose_command)))
        builder.Connect(setpoint.get_output_port(), ik.GetInputPort("X_desired"))
        builder.Connect(state, ik.GetInputPort("arm_state"))
        targets = ik.GetOutputPort("joint_positions")
        source = "the per-unit IK's ramped joint targets for a constant pose command"
    else:
        ik = builder.AddSystem(sim_station.make_diff_ik(control_plant, arm.tcp_frame, cfg, arm))
        setpoint = builder.AddSystem(ConstantValueSource(AbstractValue.Make(pose_command)))
        builder.Connect(setpoint.get_output_port(), ik.GetInputPort("X_AE_desired"))
        builder.Connect(state, ik.GetInputPort("robot_state"))
        targets = ik.GetOutputPort("joint_positions")
        source = "the diff-IK integrator's joint targets for a constant pose command"
    if isinstance(cfg, DiffIkJointPd):
        controller = builder.AddSystem(JointPdController(control_plant, cfg.joint_kp, cfg.joint_kd))
        builder.Connect(targets, controller.GetInputPort("q_desired"))
        builder.Connect(state, controller.GetInputPort("arm_state"))
        builder.Connect(controller.GetOutputPort("arm_torque"), to_actuation.get_input_port())
        model = ("continuous arm plant + JointPdController with gravity compensation (the "
                 f"station's own system), {source}")
        return ClosedLoop(builder.Build(), plant, model, omitted)

    if not isinstance(cfg, IkJointTargets):
        raise TypeError(f"no closed-loop model for controller {type(cfg).__name__}")
    # The station runs the PD as the discrete plant's implicit actuators, which
    # a continuous plant has not: here the same law, Kp (q_d - q) - Kd v, as
    # explicit gains, plus the station's gravity feedforward (InverseDynamics).
    omitted.append("the PD's implicit (solver-side) integration and its effort limits "
                   "(modelled as an explicit, unsaturated continuous PD)")
    kp, kd = np.asarray(cfg.joint_kp, float), np.asarray(cfg.joint_kd, float)
    pd = builder.AddSystem(MatrixGain(-np.hstack([np.diag(kp), np.diag(kd)])))
    setpoint_gain = builder.AddSystem(MatrixGain(np.diag(kp)))
    total = builder.AddSystem(Adder(3, n))
    if cfg.gravity_feedforward:
        gravity = builder.AddSystem(InverseDynamics(
            control_plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
        builder.Connect(state, gravity.get_input_port_estimated_state())
        feedforward = gravity.get_output_port_generalized_force()
    else:
        feedforward = builder.AddSystem(ConstantVectorSource(np.zeros(n))).get_output_port()
    builder.Connect(state, pd.get_input_port())
    builder.Connect(targets, setpoint_gain.get_input_port())
    builder.Connect(pd.get_output_port(), total.get_input_port(0))
    builder.Connect(setpoint_gain.get_output_port(), total.get_input_port(1))
    builder.Connect(feedforward, total.get_input_port(2))
    builder.Connect(total.get_output_port(), to_actuation.get_input_port())
    ff = "on" if cfg.gravity_feedforward else "off"
    model = (f"continuous arm plant + joint PD (the plant actuators' gains) + "
             f"gravity feedforward ({ff}), {source}")
    return ClosedLoop(builder.Build(), plant, model, omitted)
