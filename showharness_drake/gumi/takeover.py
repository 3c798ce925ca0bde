"""The policy GUMI hands the episode: the person's queue (QueuedPolicy
"human"), or a policy the person watches, pauses and takes over from.

Each unit is its own decision, so a pause or a take-over lands between any
two units (also inside a model's open-loop chunk), and each records who chose
it in `info["source"]`: `human` or the policy's name. Pauses, take-overs and
hand-backs are events in the episode's events.jsonl.

JointTakeoverPolicy is the same for a rig of several arms: one decision is
one unit per arm (`{arm: Decision}`), from the person's QueuedJointPolicy or
from a joint policy's `decide_joint`."""

from __future__ import annotations

import collections
import dataclasses
import time

from showharness_drake.agent.policies.queued import QueuedJointPolicy, QueuedPolicy
from showharness_drake.agent.policy import AwaitingInput, Decision, Observation, Policy

HUMAN = "human"
DRIVING, PAUSED, TAKEN_OVER = "policy", "paused", "human"


class TakeoverPolicy(Policy):
    def __init__(self, inner=None):
        self.inner = inner
        self.human = QueuedPolicy(HUMAN)
        self.name = inner.name if inner is not None else HUMAN
        self.privileged = bool(getattr(inner, "privileged", False))
        self.mode = DRIVING if inner is not None else TAKEN_OVER
        self.waiting = False                  # the last decide() found nothing to do
        self._chunk: collections.deque[Decision] = collections.deque()
        self._log_event = lambda record: None
        self._next_step = 0                   # the step a mode change happens before
        self._time = 0.0

    # -- the Policy protocol -------------------------------------------------------------
    def reset(self, task: str, seed: int) -> None:
        self.human.reset(task, seed)
        self._chunk.clear()
        if self.inner is not None:
            self.inner.reset(task, seed)
            self.mode = DRIVING

    def attach_logs(self, log_call, log_event) -> None:
        self._log_event = log_event
        if self.inner is not None:
            self.inner.attach_logs(log_call, log_event)

    def decide(self, observation: Observation) -> Decision:
        self._next_step, self._time = observation.step, observation.time
        self.waiting = False
        try:
            decision = self._decide(observation)
        except AwaitingInput:
            self.waiting = True
            raise
        self._next_step = observation.step + 1
        return decision

    def _decide(self, observation: Observation) -> Decision:
        if self.mode == TAKEN_OVER or self.human.pending:
            decision = self.human.decide(observation)
            return dataclasses.replace(decision, info={**decision.info, "source": HUMAN})
        if self.mode == PAUSED:
            self.human.last_observation = observation
            raise AwaitingInput()
        return self._from_policy(observation)

    def _from_policy(self, observation: Observation) -> Decision:
        if not self._chunk:
            decision = self.inner.decide(observation)
            for i, action in enumerate(decision.actions):
                self._chunk.append(Decision(
                    (action,), decision.step, decision.reasoning if i == 0 else
                    f"(unit {i + 1} of the chunk) {decision.reasoning}",
                    {**(decision.info if i == 0 else {}), "source": self.inner.name}))
        return self._chunk.popleft()

    def stats(self):
        return self.inner.stats() if self.inner is not None else None

    @property
    def shortest_steps(self):
        return self.inner.shortest_steps if self.inner is not None else None

    # -- the person ----------------------------------------------------------------------
    def submit(self, decision: Decision) -> None:
        """A unit from the person: in policy mode that is a take-over."""
        if self.inner is not None and self.mode != TAKEN_OVER:
            self.set_mode(TAKEN_OVER)
        self.human.submit(decision)

    def set_mode(self, mode: str) -> None:
        if self.inner is None:
            if mode != TAKEN_OVER:
                raise ValueError("no policy drives this session (start gumi with --policy)")
            return
        if mode == self.mode:
            return
        event = {(DRIVING, PAUSED): "pause", (PAUSED, DRIVING): "resume",
                 (DRIVING, TAKEN_OVER): "take_over", (PAUSED, TAKEN_OVER): "take_over",
                 (TAKEN_OVER, DRIVING): "hand_back", (TAKEN_OVER, PAUSED): "pause"}[(self.mode, mode)]
        if mode == DRIVING:
            self._chunk.clear()                 # the policy looks afresh after a take-over
        self.mode = mode
        self._log_event({"event": event, "step": self._next_step, "time": self._time,
                         "wall": time.time(), "policy": self.inner.name})

    @property
    def pending(self) -> int:
        return self.human.pending


class JointTakeoverPolicy(TakeoverPolicy):
    """TakeoverPolicy for a rig of several arms. A joint policy's chunk (a
    multi-unit Decision per arm) is split into joint decisions of one unit per
    arm; an arm whose chunk ran out holds still, as the DecisionSystem does."""

    def __init__(self, arms: tuple[str, ...], inner=None):
        super().__init__(inner)
        self.human = QueuedJointPolicy(tuple(arms), HUMAN)
        self._chunk: collections.deque[dict[str, Decision]] = collections.deque()

    def decide(self, observation: Observation) -> Decision:
        raise TypeError("a rig of several arms is asked decide_joint")

    def decide_joint(self, observations: dict[str, Observation]) -> dict[str, Decision]:
        first = next(iter(observations.values()))
        self._next_step, self._time = first.step, first.time
        self.waiting = False
        try:
            decisions = self._decide_joint(observations)
        except AwaitingInput:
            self.waiting = True
            raise
        self._next_step = first.step + 1
        return decisions

    def _decide_joint(self, observations: dict[str, Observation]) -> dict[str, Decision]:
        if self.mode == TAKEN_OVER or self.human.pending:
            decisions = self.human.decide_joint(observations)
            return {arm: dataclasses.replace(d, info={**d.info, "source": HUMAN})
                    for arm, d in decisions.items()}
        if self.mode == PAUSED:
            self.human.last_observations = dict(observations)
            raise AwaitingInput()
        if not self._chunk:
            answer = self.inner.decide_joint(observations)
            length = max((len(d.actions) for d in answer.values()), default=0)
            for i in range(length):
                self._chunk.append({arm: Decision(
                    (d.actions[i],), d.step, d.reasoning if i == 0 else
                    f"(unit {i + 1} of the chunk) {d.reasoning}",
                    {**(d.info if i == 0 else {}), "source": self.inner.name})
                    for arm, d in answer.items() if i < len(d.actions)})
            if not self._chunk:
                return {}
        return {arm: d for arm, d in self._chunk.popleft().items() if arm in observations}

    def submit(self, decisions: dict[str, Decision]) -> None:
        if self.inner is not None and self.mode != TAKEN_OVER:
            self.set_mode(TAKEN_OVER)
        self.human.submit(decisions)
