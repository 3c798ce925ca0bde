"""Situated Planning: the plan may leave one decision open; the model
resolves it from the current view (`"resolve": "<option>"`) and the chosen
stages replace the branch without replanning the rest."""

from showharness_drake.agent.plugins.base import Plugin, Turn


class SituatedPlanning(Plugin):
    name = "situated_planning"

    def slots(self, turn: Turn) -> dict[str, str]:
        branch = turn.plan.open_branch() if turn.plan else None
        if branch is None:
            return {}
        return {"situated": self.text("open_question", question=branch.question,
                                      options=", ".join(branch.options))}

    def contract_fields(self, turn: Turn) -> str:
        branch = turn.plan.open_branch() if turn.plan else None
        return self.text("contract_field") if branch else ""

    def planner_rule(self) -> str:
        return self.text("planner_rule")
