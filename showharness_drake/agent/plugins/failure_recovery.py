"""Failure Recovery: grasp failures from the measured finger width.

empty: closed on nothing -> reopen, roll the plan back to the grasp stage;
lost: the held object slipped out -> the same; unverified: GRASP did not
close the fingers; unsettled: the closed width is still changing. The note
for the situation goes into the next controller prompt.
"""

from showharness_drake.actions import Unit
from showharness_drake.agent.plugins.base import Plugin, Turn

EMPTY_WIDTH = 0.004       # m: fingers this close hold nothing
OPEN_FRACTION = 0.9       # closed fingers still this open: the grasp did not happen
UNSETTLED_WIDTH = 0.002   # m of width change between decisions while closed

EMPTY = "empty_grasp"
LOST = "lost_grasp"
UNVERIFIED = "unverified_grasp"
UNSETTLED = "unsettled"
FAILURES_THAT_REOPEN = (EMPTY, LOST)


class FailureRecovery(Plugin):
    name = "failure_recovery"

    def assess(self, turn: Turn) -> str | None:
        """The failure this observation shows, if any (updates memory)."""
        obs, memory = turn.observation, turn.memory
        if not obs.proprio.gripper_closed:
            memory.holding_width = None
            memory.width_after_grasp = None
            return None
        width = obs.proprio.gripper_width
        just_grasped = bool(obs.history) and obs.history[-1].action.unit is Unit.GRASP
        if width < EMPTY_WIDTH:
            return LOST if memory.holding_width is not None and not just_grasped else EMPTY
        if width > OPEN_FRACTION * turn.embodiment.gripper_open_width:
            return UNVERIFIED
        previous = memory.width_after_grasp
        memory.width_after_grasp = width
        if previous is not None and abs(width - previous) > UNSETTLED_WIDTH:
            return UNSETTLED
        memory.holding_width = width
        return None

    def slots(self, turn: Turn) -> dict[str, str]:
        if turn.memory.recovery is None:
            return {}
        return {"recovery": self.text("context", note=self.text(turn.memory.recovery))}
