"""Builds the simulated station Diagram from a Scenario.

MultibodyPlant + SceneGraph from the scenario's model directives, one
controller stack per arm (Cartesian impedance, or differential IK + joint PD,
plus the force-limited gripper), RgbdSensors for the cameras, and the port
contract of station/ports.py as the Diagram's exported ports.
"""

from __future__ import annotations

import dataclasses
import functools
import logging

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    AddContactMaterial, AddRigidHydroelasticProperties, FramePoseVector, GeometryFrame,
    GeometryInstance, HalfSpace, MeshcatVisualizer, PerceptionProperties,
    ProximityProperties, Role, SceneGraph)
from pydrake.math import RigidTransform
from pydrake.multibody.inverse_kinematics import (
    DifferentialInverseKinematicsIntegrator, DifferentialInverseKinematicsParameters)
from pydrake.multibody.parsing import ModelDirectives, Parser, ProcessModelDirectives
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlant
from pydrake.multibody.tree import BodyIndex, JacobianWrtVariable, PdControllerGains
from pydrake.systems.framework import BasicVector, Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.primitives import ConstantVectorSource, MatrixGain, Multiplexer
from pydrake.systems.sensors import RgbdSensor

from showharness_drake.paths import MODELS_DIR
from showharness_drake.scenario import (
    ArmConfig, CartesianImpedance, DiffIkJointPd, IkJointTargets as IkJointTargetsConfig, Scenario, SupportSurface)
from showharness_drake.station import ports
from showharness_drake.station.controllers import CartesianImpedanceController, JointPdController
from showharness_drake.station.controllers.ik_joint_targets import IkJointTargets
from showharness_drake.station.self_collision import ArmCollisionModel, arm_collision_model
from showharness_drake.station.renderers import RendererUnavailable, make_render_engine

RENDERER_NAME = "default"


class StationBuildError(RuntimeError):
    pass


def make_parser(plant: MultibodyPlant) -> Parser:
    parser = Parser(plant)
    parser.package_map().AddPackageXml(str(MODELS_DIR / "package.xml"))
    return parser


def _arm_model_directive(scenario: Scenario, arm: ArmConfig):
    for d in scenario.directives:
        if d.add_model and d.add_model.name == arm.model_instance:
            return d.add_model
    raise StationBuildError(
        f"arm {arm.name!r}: no add_model directive named {arm.model_instance!r}")


def arm_base_weld(scenario: Scenario, arm: ArmConfig):
    """The directive that welds the arm's base: where the arm stands (a
    hardware driver places its kinematics there too)."""
    for d in scenario.directives:
        if d.add_weld and d.add_weld.child.startswith(arm.model_instance + "::"):
            return d.add_weld
    raise StationBuildError(f"arm {arm.name!r}: no add_weld directive fixes its base")


def make_control_plant(scenario: Scenario, arm: ArmConfig, *, shared: bool = True) -> MultibodyPlant:
    """A continuous plant of the arm alone (fingers welded open): the model the
    controllers compute kinematics, inertia and gravity from. Finalized and
    never changed, so every station of a process with the same arm shares one
    (each controller keeps its own context): parsing the arm again cost about
    a quarter of building a station. `shared=False`: a new copy, for a
    diagram that takes ownership of it (the analysis's closed loop)."""
    model = _arm_model_directive(scenario, arm)
    weld = arm_base_weld(scenario, arm)
    if weld.parent != "world":
        raise StationBuildError(f"arm {arm.name!r}: the base must be welded to world")
    X_PC = weld.X_PC.GetDeterministicValue() if weld.X_PC else RigidTransform()
    build = _control_plant if shared else _control_plant.__wrapped__
    return build(model.file, weld.child.split("::", 1)[1], tuple(X_PC.GetAsMatrix4().ravel()),
                 arm.name, tuple(arm.arm_joints), tuple(arm.finger_joints))


