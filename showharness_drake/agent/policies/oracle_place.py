"""Where the oracle lets go when a goal gives it the room of a receptacle
(PickPlaceGoal.room).

The hand moves on a lattice (the Piper's fine step is 2 cm), so the cell
nearest a spot can put the held object a centimetre off it on each axis,
and the hold in the fingers adds its own offset. Two objects that share a
bowl (tidy_the_table: a 6.5 cm ball and a 5 cm cube in an 18 cm bowl) then
meet: the second one's descent lands on the first, the arm is pushed off
its setpoint and never lets go; a finger over the wall stops the descent
the same way. With room given, the oracle looks at every cell where the
held object and the opened fingers stay inside the wall, and takes the one
that sets the object farthest from the objects already set there
(`clear_of`), or, with none, nearest the spot. On the Piper's lattice this
still leaves the ball and the cube of tidy_the_table touching in about 6 %
of placements (35 % with the nearest cell; tests/test_tidy_release.py).
A mixin of OraclePolicy.
"""

from __future__ import annotations

import math

import numpy as np

from showharness_drake.tasks.task_types import PickPlaceGoal

# The finger outside its pad (the Piper's 8 mm pad on an 8 mm finger; the
# Panda's is of that order), and half its width across the closing direction.
FINGER_OUTSIDE = 0.016
FINGER_HALF_WIDTH = 0.010
WALL_MARGIN = 0.004          # anything this far inside the wall at least


class RoomyPlace:
    def _place_xy(self, g: PickPlaceGoal, poses, spot, held_xy) -> tuple[int, int]:
        """The lattice (x, y) of the cell to let go over."""
        nearest = self._cell([spot[0] - held_xy[0], spot[1] - held_xy[1], 0.0])
        if g.room is None or g.target_body is None:
            return nearest[:2]
        centre = poses[g.target_body].translation()[:2]
        others = [(poses[body] @ np.asarray(c, dtype=float))[:2] for body, c in g.clear_of]
        # The opened fingers' outer corners about the tool centre.
        along, across = self._fingers, np.array([-self._fingers[1], self._fingers[0]])
        reach = self._spec.gripper_open_width / 2 + FINGER_OUTSIDE
        corners = np.array([a * reach * along + b * FINGER_HALF_WIDTH * across
                            for a in (1, -1) for b in (1, -1)])
        n = math.ceil(2 * g.room / self._f)
        best, best_score = nearest[:2], -math.inf
        for i in range(nearest[0] - n, nearest[0] + n + 1):
            for j in range(nearest[1] - n, nearest[1] + n + 1):
                tcp = (self._R @ (self._origin + self._f * np.array([i, j, 0.0])))[:2]
                obj, tips = tcp + held_xy, tcp + corners
                if (np.linalg.norm(obj - centre) > g.room - g.object_footprint - WALL_MARGIN
                        or np.max(np.linalg.norm(tips - centre, axis=1)) > g.room - WALL_MARGIN):
                    continue
                if others:
                    score = min(float(np.linalg.norm(obj - o)) for o in others)
                else:
                    score = -float(np.linalg.norm(obj - spot[:2]))
                if score > best_score + 1e-9:
                    best, best_score = (i, j), float(score)
        return best
