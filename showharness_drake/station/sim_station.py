"""Builds the simulated station Diagram from a Scenario.

MultibodyPlant + SceneGraph from the scenario's model directives
(station/parsing.py), one controller stack per arm (its config type's builder,
station/controllers/builders.py, on the arm's control plant,
station/arm_models.py), the force-limited gripper, RgbdSensors for the
cameras, and the port contract of station/ports.py as the Diagram's exported
ports.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import logging

import numpy as np
from pydrake.geometry import (
    AddContactMaterial, AddRigidHydroelasticProperties, GeometryFrame, GeometryInstance,
    HalfSpace, MeshcatVisualizer, PerceptionProperties, ProximityProperties, Role, SceneGraph)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlant
from pydrake.multibody.tree import BodyIndex, PdControllerGains
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import MatrixGain, Multiplexer
from pydrake.systems.sensors import RgbdSensor

from showharness_drake.scenario import ArmConfig, Scenario, SupportSurface
from showharness_drake.station import ports
from showharness_drake.station.arm_models import make_control_plant
from showharness_drake.station.controllers.builders import controller_stack
from showharness_drake.station.parsing import StationBuildError, add_scenario_models
from showharness_drake.station.renderers import RendererUnavailable, make_render_engine
from showharness_drake.station.safety_projection import arm_unit_motion
from showharness_drake.station.systems import FramePoseOutput, PoseMirror, WrenchEstimator

RENDERER_NAME = "default"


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
    depth_cameras: list[str] = dataclasses.field(default_factory=list)   # with a depth port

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
    add_scenario_models(plant, scenario)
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
                         [c.name for c in scenario.cameras], renderer,
                         [c.name for c in scenario.cameras if c.depth])
    ports.check_station_ports(diagram, list(arms), station.camera_names, hardware=False,
                              depth_cameras=station.depth_cameras)
    return station


def with_depth(scenario: Scenario, views) -> Scenario:
    """The scenario with a depth port on each camera in `views` (what a policy
    reads depth from); the others stay as they are."""
    views = set(views)
    if unknown := sorted(views - {c.name for c in scenario.cameras}):
        raise StationBuildError(f"depth asked of {unknown}, which are not cameras of this "
                                f"scenario {[c.name for c in scenario.cameras]}")
    if not views:
        return scenario
    cameras = []
    for camera in scenario.cameras:
        if camera.name in views and not camera.depth:
            camera = copy.copy(camera)
            camera.depth = True
        cameras.append(camera)
    return dataclasses.replace(scenario, cameras=cameras)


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
    arm_gains = controller_stack(arm.controller).joint_servo_gains(arm.controller)
    for index in plant.GetJointActuatorIndices():  # per-instance lists need Finalize
        actuator = plant.get_joint_actuator(index)
        if actuator.model_instance() != instance:
            continue
        if actuator.joint().name() in arm.finger_joints:
            actuator.set_controller_gains(gains)
            actuator.set_effort_limit(cfg.force_limit)
        elif arm_gains is not None and actuator.joint().name() in arm.arm_joints:
            # A position-controlled arm: the plant's implicit joint PD tracks
            # the streamed targets (stable at plant steps an explicit servo rings at).
            actuator.set_controller_gains(arm_gains[arm.arm_joints.index(actuator.joint().name())])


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

    control = controller_stack(arm.controller).add(
        builder, arm, control_plant, arm_state.get_output_port(),
        unit_motion=functools.partial(arm_unit_motion, scenario, arm))
    builder.ExportInput(control.command, ports.arm_port(name, "ee_pose_command"))
    torque, joint_targets = control.torque, control.joint_targets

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
    tcp = plant.GetFrameByName(arm.tcp_frame, instance)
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
    wrench = builder.AddNamedSystem(f"{name}.wrench_estimator", WrenchEstimator(control_plant, arm.tcp_frame))
    builder.Connect(arm_state.get_output_port(), wrench.GetInputPort("arm_state"))
    builder.Connect(contact_arm.get_output_port(), wrench.GetInputPort("contact_torque"))
    builder.ExportOutput(wrench.get_output_port(), ports.arm_port(name, "wrench_estimated"))
    return ArmHandles(arm, instance, control_plant, arm_q, finger_q)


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
    if config.depth:    # only where asked: the contract then lists it (ports.DEPTH_OUTPUTS)
        builder.ExportOutput(sensor.depth_image_32F_output_port(),
                             ports.camera_port(config.name, "depth_image"))


def _scoped_frame(plant, scoped: str):
    if "::" not in scoped:
        raise ValueError("name frames as 'model_instance::frame'")
    instance_name, frame_name = scoped.split("::", 1)
    return plant.GetFrameByName(frame_name, plant.GetModelInstanceByName(instance_name))
