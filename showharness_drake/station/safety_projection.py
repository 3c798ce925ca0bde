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

import numpy as np

from showharness_drake.scenario import ArmConfig, Scenario
from showharness_drake.station.arm_models import make_collision_model, make_control_plant
from showharness_drake.station.unit_motion import UnitMotion


def arm_unit_motion(scenario: Scenario, arm: ArmConfig, *,
                    limit_margin_deg: float = 2.0) -> UnitMotion:
    """The arm's unit plan, seeded from the caller's joints and then from
    home; `limit_margin_deg`: how far inside the joint limits a solution stays
    (a driver widens it a hair past its own check)."""
    plant = make_control_plant(scenario, arm)
    home = np.empty(plant.num_positions())
    home[[plant.GetJointByName(j).position_start() for j in arm.arm_joints]] = arm.home
    return UnitMotion.for_arm(plant, arm.tcp_frame, home, arm.embodiment,
                              collision_model=make_collision_model(scenario, arm),
                              limit_margin_deg=limit_margin_deg)
