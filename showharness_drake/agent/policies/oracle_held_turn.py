"""Turning a held object round when the carry runs the wrist into a limit.

The oracle grasps at one of the object's symmetric yaws (fingers closing on
a banana grasp it as well turned 180 deg about their axis), and which one
decides how much wrist roll is left for the carry: the Piper's joint 6 turns
with the base as the arm swings across the table, so a long carry can run it
into its limit (piper_sim banana_to_plate, seed 77127: joint 6 at 116 of
+-120 deg halfway over). When joint limits block the carry and no path is
left around the blocked cells, or MAX_BLOCKED_UNITS were blocked (where the
oracle gave up before), it turns
the object in the hand by the grasp symmetry, the way that
undoes its turn to the grasp yaw, at or above the carry height (nothing
stands that high to sweep into), and carries on; the object is set down at
a yaw equivalent for its grasp. Once per goal; a turn blocked the first way
goes the other way. Demonstrations that leave the yaw alone (`oracle:fine`
without rotation) never turn.
A mixin of OraclePolicy.
"""

from __future__ import annotations

import math

import numpy as np

from showharness_drake.actions import Unit, single
from showharness_drake.agent.policy import Decision
from showharness_drake.tasks.task_types import PickPlaceGoal


class HeldTurn:
    def _reset_held_turn(self) -> None:
        self._held_turn = None       # (net ROTATE units at its start, net units to reach)
        self._held_turn_tried = False

    def _begin_held_turn(self, g: PickPlaceGoal, reason: str) -> bool:
        """No carry is left around the cells blocked (the last for `reason`):
        turn the object round if that may help; True when it will."""
        if (self._held_turn_tried or g.grasp_symmetry_deg <= 0 or not self._align_yaw
                or "joint limit" not in reason):
            return False
        n = round(g.grasp_symmetry_deg / self._spec.rotation_step_deg)
        sign = -1 if self._turned > 0 else 1
        self._held_turn = (self._turned, self._turned + sign * n)
        self._held_turn_tried = True
        self._blocked_units = 0      # turned round, the reach is a new question
        return True

    def _held_turn_blocked(self) -> None:
        """The turn itself was blocked: the other way round if it had not
        started, else carry on as it is (and plan around the blocked cells)."""
        start, target = self._held_turn
        self._held_turn = (start, 2 * start - target) if self._turned == start else None

    def _held_turn_unit(self, p, carry_guard: int) -> Decision | None:
        """The next unit of the turn, or None when no turn is under way."""
        if self._held_turn is None:
            return None
        left = self._held_turn[1] - self._turned
        if not left:
            self._held_turn = None
            return None
        if p[2] < carry_guard:
            action = single(Unit.MV_UP)
            self._pending = (action, (p[0], p[1], p[2] + 1), 0)
            return Decision((action,), "fine", "up to turn the object round")
        action = single(Unit.ROTATE_CCW if left > 0 else Unit.ROTATE_CW, "z")
        self._pending = (action, None, 1 if left > 0 else -1)
        return Decision((action,), "fine", "turn the object round: the wrist has no room for the carry")

    def _turned_in_hand(self, turn: int) -> None:
        """The hand turned by `turn` units with the object in it: where the
        object sits relative to the tool turned with it."""
        a = math.radians(turn * self._spec.rotation_step_deg)
        R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        self._in_hand = np.array([*(R @ self._in_hand[:2]), self._in_hand[2]])
        self._held_xy = R @ self._held_xy
