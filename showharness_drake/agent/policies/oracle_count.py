"""The oracle's shortest-steps count: how many units a shortest sequence for
this placement takes, the benchmark's yardstick (`shortest_steps`).

The plan is played out on predicted poses from the start pose, each goal's
object set down at its spot; from a goal's first grasp the rest is counted
again from the measured hold (`_recount_from_grasp`), since where the object
sits in the fingers moves the carry and place heights by whole cells.
A mixin of OraclePolicy: it uses the oracle's plan, targets and yaw.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RotationMatrix

from showharness_drake.agent.policies.lattice import guarded_leg_steps, vertical_steps
from showharness_drake.agent.policy import Observation

MAX_GOALS = 20               # a plan longer than this is a bug in the plan


class ShortestCount:
    def _shortest_from_start(self, obs: Observation) -> int:
        """Units in a shortest sequence for this placement from the start pose:
        the plan played out on predicted poses, each goal's object set down
        at its spot. (Re-counted from each first grasp: `_recount_from_grasp`.)"""
        # Per goal: the count up to and with its GRASP.
        total, self._through_grasp = self._count(
            dict(obs.privileged), obs.proprio.ee_setpoint.rotation(),
            self._cell(obs.proprio.ee_setpoint.translation()), ())
        return total

    def _count(self, poses, hand, p, done, held=None) -> tuple[int, list[int]]:
        """Units of the plan's goals after `done` from cell `p`, and the units
        up to and with each goal's GRASP. With `held` (hold offset, held_xy)
        the first goal's object is in the hand at `p` already: only its carry,
        RELEASE and rise count."""
        total, through_grasp = 0, []
        while len(done) < MAX_GOALS and (g := self._plan(poses, done)) is not None:
            if held is None:
                grasp, approach_guard, place, carry_guard = self._targets(g, poses)
                yaw = self._yaw_units(g, poses, hand)
                hand = RotationMatrix(AngleAxis(math.radians(yaw * self._spec.rotation_step_deg),
                                                [0.0, 0.0, 1.0])) @ hand
                total += abs(yaw) + 1 + guarded_leg_steps(p, grasp, approach_guard,
                                                          self._composites, self._fine_only)
                through_grasp.append(total)
            else:
                grasp, (_, _, place, carry_guard) = p, self._targets(g, poses, *held)
                held = None
            if g.hold_lift is not None:
                lift = math.ceil(g.hold_lift / self._f - 1e-9)
                total += 1 + vertical_steps(lift, self._fine_only)
                break   # the object stays in the hand: nothing after it
            total += 1 + guarded_leg_steps(grasp, place, carry_guard, self._composites,
                                           self._fine_only)
            # Where the object ends up: its centre over the spot, resting on the surface.
            spot = g.spot(poses)
            X = poses[g.object_body]
            centre = X.rotation() @ np.asarray(g.object_centre, dtype=float)
            poses[g.object_body] = RigidTransform(
                X.rotation(), [spot[0] - centre[0], spot[1] - centre[1],
                               spot[2] + g.object_half_height - centre[2]])
            place_z = self._origin[2] + place[2] * self._f
            rise = self._rise_cells(place_z, spot[2] + 2 * g.object_half_height)
            total += vertical_steps(rise, self._fine_only)
            p = (place[0], place[1], place[2] + rise)
            done += (g,)
        return total, through_grasp

    def _recount_from_grasp(self, obs: Observation) -> None:
        """The count's carry was a prediction: where the object sits in the
        fingers (the hold) is only known once they closed, and the place and
        carry heights are whole cells of it, so a millimetre off moves them a
        cell. From the first grasp of a goal the rest is counted from the
        measured hold (the oracle carries with it), else an episode could end
        in fewer units than its "shortest"."""
        goal = len(self._done)
        if self._attempts or goal >= len(self._through_grasp):
            return                     # a retry: physics already moved the block
        setpoint = obs.proprio.ee_setpoint
        so_far = self._through_grasp[goal]
        rest, later = self._count(dict(obs.privileged), setpoint.rotation(),
                                  self._cell(setpoint.translation()), self._done,
                                  held=(self._hold_offset, self._held_xy))
        self.shortest_steps = so_far + rest
        self._through_grasp[goal + 1:] = [so_far + n for n in later]