def make_collision_model(scenario: Scenario, arm: ArmConfig) -> ArmCollisionModel:
    """The arm alone with its collision geometry and its self-collision
    filter lifted, placed as the scenario places it: what the reach check
    and the per-unit IK keep the arm clear of itself with (shared)."""
    model = _arm_model_directive(scenario, arm)
    weld = arm_base_weld(scenario, arm)
    X_PC = weld.X_PC.GetDeterministicValue() if weld.X_PC else RigidTransform()
    return arm_collision_model(model.file, weld.child.split("::", 1)[1],
                               tuple(X_PC.GetAsMatrix4().ravel()), tuple(arm.finger_joints))


def control_plant_at_origin(file: str, base_frame: str, arm_joints, finger_joints) -> MultibodyPlant:
    """The same control plant for a model file with its base at the world
    origin (the shared copy), for checks of one robot outside a scenario."""
    return _control_plant(file, base_frame, tuple(np.eye(4).ravel()), base_frame,
                          tuple(arm_joints), tuple(finger_joints))


@functools.lru_cache(maxsize=8)
def _control_plant(file: str, base_frame: str, X_PC: tuple, arm_name: str,
                   arm_joints: tuple, finger_joints: tuple) -> MultibodyPlant:
    plant = MultibodyPlant(time_step=0.0)
    parser = make_parser(plant)
    parser.SetAutoRenaming(True)
    (instance,) = parser.AddModels(url=file) if "://" in file else parser.AddModels(file)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(base_frame, instance),
                     RigidTransform(np.reshape(X_PC, (4, 4))))
    for name in finger_joints:
        joint = plant.GetJointByName(name, instance)
        parent, child = joint.frame_on_parent(), joint.frame_on_child()
        for index in plant.GetJointActuatorIndices():  # per-instance lists need Finalize
            actuator = plant.get_joint_actuator(index)
            if actuator.joint().name() == name:
                plant.RemoveJointActuator(actuator)
        plant.RemoveJoint(joint)
        plant.WeldFrames(parent, child, RigidTransform())
    plant.Finalize()
    if plant.num_positions() != len(arm_joints):
        raise StationBuildError(
            f"arm {arm_name!r}: control plant has {plant.num_positions()} positions, "
            f"expected {len(arm_joints)} arm joints")
    return plant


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


@dataclasses.dataclass
class ArmHandles:
    config: ArmConfig
    instance: object
    control_plant: MultibodyPlant
    arm_q_indices: list[int]     # into the plant's full position vector
    finger_q_indices: list[int]


@dataclasses.dataclass
class SimStation:
    diagram: Diagram
    plant: MultibodyPlant
    scene_graph: SceneGraph
    render_scene_graph: SceneGraph
    scenario: Scenario
    arms: dict[str, ArmHandles]
    camera_names: list[str]
    renderer: str          # the engine drawing the cameras: "vtk" or "gl"

    def plant_context(self, root_context):
        return self.plant.GetMyMutableContextFromRoot(root_context)

    def body_indices(self) -> dict[str, int]:
        """Model-scoped body names ('block::block') -> BodyIndex, for body_poses."""
        out = {}
        for i in range(self.plant.num_bodies()):
            body = self.plant.get_body(BodyIndex(i))
            instance_name = self.plant.GetModelInstanceName(body.model_instance())
            out[f"{instance_name}::{body.name()}"] = i
        return out

    def set_arm_home(self, root_context, arm: str, opening: float | None = None):
        handles = self.arms[arm]
        ctx = self.plant_context(root_context)
        q = self.plant.GetPositions(ctx)
        q[handles.arm_q_indices] = handles.config.home
        width = handles.config.embodiment.gripper_open_width if opening is None else opening
        q[handles.finger_q_indices] = width / 2
        self.plant.SetPositions(ctx, q)


