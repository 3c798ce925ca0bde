"""One builder per arm controller config type (scenario.py), as Drake's
hardware_sim has one Apply*Config per driver type: the simulated station and
the analysis's closed loop add an arm's controller stack through
`controller_stack(config).add(...)` alone, so the two cannot build it apart.

A stack is two stages: the pose stage turns the tool pose command into the
servo's setpoint (a re-encoding for the impedance controller, an IK stage for
the others), and the servo turns that setpoint and the arm's state into arm
torques (a position-controlled arm's servo is the discrete plant's own PD
actuators: the stack then also hands back the joint targets they track).
The closed loop may leave the pose stage out and feed the servo's setpoint
directly (neither IK stage converts to AutoDiffXd, so a linearized loop has
none), and asks for the continuous form of a servo that is implicit in the
station's plant.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import Callable

import numpy as np
from pydrake.multibody.inverse_kinematics import (
    DifferentialInverseKinematicsIntegrator, DifferentialInverseKinematicsParameters)
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import PdControllerGains
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import DiagramBuilder, InputPort, OutputPort
from pydrake.systems.primitives import Adder, ConstantVectorSource, MatrixGain

from showharness_drake.scenario import ArmConfig, CartesianImpedance, DiffIkJointPd, IkJointTargets
from showharness_drake.station.controllers.cartesian_impedance import CartesianImpedanceController
from showharness_drake.station.controllers.ik_joint_targets import IkJointTargets as IkJointRamp
from showharness_drake.station.controllers.joint_pd import JointPdController
from showharness_drake.station.systems import PoseToVector


@dataclasses.dataclass
class ArmControl:
    """The ports a stack leaves its caller to wire."""
    torque: OutputPort                 # arm joint torques, in the control plant's velocity order
    # With the pose stage: the tool pose command (RigidTransform, abstract).
    # Without: the servo's own setpoint (vector: [qw qx qy qz x y z] for the
    # impedance controller, the joint targets otherwise).
    command: InputPort
    joint_targets: OutputPort | None = None   # for the plant's own PD actuators, else None


class ControllerStack(abc.ABC):
    """A config type's stack; `add` builds it into a diagram (below, per type)."""
    # Whether the servo's setpoint is the tool pose itself (then a linearized
    # loop is the whole stack: the pose stage only re-encodes the command).
    pose_setpoint = False
    pose_stage_text = ""   # what the pose stage hands the servo, in words

    @abc.abstractmethod
    def add(self, builder: DiagramBuilder, arm: ArmConfig, control_plant: MultibodyPlant,
            arm_state: OutputPort, *, pose_stage: bool = True, continuous: bool = False,
            unit_motion: Callable | None = None) -> ArmControl:
        """Add `arm`'s stack (systems named `<arm>.<stage>`) on its control
        plant, reading `arm_state` [q; v]. `pose_stage=False`: the caller
        feeds the servo's setpoint. `continuous`: for a continuous plant.
        `unit_motion`: makes the arm's unit plan (safety_projection.arm_unit_motion,
        the interpreter's reach check's), for a stack that plans per unit."""

    @abc.abstractmethod
    def servo_text(self, cfg) -> str:
        """The servo, in words (the analysis's reports say what its loop holds)."""

    def continuous_omits(self, cfg) -> list[str]:
        """What the continuous form leaves out of the station's servo."""
        return []

    def joint_servo_gains(self, cfg) -> list[PdControllerGains] | None:
        """The plant's implicit PD gains on the arm joints, in arm_joints
        order, where they are the arm's servo (a position-controlled arm)."""
        return None

    def ramp_time(self, cfg) -> float | None:
        """How long the pose stage ramps the joint targets to a unit's solution
        (None: it does not ramp)."""
        return None


class CartesianImpedanceStack(ControllerStack):
    """Pose -> vector, Cartesian impedance with gravity compensation -> torque."""
    pose_setpoint = True

    def servo_text(self, cfg) -> str:
        return "CartesianImpedanceController (the station's own AutoDiffXd-templated system)"

    def add(self, builder: DiagramBuilder, arm: ArmConfig, control_plant: MultibodyPlant,
            arm_state: OutputPort, *, pose_stage: bool = True, continuous: bool = False,
            unit_motion: Callable | None = None) -> ArmControl:
        cfg, name = arm.controller, arm.name
        controller = builder.AddNamedSystem(
            f"{name}.cartesian_impedance",
            CartesianImpedanceController(control_plant, arm.tcp_frame, cfg, arm.home))
        builder.Connect(arm_state, controller.GetInputPort("arm_state"))
        command = controller.GetInputPort("pose_desired")
        if pose_stage:
            to_vector = builder.AddNamedSystem(f"{name}.pose_to_vector", PoseToVector())
            builder.Connect(to_vector.get_output_port(), command)
            command = to_vector.get_input_port()
        return ArmControl(controller.GetOutputPort("arm_torque"), command)


class DiffIkJointPdStack(ControllerStack):
    """Drake's differential IK integrator -> joint PD with gravity compensation -> torque."""
    pose_stage_text = "the diff-IK integrator's joint targets"

    def servo_text(self, cfg) -> str:
        return "JointPdController with gravity compensation (the station's own system)"

    def add(self, builder: DiagramBuilder, arm: ArmConfig, control_plant: MultibodyPlant,
            arm_state: OutputPort, *, pose_stage: bool = True, continuous: bool = False,
            unit_motion: Callable | None = None) -> ArmControl:
        cfg, name = arm.controller, arm.name
        if pose_stage:
            ik = builder.AddNamedSystem(f"{name}.diff_ik", make_diff_ik(control_plant, arm))
            builder.Connect(arm_state, ik.GetInputPort("robot_state"))
        controller = builder.AddNamedSystem(
            f"{name}.joint_pd", JointPdController(control_plant, cfg.joint_kp, cfg.joint_kd))
        builder.Connect(arm_state, controller.GetInputPort("arm_state"))
        command = controller.GetInputPort("q_desired")
        if pose_stage:
            builder.Connect(ik.GetOutputPort("joint_positions"), command)
            command = ik.GetInputPort("X_AE_desired")
        return ArmControl(controller.GetOutputPort("arm_torque"), command)


