"""The oracle: a privileged scripted expert that plays pick-and-place through
the same semantic units as any other policy.

It is handed simulator ground truth explicitly (Observation.privileged) and a
PickPlaceGoal, and it plays a shortest unit sequence on the step lattice (see
lattice.py): turn the hand to the object's faces, move over the object and
descend onto it, GRASP, lift to a carry height, move over the receptacle,
RELEASE, rise clear. Coarse steps while far, fine steps for the last cell:
adaptive step falls out of the shortest sequence. It re-plans from the
current setpoint and object poses at every decision, so a block that moved
is followed, and an empty grasp (fingers closed on nothing) is reopened and
retried.
"""

from __future__ import annotations

import math

import numpy as np

from showharness_drake.actions import MOVE_DIRECTIONS, Action, Unit, single
from showharness_drake.agent.policies.lattice import guarded_leg_steps, next_move, vertical_steps
from showharness_drake.agent.policy import Decision, Observation
from showharness_drake.embodiment import EmbodimentSpec
from showharness_drake.tasks.spec import PickPlaceGoal

# Geometry of the hand that the plan needs (Franka hand, panda_tcp frame).
PAD_BELOW_TCP = 0.005        # finger pad centres sit this far past the tool centre
FINGERTIP_BELOW_TCP = 0.02   # lowest finger point below the tool centre
APPROACH_CLEARANCE = 0.01    # fingertips above the object top while moving sideways
CARRY_CLEARANCE = 0.012      # held object's bottom above the receptacle rim
PLACE_CLEARANCE = 0.01       # held object's bottom above the support surface at release
PLACE_SLACK = 0.004          # ... give or take this much
CLEAR_HEIGHT = 0.016         # tool centre above the released object top (success wants 0.015)
EMPTY_GRASP_WIDTH = 0.01     # fingers closed this far: nothing between them
MAX_GRASP_ATTEMPTS = 3

_SEMANTIC_UNIT = {d: u for u, d in MOVE_DIRECTIONS.items()}


def _unit_for(displacement) -> Action:
    units = []
    for axis, v in enumerate(displacement):
        if v:
            d = [0, 0, 0]
            d[axis] = 1 if v > 0 else -1
            units.append(_SEMANTIC_UNIT[tuple(d)])
    return Action(tuple(units))


