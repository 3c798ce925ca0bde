"""A policy fed from outside the diagram: a person at the keyboard (GUMI), a
Gymnasium agent, a script stepping an EpisodeSession.

`submit()` queues decisions; `decide()` hands out the oldest, and with none
queued raises AwaitingInput, which pauses the simulation until the caller
submits one and advances again (see episode.EpisodeSession)."""

from __future__ import annotations

import collections

from showharness_drake.agent.policy import AwaitingInput, Decision, JointPolicy, Observation, Policy


class QueuedPolicy(Policy):
    privileged = False

    def __init__(self, name: str = "human"):
        self.name = name
        self._pending: collections.deque[Decision] = collections.deque()
        self.last_observation: Observation | None = None

    def reset(self, task: str, seed: int) -> None:
        self._pending.clear()
        self.last_observation = None

    def submit(self, decision: Decision) -> None:
        self._pending.append(decision)

    @property
    def pending(self) -> int:
        return len(self._pending)

    def decide(self, observation: Observation) -> Decision:
        self.last_observation = observation
        if not self._pending:
            raise AwaitingInput()
        return self._pending.popleft()


class QueuedJointPolicy(JointPolicy):
    """The same for a rig of several arms: `submit({arm: Decision})` queues one
    joint decision; `decide_joint` hands it out for the arms still acting
    (an arm left out holds still) and raises AwaitingInput with none queued."""

    privileged = False

    def __init__(self, arms: tuple[str, ...], name: str = "human"):
        self.name = name
        self.arms = tuple(arms)
        self._pending: collections.deque[dict[str, Decision]] = collections.deque()
        self.last_observations: dict[str, Observation] = {}

    def reset(self, task: str, seed: int) -> None:
        self._pending.clear()
        self.last_observations = {}

    def submit(self, decisions: dict[str, Decision]) -> None:
        unknown = sorted(set(decisions) - set(self.arms))
        if unknown:
            raise ValueError(f"arms {unknown} are not this rig's {list(self.arms)}")
        self._pending.append(dict(decisions))

    @property
    def pending(self) -> int:
        return len(self._pending)

    def decide_joint(self, observations: dict[str, Observation]) -> dict[str, Decision]:
        self.last_observations = dict(observations)
        if not self._pending:
            raise AwaitingInput()
        decisions = self._pending.popleft()
        return {arm: d for arm, d in decisions.items() if arm in observations}