class IkJointTargetsStack(ControllerStack):
    """Per-unit IK, joint targets ramped for the plant's own joint PD
    actuators, with the gravity feedforward on top."""
    pose_stage_text = "the per-unit IK's ramped joint targets"

    def servo_text(self, cfg) -> str:
        ff = "on" if cfg.gravity_feedforward else "off"
        return f"joint PD (the plant actuators' gains) + gravity feedforward ({ff})"

    def add(self, builder: DiagramBuilder, arm: ArmConfig, control_plant: MultibodyPlant,
            arm_state: OutputPort, *, pose_stage: bool = True, continuous: bool = False,
            unit_motion: Callable | None = None) -> ArmControl:
        """The per-unit IK plans with `unit_motion()`, the plan the
        interpreter's reach check makes, so what the check admits it executes.
        `continuous`: the PD as explicit gains (a continuous plant has no
        implicit actuators); otherwise the targets are the plant's."""
        cfg, name = arm.controller, arm.name
        command = targets = None
        if pose_stage:
            if unit_motion is None:
                raise ValueError(f"arm {name!r}: the per-unit IK stage needs the arm's unit plan "
                                 "(station/safety_projection.arm_unit_motion)")
            ik = builder.AddNamedSystem(f"{name}.ik_joint_targets", IkJointRamp(
                control_plant, unit_motion(), cfg.move_time))
            builder.Connect(arm_state, ik.GetInputPort("arm_state"))
            command, targets = ik.GetInputPort("X_desired"), ik.GetOutputPort("joint_positions")
        if continuous:
            # The same law as the actuators', Kp (q_d - q) - Kd v, explicit.
            n = control_plant.num_positions()
            kp, kd = np.asarray(cfg.joint_kp, float), np.asarray(cfg.joint_kd, float)
            pd = builder.AddNamedSystem(f"{name}.joint_pd",
                                        MatrixGain(-np.hstack([np.diag(kp), np.diag(kd)])))
            setpoint_gain = builder.AddNamedSystem(f"{name}.joint_pd_setpoint",
                                                   MatrixGain(np.diag(kp)))
            total = builder.AddNamedSystem(f"{name}.joint_pd_total", Adder(3, n))
        if cfg.gravity_feedforward:
            # The torque that holds the arm's weight, -tau_g(q), on top of the
            # position servos (they would sag by tau_g / kp), as the real arm's
            # drives do; Drake's C++ InverseDynamics computes it at every step.
            gravity = builder.AddNamedSystem(f"{name}.gravity_feedforward", InverseDynamics(
                control_plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
            builder.Connect(arm_state, gravity.get_input_port_estimated_state())
            torque = gravity.get_output_port_generalized_force()
        else:
            torque = builder.AddNamedSystem(f"{name}.no_feedforward", ConstantVectorSource(
                np.zeros(control_plant.num_velocities()))).get_output_port()
        if not continuous:
            return ArmControl(torque, command, targets)
        builder.Connect(arm_state, pd.get_input_port())
        builder.Connect(pd.get_output_port(), total.get_input_port(0))
        builder.Connect(setpoint_gain.get_output_port(), total.get_input_port(1))
        builder.Connect(torque, total.get_input_port(2))
        if targets is None:
            command = setpoint_gain.get_input_port()
        else:
            builder.Connect(targets, setpoint_gain.get_input_port())
        return ArmControl(total.get_output_port(), command)

    def joint_servo_gains(self, cfg) -> list[PdControllerGains] | None:
        # Implicit in the contact solver: stable at plant steps an explicit servo rings at.
        return [PdControllerGains(p=p, d=d) for p, d in zip(cfg.joint_kp, cfg.joint_kd)]

    def ramp_time(self, cfg) -> float | None:
        return cfg.move_time

    def continuous_omits(self, cfg) -> list[str]:
        return ["the PD's implicit (solver-side) integration and its effort limits "
                "(modelled as an explicit, unsaturated continuous PD)"]


_STACKS = {CartesianImpedance: CartesianImpedanceStack(), DiffIkJointPd: DiffIkJointPdStack(),
           IkJointTargets: IkJointTargetsStack()}


def controller_stack(cfg) -> ControllerStack:
    """The builder of a controller config's stack (the one dispatch on its type)."""
    try:
        return _STACKS[type(cfg)]
    except KeyError:
        raise TypeError(f"no controller stack for {type(cfg).__name__}") from None


def make_diff_ik(control_plant: MultibodyPlant, arm: ArmConfig):
    """Drake's differential IK integrator on the arm's control plant, within
    its joint position and velocity limits, pulled toward the home posture."""
    params = DifferentialInverseKinematicsParameters(
        control_plant.num_positions(), control_plant.num_velocities())
    params.set_nominal_joint_position(np.asarray(arm.home))
    params.set_joint_position_limits((control_plant.GetPositionLowerLimits(),
                                      control_plant.GetPositionUpperLimits()))
    vlim = control_plant.GetVelocityUpperLimits()
    params.set_joint_velocity_limits((-vlim, vlim))
    return DifferentialInverseKinematicsIntegrator(
        control_plant, control_plant.world_frame(), control_plant.GetFrameByName(arm.tcp_frame),
        arm.controller.time_step, params)
