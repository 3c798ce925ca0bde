"""The oracle on a two-arm rig: one OraclePolicy per arm, each playing its
arm's plan of the task, coordinated by the task's order: an arm that must
wait for another (the receiving arm of a handover waits for the giver) holds
STILL until that arm has said DONE; arms with nothing between them work at
the same time. An arm whose plan is done goes back to where it started
(up first, then across), out of the other's way, says DONE and holds still
from then on (the DecisionSystem stops asking it)."""

from __future__ import annotations

import numpy as np

from showharness_drake.actions import MOVE_DIRECTIONS, Action, Unit, single
from showharness_drake.agent.policies.oracle import OraclePolicy
from showharness_drake.agent.policies.pull_oracle import PullHoldOracle
from showharness_drake.tasks.task_types import PullAndHoldGoal
from showharness_drake.agent.policy import Decision, JointPolicy, Observation


class JointOracle(JointPolicy):
    name = "oracle"
    privileged = True

    def __init__(self, oracles: dict[str, OraclePolicy], waits_for: dict[str, str] | None = None):
        self._oracles = dict(oracles)
        self._waits_for = dict(waits_for or {})
        unknown = {a for pair in self._waits_for.items() for a in pair} - set(self._oracles)
        if unknown:
            raise ValueError(f"the task's arm order names arms {sorted(unknown)} "
                             f"the rig does not have ({sorted(self._oracles)})")
        self.arms = tuple(self._oracles)
        self.shortest_steps = None   # the arms' sequences overlap in time: no closed form

    def stats(self) -> dict | None:
        found = {arm: o.stats() for arm, o in self._oracles.items() if o.stats() is not None}
        if not found:
            return None
        return {"injected_failures": [{**f, "arm": arm} for arm, st in found.items()
                                      for f in st["injected_failures"]]}

    @classmethod
    def for_task(cls, embodiments: dict, task, failures=lambda salt: None) -> "JointOracle":
        """`failures(salt)`: each arm's FailureSchedule (or None), salted by its index."""
        if task.arm_plans is None:
            raise ValueError(f"task {task.name!r} has no per-arm plans for a two-arm rig")
        missing = sorted(set(task.arm_plans) - set(embodiments))
        if missing:
            raise ValueError(f"task {task.name!r} is written for arms {sorted(task.arm_plans)}; "
                             f"the rig has {sorted(embodiments)}")
        return cls({arm: _arm_oracle(embodiments[arm], plan, failures(i))
                    for i, (arm, plan) in enumerate(task.arm_plans.items())}, task.arm_waits_for)

    def reset(self, task: str, seed: int) -> None:
        for oracle in self._oracles.values():
            oracle.reset(task, seed)
        self._start: dict[str, np.ndarray] = {}
        self._homing: set[str] = set()

    def decide_joint(self, observations: dict[str, Observation]) -> dict[str, Decision]:
        decisions = {}
        for arm, observation in observations.items():
            first = self._waits_for.get(arm)
            # An arm that holds something for another lets the other go once it holds it.
            if (first is not None and first in observations
                    and not getattr(self._oracles[first], "holding", False)):   # still acting
                decisions[arm] = Decision((single(Unit.STILL),), "fine", f"wait for the {first} arm")
            else:
                hold_for = getattr(self._oracles[arm], "hold_for", None)
                if hold_for is not None:
                    self._oracles[arm].partner_done = hold_for not in observations
                decisions[arm] = self._decide(arm, observation)
        return decisions

    def _decide(self, arm: str, observation: Observation) -> Decision:
        oracle = self._oracles[arm]
        position = observation.proprio.ee_setpoint.translation()
        self._start.setdefault(arm, position.copy())
        if arm not in self._homing:
            decision = oracle.decide(observation)
            if decision.actions[0].unit is not Unit.DONE:
                return decision
            self._homing.add(arm)
        return self._home_step(oracle, self._start[arm], position, decision_text="back to the start")

    @staticmethod
    def _home_step(oracle: OraclePolicy, start, position, decision_text: str) -> Decision:
        """One unit toward the start setpoint on the oracle's lattice: up or down
        first, then the horizontal axis with most to go; DONE once there."""
        spec = oracle.embodiment
        cells = spec.R_E.T @ (start - position) / spec.fine_step
        order = [2] + sorted((0, 1), key=lambda i: -abs(cells[i]))
        for axis in order:
            n = int(round(cells[axis]))
            if n:
                d = [0, 0, 0]
                d[axis] = 1 if n > 0 else -1
                unit = next(u for u, v in MOVE_DIRECTIONS.items() if v == tuple(d))
                return Decision((Action((unit,)),), "coarse" if abs(n) >= 2 else "fine", decision_text)
        return Decision((single(Unit.DONE),), "fine", "plan done, back at the start")


def _arm_oracle(embodiment, plan, failures=None) -> OraclePolicy:
    """An arm's oracle for its part of the task: a plan of pick-and-places,
    or pulling a handle and holding it (PullAndHoldGoal)."""
    if isinstance(plan, PullAndHoldGoal):
        return PullHoldOracle(embodiment, plan, failures)
    return OraclePolicy(embodiment, plan=plan, failures=failures)
