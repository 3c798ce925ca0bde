"""Failure Recovery: grasp failures from the measured finger width.

empty: closed on nothing -> reopen, roll the plan back to the grasp stage;
lost: the held object slipped out -> the same; unverified: GRASP did not
close the fingers; unsettled: the closed width is still changing. The note
for the situation goes into the next controller prompt (after a reopen, the
first prompt after it), and the empty GRASP shows as `GRASP(empty)` among
the recent moves.

not_reached: the last move or turn was not made (the DecisionSystem measured
it, agent/execution.py): the note says how far the hand got; the recent
moves show the unit as `MV_LEFT(not reached)`.
"""

import numpy as np

from showharness_drake.actions import Unit, single
from showharness_drake.agent.plugins.base import Plugin, Turn
from showharness_drake.agent.policy import Decision

EMPTY_WIDTH = 0.004       # m: fingers this close hold nothing
OPEN_FRACTION = 0.9       # closed fingers still this open: the grasp did not happen
UNSETTLED_WIDTH = 0.002   # m of width change between decisions while closed

EMPTY = "empty_grasp"
LOST = "lost_grasp"
UNVERIFIED = "unverified_grasp"
UNSETTLED = "unsettled"
NOT_REACHED = "not_reached"
FAILURES_THAT_REOPEN = (EMPTY, LOST)


class FailureRecovery(Plugin):
    name = "failure_recovery"

    def __init__(self):
        self.pending: str | None = None   # a reopening failure, told in the next prompt

    def observe(self, agent, turn: Turn) -> Decision | None:
        found = self.assess(turn)
        if found in FAILURES_THAT_REOPEN:
            turn.memory.recovery = found
            return self._reopen(agent, turn, found)
        turn.memory.recovery = found or self.pending or _not_reached(turn)
        self.pending = None
        return None

    def _reopen(self, agent, turn: Turn, kind: str) -> Decision:
        obs = turn.observation
        for entry in reversed(obs.history):
            if entry.action.unit is Unit.GRASP:
                turn.memory.empty_grasps.add(entry.step)
                break
        self.pending = kind
        rolled = agent.plan.roll_back_to_grasp() if agent.plan else False
        if rolled:
            agent.stage_changed()
        agent.event_log({"step": obs.step, "event": "failure_recovery", "failure": kind,
                         "rolled_back_to": agent.plan.index if rolled else None})
        return Decision((single(Unit.RELEASE),), "fine",
                        f"failure recovery: {kind.replace('_', ' ')}; reopening",
                        info={"recovery": kind})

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
        if turn.memory.recovery == NOT_REACHED:
            note = self.text(NOT_REACHED, turn, **_how_far(turn.observation.history[-1].result))
        else:
            note = self.text(turn.memory.recovery)
        return {"recovery": self.text("context", note=note)}


def _not_reached(turn: Turn) -> str | None:
    history = turn.observation.history
    last = history[-1].result if history else None
    return NOT_REACHED if last is not None and last.not_reached else None


def _how_far(result) -> dict[str, str]:
    """What the hand made of the unit, and what was asked."""
    if result.applied_rotation_deg:
        return {"made": f"{abs(result.measured_rotation_deg):.0f} deg",
                "asked": f"{abs(result.applied_rotation_deg):.0f} deg"}
    moved = float(np.linalg.norm(result.measured_translation))
    asked = float(np.linalg.norm(result.applied_translation))
    return {"made": f"{100 * moved:.1f} cm", "asked": f"{100 * asked:.1f} cm"}
