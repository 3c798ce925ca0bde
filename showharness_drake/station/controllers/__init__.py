"""Arm controllers for the simulated station (the gripper is the plant's own PD
actuators, see sim_station); builders.py builds each controller config type's
stack from them, for the station and the analysis's closed loop.

Each is a Drake LeafSystem templated on the scalar type (@TemplateSystem), so
the closed loop can be linearized with AutoDiffXd for analysis.
"""

from showharness_drake.station.controllers.cartesian_impedance import (
    CartesianImpedanceController, CartesianImpedanceController_)
from showharness_drake.station.controllers.joint_pd import (
    JointPdController, JointPdController_)

__all__ = [
    "CartesianImpedanceController", "CartesianImpedanceController_",
    "JointPdController", "JointPdController_",
]
