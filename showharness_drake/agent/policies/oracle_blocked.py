"""What the oracle learns from a unit the arm could not take.

A unit the interpreter blocked (an arm's reach check: a joint limit, a
self-collision) is information, not noise: the oracle remembers the cell
(for the hand's present orientation) and plans around it on the lattice;
a blocked turn, or a joint limit met on the way after turning to the grasp
yaw (the wrist out of range), takes the same grasp yaw the other way round,
and joint limits that leave a carry no path turn the held object round
once (oracle_held_turn.py); after MAX_BLOCKED_UNITS blocked units for one goal, or when no path is
left, it gives up with the interpreter's reason in its DONE.

A unit the arm did not follow (not_reached: the setpoint moved on, the tool
did not) counts as blocked too, and the oracle first takes it back, so the
setpoint it plans from is where the arm is again, then plans around its
cell; a take-back the arm does not follow either ends the goal.
A mixin of OraclePolicy.
"""

from __future__ import annotations

import math

import numpy as np

from showharness_drake.actions import MOVE_DIRECTIONS, Action, Unit, single
from showharness_drake.agent.policies.lattice import detour_move, next_move
from showharness_drake.agent.policy import Decision, Observation

MAX_BLOCKED_UNITS = 8        # blocked units for one goal before the oracle gives up
AT_SETPOINT_DISTANCE = 0.002  # m: a tool this near its setpoint made its unit...
AT_SETPOINT_TURN_DEG = 1.0    # ... turned this near it

_SEMANTIC_UNIT = {d: u for u, d in MOVE_DIRECTIONS.items()}


def unit_for(displacement) -> Action:
    """The translation unit that moves the setpoint by a cell `displacement`."""
    units = []
    for axis, v in enumerate(displacement):
        if v:
            d = [0, 0, 0]
            d[axis] = 1 if v > 0 else -1
            units.append(_SEMANTIC_UNIT[tuple(d)])
    return Action(tuple(units))


def _at_setpoint(obs: Observation) -> bool:
    X, X_d = obs.proprio.ee_pose, obs.proprio.ee_setpoint
    turn = math.degrees(X_d.rotation().InvertAndCompose(X.rotation()).ToAngleAxis().angle())
    return (np.linalg.norm(X.translation() - X_d.translation()) <= AT_SETPOINT_DISTANCE
            and turn <= AT_SETPOINT_TURN_DEG)


def _take_back(action: Action, result) -> Decision:
    """The unit that returns the setpoint by what `action` applied to it."""
    if action.is_rotation:
        back = Unit.ROTATE_CW if action.unit is Unit.ROTATE_CCW else Unit.ROTATE_CCW
        return Decision((single(back, action.axis),), "fine", "take back a turn the arm did not make")
    d = action.translation_direction()
    step = float(np.linalg.norm(result.applied_translation) / np.linalg.norm(d))
    return Decision((unit_for(-d),), step, "take back a move the arm did not make")


class BlockedUnits:
    def _inside_workspace(self, cell) -> bool:
        """Pi_E would not block a move ending in `cell`."""
        x = self._R @ (self._origin + self._f * np.asarray(cell, dtype=float))
        lo, hi = self._spec.workspace_bounds()
        return bool(np.all(x >= lo - 1e-9) and np.all(x <= hi + 1e-9))

    def _allowed(self, cell) -> bool:
        return cell not in self._blocked_cells and self._inside_workspace(cell)

    def _next_move(self, p, target, guard):
        """The shortest sequence's first unit; around the cells found blocked
        once there are any. Raises NoPath."""
        if not self._blocked_cells:
            return next_move(p, target, guard, self._inside_workspace, self._composites,
                             self._fine_only)
        return detour_move(p, target, guard, self._allowed, self._composites,
                           fine_only=self._fine_only)

    def _note_blocked(self, obs: Observation) -> None:
        """Learn from the last unit if the interpreter blocked it or the arm did not follow it."""
        pending, self._pending = self._pending, None
        if pending is None or not obs.history:
            return
        last = obs.history[-1]
        action, cell, turn = pending
        undoing, self._undoing = self._undoing, False
        if (last.action == action and last.result is not None and last.result.not_reached
                and not _at_setpoint(obs)):   # (at it: it caught up, nothing to take back)
            if undoing:   # the arm follows neither way
                self._gave_up = True
                self._give_up_reason = last.result.reason
                return
            self._undo = _take_back(action, last.result)
        elif last.action != action or last.result is None or not last.result.blocked:
            if turn and last.result is not None and not last.result.blocked:
                self._turned += turn
                self._blocked_cells = {}   # the hand turned: reach is another question now
                if self._phase == "transport":
                    self._turned_in_hand(turn)
            return
        self._blocked_units += 1
        self._give_up_reason = last.result.reason
        if cell is not None:
            self._blocked_cells[cell] = last.result.reason
            if (self._phase == "approach" and self._turned and self._yaw_target is None
                    and "joint limit" in last.result.reason and self._goal is not None):
                # Turned to the grasp yaw, the wrist has no room left for the
                # way there: the same grasp yaw the other way round, once.
                sign = 1 if self._turned > 0 else -1
                left = self._yaw_units(self._goal, obs.privileged, obs.proprio.ee_setpoint.rotation())
                self._yaw_target = self._turned + left - sign * round(
                    self._goal.grasp_symmetry_deg / self._spec.rotation_step_deg)
                self._blocked_cells = {}
        if turn:
            self._blocked_turn = turn
            if self._phase == "transport" and self._held_turn is not None:
                self._held_turn_blocked()
        if self._blocked_units >= MAX_BLOCKED_UNITS and not (
                self._phase == "transport" and self._begin_held_turn(self._goal, last.result.reason)):
            self._gave_up = True