class OraclePolicy:
    name = "oracle"
    privileged = True

    def __init__(self, embodiment: EmbodimentSpec, goal: PickPlaceGoal):
        if abs(embodiment.coarse_step - 2 * embodiment.fine_step) > 1e-9:
            raise ValueError("the oracle plays on a lattice and needs coarse_step = 2 x fine_step")
        if not np.allclose(embodiment.R_E[:, 2], [0.0, 0.0, 1.0]):
            raise ValueError("the oracle needs semantic up to be motion-frame +z")
        self._spec = embodiment
        self._goal = goal
        self._R = embodiment.R_E
        self._f = embodiment.fine_step
        self.reset("", 0)

    def reset(self, task: str, seed: int) -> None:
        self._origin = None          # semantic position of lattice cell (0, 0, 0)
        self._reference_axis = None
        self._phase = "approach"
        self._attempts = 0
        self._hold_offset = None     # tool-centre height above the held object's bottom
        self.shortest_steps: int | None = None

    # -- lattice helpers ---------------------------------------------------------------
    def _cell(self, x_motion) -> tuple[int, int, int]:
        s = self._R.T @ np.asarray(x_motion)
        return tuple(int(v) for v in np.round((s - self._origin) / self._f))

    def _cell_up(self, height: float) -> int:
        """Lowest lattice height at or above `height` (semantic up is +z)."""
        return int(math.ceil((height - self._origin[2]) / self._f - 1e-9))

    def _targets(self, obs: Observation):
        g = self._goal
        X_obj = obs.privileged[g.object_body]
        X_tgt = obs.privileged[g.target_body]
        p_tgt = X_tgt.translation()
        floor = self._spec.table_floor
        grasp = X_obj @ np.asarray(g.grasp_point, dtype=float)
        grasp[2] = max(grasp[2] + PAD_BELOW_TCP, floor)
        centre = X_obj @ np.asarray(g.object_centre, dtype=float)
        top = centre[2] + g.object_half_height
        grasp_cell = list(self._cell(grasp))
        while self._origin[2] + grasp_cell[2] * self._f < floor - 1e-9:
            grasp_cell[2] += 1
        approach_guard = self._cell_up(top + APPROACH_CLEARANCE + FINGERTIP_BELOW_TCP)
        hold = self._hold_offset if self._hold_offset is not None else (
            self._origin[2] + grasp_cell[2] * self._f - (centre[2] - g.object_half_height))
        # Carry above the rim, then lower the object onto the support surface
        # before letting go: dropped from the rim, tall or round objects topple
        # or bounce out of place.
        carry_guard = self._cell_up(
            p_tgt[2] + g.target_surface + g.target_rim + CARRY_CLEARANCE + hold)
        place_cell = list(self._cell([p_tgt[0], p_tgt[1], 0.0]))
        # (The slack keeps a millimetre of tracking error in the measured hold
        # from moving the release a whole cell up.)
        place_cell[2] = min(self._cell_up(p_tgt[2] + g.target_surface + PLACE_CLEARANCE + hold
                                          - PLACE_SLACK), carry_guard)
        return tuple(grasp_cell), approach_guard, tuple(place_cell), carry_guard, top

    def _yaw_units(self, obs: Observation) -> int:
        """Signed number of ROTATE_CCW (about semantic z) to align the fingers'
        closing direction with the object's grasp axis (negative: ROTATE_CW)."""
        sym = self._goal.grasp_symmetry_deg
        if sym <= 0:  # round objects: any yaw grasps
            return 0
        X_obj = obs.privileged[self._goal.object_body]
        fingers = obs.proprio.ee_setpoint.rotation().matrix()[:, 1]
        faces = X_obj.rotation().matrix()[:, "xyz".index(self._goal.grasp_axis)]
        error = math.degrees(math.atan2(faces[1], faces[0]) - math.atan2(fingers[1], fingers[0]))
        error = (error + sym / 2) % sym - sym / 2
        ccw_sign = float(np.sign(self._R[:, 2] @ np.array([0.0, 0.0, 1.0])))
        return int(round(error / self._spec.rotation_step_deg)) * int(ccw_sign)

    def _inside_workspace(self, cell) -> bool:
        """Pi_E would not block a move ending in `cell`."""
        x = self._R @ (self._origin + self._f * np.asarray(cell, dtype=float))
        lo, hi = self._spec.workspace_bounds()
        return bool(np.all(x >= lo - 1e-9) and np.all(x <= hi + 1e-9))

    # -- the policy --------------------------------------------------------------------
    def decide(self, obs: Observation) -> Decision:
        if obs.privileged is None:
            raise ValueError("the oracle needs privileged state")
        setpoint = obs.proprio.ee_setpoint
        if self._origin is None:
            self._origin = self._R.T @ setpoint.translation()
            self._reference_axis = setpoint.rotation().matrix()[:, 2].copy()
            self.shortest_steps = self._shortest_from_start(obs)
        p = self._cell(setpoint.translation())
        grasp, approach_guard, place, carry_guard, top = self._targets(obs)
        width = obs.proprio.gripper_width

        if self._phase == "approach":
            yaw = self._yaw_units(obs)
            if yaw and p[2] >= approach_guard:
                unit = Unit.ROTATE_CCW if yaw > 0 else Unit.ROTATE_CW
                return Decision((single(unit, "z"),), "fine", "align the fingers with the faces")
            move = next_move(p, grasp, approach_guard, self._inside_workspace)
            if move is None:
                self._phase = "grasping"
                return Decision((single(Unit.GRASP),), "fine", "at the grasp pose")
            return self._move(move, "approach the object")
        if self._phase == "grasping":
            if width < EMPTY_GRASP_WIDTH:
                self._attempts += 1
                self._phase = "approach" if self._attempts < MAX_GRASP_ATTEMPTS else "give_up"
                return Decision((single(Unit.RELEASE),), "fine", "empty grasp: reopen and retry")
            g = self._goal
            centre = obs.privileged[g.object_body] @ np.asarray(g.object_centre, dtype=float)
            self._hold_offset = setpoint.translation()[2] - (centre[2] - g.object_half_height)
            self._phase = "transport"
            grasp, approach_guard, place, carry_guard, top = self._targets(obs)
        if self._phase == "transport":
            move = next_move(p, place, carry_guard, self._inside_workspace)
            if move is None:
                self._phase = "released"
                return Decision((single(Unit.RELEASE),), "fine", "over the receptacle")
            return self._move(move, "carry to the receptacle")
        if self._phase == "released":
            if setpoint.translation()[2] < top + CLEAR_HEIGHT - 1e-9:
                return Decision((single(Unit.MV_UP),), "coarse", "rise clear of the object")
        return Decision((single(Unit.DONE),), "fine", "task complete" if self._phase != "give_up"
                        else "grasp failed repeatedly")

    def _move(self, move, why: str) -> Decision:
        d, k = move
        return Decision((_unit_for(d),), "coarse" if k == 2 else "fine", why)

    def _shortest_from_start(self, obs: Observation) -> int:
        """Units in a shortest sequence for this placement, from the start pose."""
        p = self._cell(obs.proprio.ee_setpoint.translation())
        grasp, approach_guard, place, carry_guard, top = self._targets(obs)
        rotations = abs(self._yaw_units(obs))
        approach = guarded_leg_steps(p, grasp, approach_guard)
        transport = guarded_leg_steps(grasp, place, carry_guard)
        g = self._goal
        placed_top = (obs.privileged[g.target_body].translation()[2] + g.target_surface
                      + 2 * g.object_half_height)
        place_z = self._origin[2] + place[2] * self._f
        clear = vertical_steps(max(0, math.ceil((placed_top + CLEAR_HEIGHT - place_z) / self._f
                                                - 1e-9)))
        return rotations + approach + 1 + transport + 1 + clear