def build_sim_station(scenario: Scenario, meshcat=None) -> SimStation:
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(scenario.plant_config, builder)
    try:
        ProcessModelDirectives(ModelDirectives(directives=scenario.directives), plant,
                               make_parser(plant))
    except Exception as e:
        raise StationBuildError(f"scenario.directives: {e}") from None
    if scenario.support_surface is not None:
        add_support_surface(plant, scenario.support_surface)
    for index, arm in enumerate(scenario.arms):
        set_actuator_gains(plant, arm, index)
    plant.Finalize()
    render_scene_graph, frame_map = _add_render_scene_graph(builder, plant, scene_graph)
    try:
        engine, renderer = make_render_engine(scenario.renderer, scenario.render_engine)
    except RendererUnavailable as e:
        raise StationBuildError(f"scenario.renderer: {e}") from None
    render_scene_graph.AddRenderer(RENDERER_NAME, engine)

    arms = {}
    for arm in scenario.arms:
        arms[arm.name] = _add_arm(builder, scenario, plant, arm)
    for camera in scenario.cameras:
        _add_camera(builder, plant, render_scene_graph, frame_map, camera)

    builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")
    builder.ExportOutput(plant.get_body_spatial_velocities_output_port(), "body_spatial_velocities")
    builder.ExportOutput(plant.get_contact_results_output_port(), "contact_results")
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")
    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)

    diagram = builder.Build()
    diagram.set_name("sim_station")
    station = SimStation(diagram, plant, scene_graph, render_scene_graph, scenario, arms,
                         [c.name for c in scenario.cameras], renderer)
    ports.check_station_ports(diagram, list(arms), station.camera_names, hardware=False)
    return station


def add_support_surface(plant: MultibodyPlant, surface: SupportSurface) -> None:
    """The table top's contact: a rigid half-space on the world body (before Finalize)."""
    properties = ProximityProperties()
    AddRigidHydroelasticProperties(properties)
    AddContactMaterial(dissipation=surface.hunt_crossley_dissipation,
                       friction=CoulombFriction(surface.friction, surface.friction),
                       properties=properties)
    plant.RegisterCollisionGeometry(
        plant.world_body(), RigidTransform([0.0, 0.0, surface.height]), HalfSpace(),
        "support_surface", properties)
    drake_log = logging.getLogger("drake")
    if not any(isinstance(f, _NoDeformableHalfSpaceWarning) for f in drake_log.filters):
        drake_log.addFilter(_NoDeformableHalfSpaceWarning())


class _NoDeformableHalfSpaceWarning(logging.Filter):
    """SceneGraph warns, at a process's first context with a rigid half-space,
    that deformable bodies would not touch it. These stations have no
    deformable bodies; the rest of Drake's log stays."""

    def filter(self, record) -> bool:
        return "half spaces are not currently supported for deformable" not in record.getMessage()


def set_actuator_gains(plant: MultibodyPlant, arm: ArmConfig, scenario_index: int) -> None:
    """The gripper (and a position-controlled arm's joints, see below) as the
    plant's own implicit PD actuators: width w = q1 + q2
    servoed with force kp (w_d - w) - kd dw/dt per finger, saturated at the grasp
    force limit, and the fingers coupled (q1 = q2) as a parallel gripper's
    mechanism couples them, so closing on an off-centre object centres it.
    Implicit in the contact solver, it stays stable at plant steps where an
    explicit servo this stiff rings."""
    try:
        instance = plant.GetModelInstanceByName(arm.model_instance)
        first, second = (plant.GetJointByName(j, instance) for j in arm.finger_joints)
    except (RuntimeError, ValueError) as e:
        raise StationBuildError(f"arm {arm.name!r} fingers: {e}") from None
    # The hand's model says how far it opens; a wider command could never settle.
    widest = float(first.position_upper_limits()[0] + second.position_upper_limits()[0])
    if arm.embodiment.gripper_open_width > widest + 1e-9:
        raise StationBuildError(
            f"scenario.arms[{scenario_index}].embodiment.gripper_open_width: "
            f"{arm.embodiment.gripper_open_width} m is wider "
            f"than the hand opens ({widest:.4g} m, the finger joints' upper limits)")
    plant.AddCouplerConstraint(first, second, gear_ratio=1.0)
    cfg = arm.gripper
    # Per finger, q_i = w / 2: gains on the width double on each finger.
    gains = PdControllerGains(p=2 * cfg.kp, d=2 * cfg.kd)
    for index in plant.GetJointActuatorIndices():  # per-instance lists need Finalize
        actuator = plant.get_joint_actuator(index)
        if actuator.model_instance() != instance:
            continue
        if actuator.joint().name() in arm.finger_joints:
            actuator.set_controller_gains(gains)
            actuator.set_effort_limit(cfg.force_limit)
        elif isinstance(arm.controller, IkJointTargetsConfig) and actuator.joint().name() in arm.arm_joints:
            # A position-controlled arm: the plant's implicit joint PD tracks
            # the streamed targets (stable at plant steps an explicit servo rings at).
            row = arm.arm_joints.index(actuator.joint().name())
            actuator.set_controller_gains(PdControllerGains(
                p=arm.controller.joint_kp[row], d=arm.controller.joint_kd[row]))


