"""The arm alone, as the scenario places it, in the two models every station
computes with: the control plant (kinematics, inertia, gravity for the
controllers, the unit plan and the hardware drivers) and the self-collision
model (station/self_collision.py). Both are parsed once per process and
shared."""

from __future__ import annotations

import functools

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant

from showharness_drake.scenario import ArmConfig, Scenario
from showharness_drake.station.parsing import (
    StationBuildError, arm_base_weld, arm_model_directive, make_parser)
from showharness_drake.station.self_collision import ArmCollisionModel, arm_collision_model


def make_control_plant(scenario: Scenario, arm: ArmConfig, *, shared: bool = True) -> MultibodyPlant:
    """A continuous plant of the arm alone (fingers welded open): the model the
    controllers compute kinematics, inertia and gravity from. Finalized and
    never changed, so every station of a process with the same arm shares one
    (each controller keeps its own context): parsing the arm again cost about
    a quarter of building a station. `shared=False`: a new copy, for a
    diagram that takes ownership of it (the analysis's closed loop)."""
    model = arm_model_directive(scenario, arm)
    weld = arm_base_weld(scenario, arm)
    if weld.parent != "world":
        raise StationBuildError(f"arm {arm.name!r}: the base must be welded to world")
    X_PC = weld.X_PC.GetDeterministicValue() if weld.X_PC else RigidTransform()
    build = _control_plant if shared else _control_plant.__wrapped__
    return build(model.file, weld.child.split("::", 1)[1], tuple(X_PC.GetAsMatrix4().ravel()),
                 arm.name, tuple(arm.arm_joints), tuple(arm.finger_joints))


def tool_pose_function(scenario: Scenario, arm: ArmConfig):
    """Forward kinematics on the control plant: q (the arm's joints, in
    `arm.arm_joints` order) -> the tool frame's pose in the world."""
    plant = make_control_plant(scenario, arm)
    context = plant.CreateDefaultContext()
    tool = plant.GetFrameByName(arm.tcp_frame)
    starts = [plant.GetJointByName(j).position_start() for j in arm.arm_joints]

    def tool_pose(q) -> RigidTransform:
        positions = plant.GetPositions(context)
        positions[starts] = np.asarray(q, float)
        plant.SetPositions(context, positions)
        return tool.CalcPoseInWorld(context)
    return tool_pose


def make_collision_model(scenario: Scenario, arm: ArmConfig) -> ArmCollisionModel:
    """The arm alone with its collision geometry and its self-collision
    filter lifted, placed as the scenario places it: what the reach check
    and the per-unit IK keep the arm clear of itself with (shared)."""
    model = arm_model_directive(scenario, arm)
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
