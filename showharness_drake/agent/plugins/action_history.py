"""Action History: the last few units, newest first, with the rules that
stop the model from oscillating."""

from showharness_drake.agent.plugins.base import Plugin, Turn

DEFAULT_LENGTH = 5


class ActionHistory(Plugin):
    name = "action_history"

    def __init__(self, length: int = DEFAULT_LENGTH):
        self.length = length

    @classmethod
    def from_options(cls, options):
        return cls(options.history_length)

    def slots(self, turn: Turn) -> dict[str, str]:
        recent = list(reversed(turn.memory.recent[-self.length:])) if self.length > 0 else []
        return {"history": self.text("recent", moves=", ".join(recent) if recent else "none"),
                "history_rules": self.text("rules", turn)}
