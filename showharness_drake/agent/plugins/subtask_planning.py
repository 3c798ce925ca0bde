"""Subtask Planning: the current stage of the planner's plan; the model
advances it by declaring the stage complete (`"stage_complete": true`)."""

from showharness_drake.agent.plugins.base import Plugin, Turn


class SubtaskPlanning(Plugin):
    name = "subtask_planning"

    def slots(self, turn: Turn) -> dict[str, str]:
        plan = turn.plan
        stage = plan.current() if plan else None
        if stage is None:
            return {}
        return {"plan": self.text(
            "stage", stage=stage.motion, index=min(plan.index + 1, len(plan.items)),
            count=len(plan.items), target=stage.target, affordance=stage.affordance,
            description=stage.description, completion=stage.completion)}

    def contract_fields(self, turn: Turn) -> str:
        return self.text("contract_field")

    def contract_rules(self, turn: Turn) -> str:
        return self.text("contract_rule")
