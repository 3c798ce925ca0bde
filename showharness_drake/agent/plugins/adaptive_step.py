"""Adaptive Step: the fine step once the target is in the wrist view, the
coarse step while it is not (the model's WRIST answer decides)."""

from showharness_drake.agent.plugins.base import Plugin, Reply, Turn


class AdaptiveStep(Plugin):
    name = "adaptive_step"
    needs_wrist_check = True
    varies_step = True

    def after_answer(self, agent, turn: Turn, reply: Reply) -> None:
        reply.step = self.step_for(reply.parsed.wrist_visible)

    def slots(self, turn: Turn) -> dict[str, str]:
        spec = turn.embodiment
        return {"adaptive_step": self.text("rule" if turn.wrist_sent else "rule_near", fine_cm=f"{100 * spec.fine_step:.0f}",
                                           coarse_cm=f"{100 * spec.coarse_step:.0f}")}

    @staticmethod
    def step_for(wrist_visible: bool | None) -> str:
        """Coarse only when the model said the target is out of the wrist
        view (or, with the AgentView alone, far)."""
        return "coarse" if wrist_visible is False else "fine"
