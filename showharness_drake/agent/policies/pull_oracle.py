"""The oracle's part for an arm that opens a drawer and holds it
(PullAndHoldGoal): the approach to the handle and the GRASP are the
pick-and-place oracle's (the handle is the "object"); then it pulls the
handle by the goal's displacement at the grasp height, one axis at a time,
and holds still (STILL) until the joint oracle says the arm it holds for is
done (`partner_done`); then it lets go and rises clear of the drawer's
front, and the joint oracle takes it home.

An empty grasp reopens and goes again, as for a pick; a handle that left the
hand while pulling (more than DROP_DISTANCE from where it sat in it) the
same: approach, grasp, pull the rest of the way.
"""

from __future__ import annotations

import numpy as np

from showharness_drake.actions import Unit, single
from showharness_drake.agent.policies.oracle import (
    DROP_DISTANCE, EMPTY_GRASP_WIDTH, MAX_GRASP_ATTEMPTS, OraclePolicy)
from showharness_drake.agent.policy import Decision, Observation
from showharness_drake.embodiment import EmbodimentSpec
from showharness_drake.tasks.task_types import PullAndHoldGoal


class PullHoldOracle(OraclePolicy):
    def __init__(self, embodiment: EmbodimentSpec, goal: PullAndHoldGoal, failures=None):
        self._pull_goal = goal
        super().__init__(embodiment, goal.grasp, failures=failures)
        self.hold_for = goal.hold_for

    def reset(self, task: str, seed: int) -> None:
        super().reset(task, seed)
        self.partner_done = False    # set by the joint oracle before each decision
        self._pulled_to = None       # where the handle is to be, once first grasped (world)
        self._pull_cell = None       # the setpoint's lattice cell that puts it there

    @property
    def holding(self) -> bool:
        """The drawer is open and held: the arm that waits for this one may go."""
        return self._phase in ("holding", "released")

    def _play(self, g, obs: Observation) -> Decision | None:
        if self._phase == "approach":
            return super()._play(g, obs)        # to the handle, then GRASP
        poses, setpoint = obs.privileged, obs.proprio.ee_setpoint
        handle = poses[g.object_body] @ np.asarray(g.grasp_point, dtype=float)
        if self._phase == "grasping":
            if obs.proprio.gripper_width < EMPTY_GRASP_WIDTH:
                return self._retry_empty_grasp()
            self._in_hand = handle - obs.proprio.ee_pose.translation()
            if self._pulled_to is None:
                self._pulled_to = handle[:2] + np.asarray(self._pull_goal.pull, dtype=float)
            # The setpoint's cell that brings the handle there, at the grasp height.
            at = setpoint.translation()
            self._pull_cell = self._cell([*(self._pulled_to - handle[:2] + at[:2]), at[2]])
            self._phase = "pulling"
        if self._phase == "pulling":
            slip = handle - obs.proprio.ee_pose.translation() - self._in_hand
            if np.linalg.norm(slip) > DROP_DISTANCE:
                self._attempts += 1
                self._gave_up = self._attempts >= MAX_GRASP_ATTEMPTS
                self._phase = "approach"
                return Decision((single(Unit.RELEASE),), "fine", "the handle slipped out: grasp it again",
                                info={"recovery": "lost_grasp"})
            p = self._cell(setpoint.translation())
            for axis in (0, 1):
                n = self._pull_cell[axis] - p[axis]
                if n:
                    k = 2 if abs(n) >= 2 and not self._fine_only else 1
                    d = [0, 0, 0]
                    d[axis] = k if n > 0 else -k
                    return self._move(p, (tuple(d), k), "pull the drawer open")
            self._phase = "holding"
        if self._phase == "holding":
            if not self.partner_done:
                return Decision((single(Unit.STILL),), "fine",
                                f"hold the drawer open for the {self.hold_for} arm")
            self._phase = "released"
            self._placed_top = (poses[g.object_body].translation()[2]
                                + self._pull_goal.release_top)
            return Decision((single(Unit.RELEASE),), "fine", "the other arm is done: let go")
        return super()._play(g, obs)            # released: rise clear, then done
