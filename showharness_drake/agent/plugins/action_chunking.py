"""Action Chunking: while the target is far (WRIST/NEAR: NO) the model may plan
`PLAN: M1, M2, ...`; the moves run open-loop before the next query."""

from showharness_drake.actions import parse_action
from showharness_drake.agent.plugins.base import Plugin, Reply, Turn

DEFAULT_CHUNK = 3


class ActionChunking(Plugin):
    name = "action_chunking"
    needs_wrist_check = True

    def __init__(self, step_num: int = DEFAULT_CHUNK):
        self.step_num = step_num

    @classmethod
    def from_options(cls, options):
        return cls(options.chunk_size)

    def after_answer(self, agent, turn: Turn, reply: Reply) -> None:
        """The planned moves replace the answered one when the target is far,
        the plan starts with that move and holds nothing but moves."""
        parsed = reply.parsed
        if (parsed.wrist_visible is False and len(parsed.plan) > 1
                and parsed.plan[0] == parsed.decision):
            moves = [parse_action(m) for m in parsed.plan[:self.step_num]]
            if all(m.is_move for m in moves):
                reply.actions = tuple(moves)

    def slots(self, turn: Turn) -> dict[str, str]:
        return {"action_chunk": self.text("plan", turn, step_num=self.step_num, check=turn.check)}
