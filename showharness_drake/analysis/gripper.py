"""The gripper: the finger width servo's step response and the force it holds.

The hand is simulated as the station runs it: the scenario's discrete plant
settings and the station's own actuator set-up (set_actuator_gains: implicit
PD on the coupled fingers, saturated at the force limit), on the arm's model
with its arm joints welded at home. Two runs: open from closed with nothing
in the hand (rise, overshoot, settle), then close on a sphere welded in the
world between the pads (the width it stops at, the force each finger presses
with against the force limit).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from pydrake.geometry import ProximityProperties, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlantConfig
from pydrake.multibody.tree import RevoluteJoint
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from showharness_drake.analysis.arm_models import add_arm_model
from showharness_drake.analysis.closed_loop import tool_pose
from showharness_drake.analysis.criteria import Criteria
from showharness_drake.scenario import ArmConfig, Scenario
from showharness_drake.station import sim_station
from showharness_drake.station.arm_models import make_control_plant
from showharness_drake.station.self_collision import weld_joint

SAMPLE_PERIOD = 0.01
DURATION = 1.0            # s per run
WIDTH_TOLERANCE = 0.001   # m: the open run's final width against the command


@dataclasses.dataclass
class GripperResult:
    arm: str
    open_width: float
    force_limit: float
    times: list[float]
    open_widths: list[float]          # opening from closed, empty hand
    close_widths: list[float]         # closing on the sphere
    close_forces: list[float]         # N per finger, pressing on the sphere
    sphere_diameter: float
    final_open_width: float = float("nan")
    overshoot: float = float("nan")               # fraction of the opening
    open_settle_time: float = float("nan")        # s, within WIDTH_TOLERANCE for good
    held_width: float = float("nan")
    held_force: float = float("nan")              # N per finger at the end
    failures: list[str] = dataclasses.field(default_factory=list)
    seconds: float = 0.0

    @property
    def passed(self) -> bool:
        return not self.failures

    def verdict(self) -> str:
        head = "PASS" if self.passed else "FAIL"
        text = (f"{head} gripper [{self.arm}]: opens to {100 * self.final_open_width:.2f} cm "
                f"(command {100 * self.open_width:.2f}) in {self.open_settle_time:.2f} s, "
                f"overshoot {100 * self.overshoot:.1f}%; holds a "
                f"{100 * self.sphere_diameter:.1f} cm sphere at {self.held_force:.1f} N per finger "
                f"(limit {self.force_limit:g} N)")
        if self.failures:
            text += "; " + "; ".join(self.failures)
        return text


def _hand_plant(scenario: Scenario, arm: ArmConfig, sphere_radius: float | None):
    """(diagram, plant, instance) of the arm's model, arm joints welded at home,
    fingers on the station's PD actuators; a sphere between the pads if asked."""
    builder = DiagramBuilder()
    config = MultibodyPlantConfig(
        time_step=scenario.plant_config.time_step,
        contact_model=scenario.plant_config.contact_model,
        discrete_contact_approximation=scenario.plant_config.discrete_contact_approximation)
    plant, _ = AddMultibodyPlant(config, builder)
    instance = add_arm_model(scenario, arm, plant)
    for name, q in zip(arm.arm_joints, arm.home):
        joint = plant.GetJointByName(name, instance)
        if not isinstance(joint, RevoluteJoint):
            raise TypeError(f"gripper check: arm joint {name!r} is not revolute")
        weld_joint(plant, joint, RigidTransform(
            RotationMatrix(AngleAxis(q, joint.revolute_axis())), np.zeros(3)))
    if sphere_radius is not None:
        control_plant = make_control_plant(scenario, arm)
        X_WT = tool_pose(control_plant, arm.tcp_frame, arm.home)
        pad = X_WT.multiply(np.array([0.0, 0.0, arm.embodiment.hand.pad_below_tcp]))
        properties = ProximityProperties()
        properties.AddProperty("material", "coulomb_friction", CoulombFriction(0.7, 0.7))
        plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform(pad),
                                        Sphere(sphere_radius), "analysis_sphere", properties)
    sim_station.set_actuator_gains(plant, arm, 0)
    plant.Finalize()
    nu = plant.num_actuators(instance)
    builder.Connect(builder.AddSystem(ConstantVectorSource(np.zeros(nu))).get_output_port(),
                    plant.get_actuation_input_port(instance))
    return builder, plant, instance


