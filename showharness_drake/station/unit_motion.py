"""One unit's motion on an arm that solves IK per unit (the Piper), planned by
the same code wherever it runs: the interpreter's reach check, the simulated
arm's IkJointTargets and the hardware Piper driver.

Such an arm executes a unit as a straight line in joint space, from the joint
targets it holds to the IK solution (the simulation ramps along it, the
hardware stream steps along it). The end pose being in the workspace box says
little about that line, so the plan checks the line itself:
  - continuity: the solution is sought within `max_joint_step_deg` of the held
    joints on every joint, so the IK never answers with another branch of the
    arm (a wrist flip, a joint the long way round); where only such a solution
    exists the unit is refused, naming the joint and how far it would turn;
  - the path: the tool centre point, by forward kinematics at samples along
    the line, stays inside the workspace box and above the table floor (to
    PATH_TOLERANCE). An arm that holds a pose outside the box may not go
    further out on any axis than it is (interpreter.ground admits only units
    that bring it back).
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform

from showharness_drake.embodiment import EmbodimentSpec
from showharness_drake.station.reach import Reach, ReachabilityCheck

# Ten times tighter than a unit counts as settled (1 mm, 0.5 deg): the
# interpreter's check and the controllers solve the same problem.
POSITION_TOLERANCE = 1e-4
ORIENTATION_TOLERANCE_DEG = 0.05
# How far the planned line may pass outside the box (m): the solve's own
# tolerance at a setpoint on the box's face, with room for the servos' lag.
PATH_TOLERANCE = 5e-4
PATH_SAMPLES = 24


class UnitMotion:
    def __init__(self, ik: ReachabilityCheck, spec: EmbodimentSpec, jump_check=None):
        """`jump_check(X_measured, X_new)`: "" or why the arm's driver would
        refuse the setpoint X_new with the tool at X_measured (its jump
        limits); the interpreter's check asks it before the plan."""
        self._ik, self._spec, self._jump_check = ik, spec, jump_check
        self._max_step = np.radians(spec.max_joint_step_deg)

    @classmethod
    def for_arm(cls, control_plant, tool_frame: str, home, spec: EmbodimentSpec, *,
                collision_model=None, limit_margin_deg: float = 2.0,
                jump_check=None) -> "UnitMotion":
        """The plan for an arm: its control plant (optionally with its collision
        model), home as the IK's fallback seed, the embodiment's box and bound."""
        return cls(ReachabilityCheck(
            control_plant, tool_frame, extra_seeds=[home], position_tolerance=POSITION_TOLERANCE,
            orientation_tolerance_deg=ORIENTATION_TOLERANCE_DEG,
            limit_margin_deg=limit_margin_deg, collision_model=collision_model), spec, jump_check)

    @property
    def ik(self) -> ReachabilityCheck:
        return self._ik

    def plan(self, X_target: RigidTransform, q_held, q_seed=None) -> Reach:
        """The joint targets for the tool pose `X_target` from the held joints
        `q_held` (the IK seeded at `q_seed`, default the held joints), or why not."""
        q_held = np.asarray(q_held, float)
        seed = q_held if q_seed is None else q_seed
        q = self._ik.solution(X_target, seed, within=(q_held - self._max_step,
                                                      q_held + self._max_step))
        if q is None:
            return Reach(False, None, self._why_not(X_target, seed, q_held))
        reason = self.path_reason(q_held, q)
        return Reach(not reason, None if reason else q, reason)

    def reach_check(self):
        """The plan as the interpreter asks it: "" or why not, from the measured
        joints; first the driver's jump limits from the tool there (forward
        kinematics, as the driver measures it)."""
        def check(X, q) -> str:
            if self._jump_check is not None:
                reason = self._jump_check(self._ik.tool_pose(q), X)
                if reason:
                    return f"the driver refuses such a jump: {reason}"
            return self.plan(X, q).reason
        return check

    def _why_not(self, X_target, seed, q_held) -> str:
        anywhere = self._ik.check(X_target, seed)
        if not anywhere.ok:
            return anywhere.reason
        turn = np.abs(anywhere.q - q_held)
        i = int(np.argmax(turn))
        return (f"joint jump: the only solution found turns {self._ik.joint_names[i]} "
                f"{np.degrees(turn[i]):.1f} deg in one unit, past the "
                f"{self._spec.max_joint_step_deg:g} deg bound (embodiment.max_joint_step_deg): "
                f"the arm would swing into another configuration")

    def path_reason(self, q_from, q_to) -> str:
        """"" when the tool centre point stays in the box (or, where it starts
        outside, no further out) along the joint line from `q_from` to `q_to`."""
        q_from, q_to = np.asarray(q_from, float), np.asarray(q_to, float)
        lo, hi = self._spec.workspace_bounds()
        start = self._ik.tool_pose(q_from).translation()
        low, high = np.minimum(lo, start) - PATH_TOLERANCE, np.maximum(hi, start) + PATH_TOLERANCE
        worst, where = 0.0, None
        for s in np.linspace(0.0, 1.0, PATH_SAMPLES + 1)[1:]:
            p = self._ik.tool_pose(q_from + s * (q_to - q_from)).translation()
            for i in range(3):
                for out, side in ((low[i] - p[i], "min"), (p[i] - high[i], "max")):
                    if out > worst:
                        worst, where = out, (i, side, p[i])
        if where is None:
            return ""
        i, side, value = where
        axis = "xyz"[i]
        bound = lo[i] if side == "min" else hi[i]
        what = ("the table floor" if (i, side) == (2, "min") and lo[2] == self._spec.table_floor
                else f"the workspace {axis} {side}")
        beyond = (f"{what} {bound:.3f} m" if (start[i] >= lo[i] if side == "min" else start[i] <= hi[i])
                  else f"{axis} {start[i]:.3f} m, where it starts outside {what} {bound:.3f} m")
        return (f"path: the arm's joint path would carry the tool centre {axis} {value:.3f} m, "
                f"{1000 * (worst + PATH_TOLERANCE):.1f} mm past {beyond}, during the unit")
