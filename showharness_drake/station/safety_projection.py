"""One safety projection for simulation and hardware: the plan every unit of
an arm that solves IK per unit passes, built here alone so the simulated and
the hardware station cannot drift apart.

It is station/unit_motion.py's plan on the arm's control plant within its
joint limits (the model's, less a margin), with the arm's self-collision
model (station/self_collision.py): a pose the arm takes only by passing
through itself, or only through another branch of its joints, or along a
joint path that leaves the box, is blocked, on a simulated plant and on a real
arm alike. The box it works in is the scenario's workspace, which the robot's
safety envelope bounds at load (showharness_drake/safety_envelope.py).
"""

from __future__ import annotations

import functools

import numpy as np

from showharness_drake.scenario import ArmConfig, Scenario
from showharness_drake.station.arm_models import make_collision_model, make_control_plant
from showharness_drake.station.hardware.safety import setpoint_jump_reason
from showharness_drake.station.unit_motion import UnitMotion


# How far inside its joint limits a solution stays on an arm without a driver.
SIM_LIMIT_MARGIN_DEG = 2.0
# A driver's plan keeps a hair more than the driver's own check of its joint
# targets (station/hardware/safety.py), so every solution passes that check.
DRIVER_MARGIN_SLACK_DEG = 0.1
# The interpreter checks a setpoint against the driver's jump limits from the
# tool where the interpreter measured it; the driver checks it a moment later
# (the station's next update), from where the arm is then. These keep a unit
# the check admits clear of the limit by what a settled arm (1 mm, 0.5 deg)
# or one still finishing its last unit may move in that moment.
JUMP_SLACK = 1e-3           # m
JUMP_SLACK_DEG = 0.5


def limit_margin_deg(arm: ArmConfig) -> float:
    """The joint-limit margin of the arm's unit plan: the driver's (its
    limits.joint_limit_margin_deg, a hair wider) on hardware, so the
    interpreter's check admits no pose the driver would refuse."""
    if arm.driver is None:
        return SIM_LIMIT_MARGIN_DEG
    return arm.driver.limits.joint_limit_margin_deg + DRIVER_MARGIN_SLACK_DEG


def jump_check(arm: ArmConfig):
    """The driver's setpoint jump limits as the interpreter's check asks them
    (None on an arm without a driver): "" or why the driver would refuse."""
    if arm.driver is None:
        return None
    return functools.partial(setpoint_jump_reason, limits=arm.driver.limits,
                             slack=JUMP_SLACK, slack_deg=JUMP_SLACK_DEG)


def arm_unit_motion(scenario: Scenario, arm: ArmConfig) -> UnitMotion:
    """The arm's unit plan, seeded from the caller's joints and then from
    home, within its joint limits less `limit_margin_deg(arm)`: the one the
    interpreter's check, the simulated controller and the driver all use;
    the interpreter's check (reach_check) also keeps the driver's jump limits."""
    plant = make_control_plant(scenario, arm)
    home = np.empty(plant.num_positions())
    home[[plant.GetJointByName(j).position_start() for j in arm.arm_joints]] = arm.home
    return UnitMotion.for_arm(plant, arm.tcp_frame, home, arm.embodiment,
                              collision_model=make_collision_model(scenario, arm),
                              limit_margin_deg=limit_margin_deg(arm), jump_check=jump_check(arm))