def _run(scenario, arm, start_width: float, command_width: float, sphere_radius):
    builder, plant, instance = _hand_plant(scenario, arm, sphere_radius)
    rows = {plant.get_joint_actuator(i).joint().name(): k
            for k, i in enumerate(plant.GetJointActuatorIndices(instance))}
    nu = len(rows)
    desired = np.zeros(2 * nu)
    for joint in arm.finger_joints:
        desired[rows[joint]] = command_width / 2
    source = builder.AddSystem(ConstantVectorSource(desired))
    builder.Connect(source.get_output_port(), plant.get_desired_state_input_port(instance))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyContextFromRoot(context)
    fingers = [plant.GetJointByName(j, instance) for j in arm.finger_joints]
    for joint in fingers:
        joint.set_translation(plant_context, start_width / 2)
    simulator.Initialize()
    velocity_rows = [f.velocity_start() for f in fingers]
    instance_v = list(plant.GetVelocitiesFromArray(
        instance, np.arange(plant.num_velocities(), dtype=float)))
    local = [instance_v.index(v) for v in velocity_rows]
    times, widths, forces = np.arange(0.0, DURATION + 1e-9, SAMPLE_PERIOD), [], []
    for t in times:
        if t > 0:  # at t = 0 the plant's first discrete update is still pending
            simulator.AdvanceTo(t)
        widths.append(sum(f.get_translation(plant_context) for f in fingers))
        contact = plant.get_generalized_contact_forces_output_port(instance).Eval(plant_context)
        # The contact force on a finger's joint opposes its closing push.
        forces.append(float(np.mean(np.abs(contact[local]))))
    return times, np.array(widths), np.array(forces)


def check_gripper(scenario: Scenario, arm: ArmConfig, criteria: Criteria) -> GripperResult:
    start = time.perf_counter()
    open_width = arm.embodiment.gripper_open_width
    closed = arm.embodiment.gripper_closed_width
    times, opening, _ = _run(scenario, arm, closed, open_width, None)
    radius = open_width / 4        # a sphere half the opening wide
    _, closing, forces = _run(scenario, arm, open_width, closed, radius)
    result = GripperResult(arm.name, open_width, arm.gripper.force_limit, times.tolist(),
                           opening.tolist(), closing.tolist(), forces.tolist(), 2 * radius)
    span = open_width - closed
    result.final_open_width = float(opening[-1])
    result.overshoot = float(max(0.0, opening.max() - open_width) / span)
    outside = np.flatnonzero(np.abs(opening - open_width) > WIDTH_TOLERANCE)
    result.open_settle_time = (float("inf") if len(outside) and outside[-1] == len(opening) - 1
                               else float(times[outside[-1] + 1]) if len(outside) else 0.0)
    result.held_width, result.held_force = float(closing[-1]), float(forces[-1])
    budget = scenario.decision.gripper_time_budget
    if not result.open_settle_time <= budget:
        result.failures.append(f"opens in {result.open_settle_time:.2f} s > the gripper budget "
                               f"{budget:g} s")
    if not result.overshoot <= criteria.max_gripper_overshoot:
        result.failures.append(f"overshoot {100 * result.overshoot:.1f}% > "
                               f"{100 * criteria.max_gripper_overshoot:.0f}%")
    low = (1 - criteria.grip_force_tolerance) * result.force_limit
    high = (1 + criteria.grip_force_tolerance) * result.force_limit
    if not low <= result.held_force <= high:
        result.failures.append(f"holds {result.held_force:.1f} N per finger, not the force limit "
                               f"{result.force_limit:g} N +- {100 * criteria.grip_force_tolerance:.0f}%")
    if not abs(result.held_width - 2 * radius) <= 0.005:
        result.failures.append(f"stopped at {100 * result.held_width:.2f} cm on a "
                               f"{200 * radius:.2f} cm sphere")
    result.seconds = time.perf_counter() - start
    return result
