"""Two simple policies: `scripted` plays a fixed token list, `random` draws
units uniformly (seeded). Neither looks at the images."""

from __future__ import annotations

import numpy as np

from showharness_drake.actions import Action, Unit, parse_action, single
from showharness_drake.agent.policy import Decision, Observation, Policy
from showharness_drake.embodiment import parse_step


class ScriptedPolicy(Policy):
    """Plays `tokens` in order (each 'TOKEN' or 'TOKEN@coarse' / 'TOKEN@0.01'),
    then DONE."""

    name = "scripted"
    privileged = False

    def __init__(self, tokens: list[str], default_step: str | float = "fine"):
        self._plan: list[tuple[Action, str | float]] = []
        for token in tokens:
            text, _, step = token.partition("@")
            try:  # refused here, before any episode folder exists
                self._plan.append((parse_action(text), parse_step(step or default_step)))
            except ValueError as e:
                raise ValueError(f"--tokens {token!r}: {e}") from None
        self._index = 0

    def reset(self, task: str, seed: int) -> None:
        self._index = 0

    def decide(self, observation: Observation) -> Decision:
        if self._index >= len(self._plan):
            return Decision((single(Unit.DONE),), "fine", "script finished")
        action, step = self._plan[self._index]
        self._index += 1
        return Decision((action,), step, f"script step {self._index}")


RANDOM_UNITS = (Unit.MV_FWD, Unit.MV_BACK, Unit.MV_LEFT, Unit.MV_RIGHT, Unit.MV_UP,
                Unit.MV_DOWN, Unit.ROTATE_CW, Unit.ROTATE_CCW, Unit.GRASP, Unit.RELEASE)


class RandomPolicy(Policy):
    """Uniform over the motion and gripper units (never DONE), random step size."""

    name = "random"
    privileged = False

    def __init__(self, seed: int = 0):
        self._rng = np.random.default_rng(seed)

    def reset(self, task: str, seed: int) -> None:
        self._rng = np.random.default_rng(seed)

    def decide(self, observation: Observation) -> Decision:
        unit = RANDOM_UNITS[self._rng.integers(len(RANDOM_UNITS))]
        step = ("fine", "coarse")[self._rng.integers(2)]
        return Decision((single(unit),), step, "random")
