"""Two (or more) independent single-arm agents as one joint policy: each arm's
policy is asked with its own observation, seeing only that arm's views (on
the two-arm rig: the shared view and its own wrist view), unaware of what the
other decides. The baseline the paper's joint policy is compared against."""

from __future__ import annotations

import dataclasses

from showharness_drake.agent.policy import Decision, JointPolicy, Observation, Policy


class IndependentArms(JointPolicy):
    def __init__(self, policies: dict[str, Policy], views: dict[str, list[str]] | None = None):
        if not policies:
            raise ValueError("give at least one arm's policy")
        self._policies = dict(policies)
        self._views = dict(views or {})
        self.arms = tuple(self._policies)
        first = next(iter(self._policies.values()))
        self.name = first.name
        self.privileged = any(p.privileged for p in self._policies.values())
        self.depth_views = tuple(sorted({v for p in self._policies.values()
                                         for v in getattr(p, "depth_views", ())}))

    def policy(self, arm: str) -> Policy:
        return self._policies[arm]

    def reset(self, task: str, seed: int) -> None:
        for policy in self._policies.values():
            policy.reset(task, seed)

    def attach_logs(self, log_call, log_event) -> None:
        for arm, policy in self._policies.items():
            policy.attach_logs(lambda record, arm=arm: log_call({"arm": arm, **record}),
                               lambda record, arm=arm: log_event({"arm": arm, **record}))

    def decide_joint(self, observations: dict[str, Observation]) -> dict[str, Decision]:
        decisions = {}
        for arm, observation in observations.items():
            views = self._views.get(arm)
            if views:
                observation = dataclasses.replace(
                    observation, images={v: observation.images[v] for v in views})
            decisions[arm] = self._policies[arm].decide(observation)
        return decisions

    @property
    def infrastructure_failure(self):
        """The first arm's model-server failure, if one ended the episode."""
        for policy in self._policies.values():
            if policy.infrastructure_failure is not None:
                return policy.infrastructure_failure
        return None

    def stats(self) -> dict | None:
        per_arm = {arm: stats for arm, p in self._policies.items() if (stats := p.stats()) is not None}
        return per_arm or None
