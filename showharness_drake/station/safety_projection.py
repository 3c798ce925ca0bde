"""One safety projection for simulation and hardware: the reach check every
unit's pose passes, built here alone so the simulated and the hardware
station cannot drift apart.

It is inverse kinematics on the arm's control plant within its joint limits
(the model's, less a margin), with the arm's self-collision model
(station/self_collision.py): a pose the arm takes only by passing through
itself is blocked, on a simulated plant and on a real arm alike. The box it
works in is the scenario's workspace, which the robot's safety envelope
bounds at load (showharness_drake/safety_envelope.py).
"""

from __future__ import annotations

import numpy as np

from showharness_drake.scenario import ArmConfig, Scenario
from showharness_drake.station.reach import ReachabilityCheck
from showharness_drake.station.sim_station import make_collision_model, make_control_plant


def arm_reach_check(scenario: Scenario, arm: ArmConfig, **tolerances) -> ReachabilityCheck:
    """The arm's reach check, seeded from the caller's joints and then from
    home; `tolerances`: ReachabilityCheck's position / orientation tolerances
    and joint-limit margin (a driver tightens them)."""
    plant = make_control_plant(scenario, arm)
    home = np.empty(plant.num_positions())
    home[[plant.GetJointByName(j).position_start() for j in arm.arm_joints]] = arm.home
    return ReachabilityCheck(plant, arm.tcp_frame, extra_seeds=[home],
                             collision_model=make_collision_model(scenario, arm), **tolerances)