def _position_indices(plant, instance, joint_names) -> list[int]:
    out = []
    for name in joint_names:
        try:
            joint = plant.GetJointByName(name, instance)
        except RuntimeError as e:
            raise StationBuildError(f"arm joint {name!r}: {e}") from None
        out.append(joint.position_start())
    return out


def _selector(rows: list[int], size: int) -> np.ndarray:
    S = np.zeros((len(rows), size))
    S[np.arange(len(rows)), rows] = 1.0
    return S


def _add_arm(builder, scenario: Scenario, plant: MultibodyPlant, arm: ArmConfig) -> ArmHandles:
    name = arm.name
    try:
        instance = plant.GetModelInstanceByName(arm.model_instance)
    except RuntimeError:
        raise StationBuildError(f"arm {name!r}: no model instance {arm.model_instance!r}") from None
    control_plant = make_control_plant(scenario, arm)
    arm_q = _position_indices(plant, instance, arm.arm_joints)
    finger_q = _position_indices(plant, instance, arm.finger_joints)
    nq, nv = plant.num_positions(), plant.num_velocities()
    # Positions and velocities of the full plant; per-instance ports would do
    # too, but the full state keeps the selection independent of model order.
    vel = [plant.GetJointByName(j, instance).velocity_start() + nq for j in arm.arm_joints]
    fvel = [plant.GetJointByName(j, instance).velocity_start() + nq for j in arm.finger_joints]
    state_port = plant.get_state_output_port()
    arm_state = builder.AddNamedSystem(f"{name}.arm_state", MatrixGain(_selector(arm_q + vel, nq + nv)))
    finger_state = builder.AddNamedSystem(
        f"{name}.finger_state", MatrixGain(_selector(finger_q + fvel, nq + nv)))
    builder.Connect(state_port, arm_state.get_input_port())
    builder.Connect(state_port, finger_state.get_input_port())

    tool = arm.tcp_frame
    cfg = arm.controller
    if isinstance(cfg, CartesianImpedance):
        controller = builder.AddNamedSystem(
            f"{name}.cartesian_impedance",
            CartesianImpedanceController(control_plant, tool, cfg, arm.home))
        to_vector = builder.AddNamedSystem(f"{name}.pose_to_vector", PoseToVector())
        builder.Connect(to_vector.get_output_port(), controller.GetInputPort("pose_desired"))
        builder.ExportInput(to_vector.get_input_port(), ports.arm_port(name, "ee_pose_command"))
        joint_targets = None
    elif isinstance(cfg, DiffIkJointPd):
        ik = builder.AddNamedSystem(f"{name}.diff_ik", make_diff_ik(control_plant, tool, cfg, arm))
        builder.Connect(arm_state.get_output_port(), ik.GetInputPort("robot_state"))
        builder.ExportInput(ik.GetInputPort("X_AE_desired"), ports.arm_port(name, "ee_pose_command"))
        controller = builder.AddNamedSystem(
            f"{name}.joint_pd", JointPdController(control_plant, cfg.joint_kp, cfg.joint_kd))
        builder.Connect(ik.GetOutputPort("joint_positions"), controller.GetInputPort("q_desired"))
        joint_targets = None   # the torque controller tracks them
    else:
        ik = builder.AddNamedSystem(f"{name}.ik_joint_targets", IkJointTargets(
            control_plant, tool, arm.home, cfg.move_time, arm.embodiment,
            collision_model=make_collision_model(scenario, arm)))
        builder.Connect(arm_state.get_output_port(), ik.GetInputPort("arm_state"))
        builder.ExportInput(ik.GetInputPort("X_desired"), ports.arm_port(name, "ee_pose_command"))
        joint_targets = ik.GetOutputPort("joint_positions")
        controller = None
    if controller is not None:
        torque = controller.GetOutputPort("arm_torque")
        builder.Connect(arm_state.get_output_port(), controller.GetInputPort("arm_state"))
    elif cfg.gravity_feedforward:
        # The torque that holds the arm's weight, -tau_g(q), on top of the
        # position servos (they would sag by tau_g / kp), as the real arm's
        # drives do; Drake's C++ InverseDynamics computes it at every step.
        gravity = builder.AddNamedSystem(f"{name}.gravity_feedforward", InverseDynamics(
            control_plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
        builder.Connect(arm_state.get_output_port(), gravity.get_input_port_estimated_state())
        torque = gravity.get_output_port_generalized_force()
    else:
        torque = builder.AddNamedSystem(f"{name}.no_feedforward", ConstantVectorSource(
            np.zeros(control_plant.num_velocities()))).get_output_port()

    # Rows of the instance's actuators (actuation and desired-state order).
    actuator_row = {plant.get_joint_actuator(index).joint().name(): row
                    for row, index in enumerate(plant.GetJointActuatorIndices(instance))}
    for joint in arm.arm_joints + arm.finger_joints:
        if joint not in actuator_row:
            raise StationBuildError(f"arm {name!r}: joint {joint!r} has no actuator")
    nu = len(actuator_row)
    # Arm torques -> the actuation vector; the fingers' PD actuators get no feedforward.
    B = np.zeros((nu, len(arm.arm_joints)))
    for col, joint in enumerate(arm.arm_joints):
        B[actuator_row[joint], col] = 1.0
    to_actuation = builder.AddNamedSystem(f"{name}.actuation", MatrixGain(B))
    builder.Connect(torque, to_actuation.get_input_port())
    builder.Connect(to_actuation.get_output_port(), plant.get_actuation_input_port(instance))
    # Width command (and, for a position-controlled arm, the joint targets) ->
    # the desired state [q_d; v_d = 0] of the instance's PD actuators: each
    # finger at half the width. Entries of actuators without PD gains are unread.
    n_arm = len(arm.arm_joints) if joint_targets is not None else 0
    D = np.zeros((2 * nu, n_arm + 1))
    for col in range(n_arm):
        D[actuator_row[arm.arm_joints[col]], col] = 1.0
    for joint in arm.finger_joints:
        D[actuator_row[joint], n_arm] = 0.5
    desired = builder.AddNamedSystem(f"{name}.desired_state", MatrixGain(D))
    builder.Connect(desired.get_output_port(), plant.get_desired_state_input_port(instance))
    if joint_targets is None:
        builder.ExportInput(desired.get_input_port(), ports.arm_port(name, "gripper_command"))
    else:
        mux = builder.AddNamedSystem(f"{name}.targets", Multiplexer([n_arm, 1]))
        builder.Connect(joint_targets, mux.get_input_port(0))
        builder.Connect(mux.get_output_port(), desired.get_input_port())
        builder.ExportInput(mux.get_input_port(1), ports.arm_port(name, "gripper_command"))

    # Measured signals.
    tcp = plant.GetFrameByName(tool, instance)
    pose = builder.AddNamedSystem(f"{name}.tcp_pose", FramePoseOutput(
        tcp.body().index(), tcp.GetFixedPoseInBodyFrame()))
    builder.Connect(plant.get_body_poses_output_port(), pose.get_input_port())
    builder.ExportOutput(pose.get_output_port(), ports.arm_port(name, "ee_pose_measured"))
    builder.ExportOutput(arm_state.get_output_port(), ports.arm_port(name, "joint_state_measured"))
    width = builder.AddNamedSystem(f"{name}.gripper_width", MatrixGain(np.array([[1.0, 1.0, 0, 0]])))
    builder.Connect(finger_state.get_output_port(), width.get_input_port())
    builder.ExportOutput(width.get_output_port(), ports.arm_port(name, "gripper_width_measured"))

    # The instance's contact-force port is ordered like its velocities.
    instance_v = list(plant.GetVelocitiesFromArray(instance, np.arange(nv, dtype=float)))
    local = [instance_v.index(plant.GetJointByName(j, instance).velocity_start())
             for j in arm.arm_joints]
    contact_arm = builder.AddNamedSystem(
        f"{name}.contact_torque", MatrixGain(_selector(local, len(instance_v))))
    builder.Connect(plant.get_generalized_contact_forces_output_port(instance),
                    contact_arm.get_input_port())
    wrench = builder.AddNamedSystem(f"{name}.wrench_estimator", WrenchEstimator(control_plant, tool))
    builder.Connect(arm_state.get_output_port(), wrench.GetInputPort("arm_state"))
    builder.Connect(contact_arm.get_output_port(), wrench.GetInputPort("contact_torque"))
    builder.ExportOutput(wrench.get_output_port(), ports.arm_port(name, "wrench_estimated"))
    return ArmHandles(arm, instance, control_plant, arm_q, finger_q)


def make_diff_ik(control_plant: MultibodyPlant, tool: str, cfg, arm: ArmConfig):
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
        control_plant, control_plant.world_frame(), control_plant.GetFrameByName(tool),
        cfg.time_step, params)


def _add_render_scene_graph(builder, plant, scene_graph):
    """A second SceneGraph with only the perception geometry, for the cameras.

    A SceneGraph with a render engine moves every visual in the engine each
    time its poses update, and the plant's scene graph updates at every step
    for contact: with VTK that was a quarter of a 4 ms step. This one updates
    only when a camera renders. Returns it and plant frame id -> its frame id."""
    render_sg = builder.AddNamedSystem("render_scene_graph", SceneGraph())
    source = render_sg.RegisterSource("station_visuals")
    inspector = scene_graph.model_inspector()
    world = inspector.world_frame_id()
    frame_map = {world: world}
    for index in range(1, plant.num_bodies()):
        frame = plant.GetBodyFrameIdIfExists(BodyIndex(index))
        if frame is not None and frame not in frame_map:
            frame_map[frame] = render_sg.RegisterFrame(source, GeometryFrame(inspector.GetName(frame)))
    for geometry in inspector.GetAllGeometryIds(Role.kPerception):
        instance = GeometryInstance(inspector.GetPoseInFrame(geometry),
                                    inspector.GetShape(geometry), inspector.GetName(geometry))
        instance.set_perception_properties(
            PerceptionProperties(inspector.GetPerceptionProperties(geometry)))
        frame = inspector.GetFrameId(geometry)
        if frame == world:
            render_sg.RegisterAnchoredGeometry(source, instance)
        else:
            render_sg.RegisterGeometry(source, frame_map[frame], instance)
    mirror = builder.AddNamedSystem("render_poses", PoseMirror(
        {plant_id: render_id for plant_id, render_id in frame_map.items() if plant_id != world}))
    builder.Connect(plant.get_geometry_pose_output_port(), mirror.get_input_port())
    builder.Connect(mirror.get_output_port(), render_sg.get_source_pose_port(source))
    return render_sg, frame_map


def _add_camera(builder, plant, render_scene_graph, frame_map, config) -> None:
    color, depth = config.MakeCameras()
    base = config.X_PB.base_frame or "world"
    try:
        frame = plant.world_frame() if base == "world" else _scoped_frame(plant, base)
    except (RuntimeError, ValueError) as e:
        raise StationBuildError(f"camera {config.name!r}: base_frame {base!r}: {e}") from None
    X_BodyCamera = frame.GetFixedPoseInBodyFrame() @ config.X_PB.GetDeterministicValue()
    sensor = builder.AddNamedSystem(config.name, RgbdSensor(
        frame_map[plant.GetBodyFrameIdOrThrow(frame.body().index())], X_BodyCamera, color, depth))
    builder.Connect(render_scene_graph.get_query_output_port(), sensor.query_object_input_port())
    builder.ExportOutput(sensor.color_image_output_port(), ports.camera_port(config.name))


def _scoped_frame(plant, scoped: str):
    if "::" not in scoped:
        raise ValueError("name frames as 'model_instance::frame'")
    instance_name, frame_name = scoped.split("::", 1)
    return plant.GetFrameByName(frame_name, plant.GetModelInstanceByName(instance_name))
