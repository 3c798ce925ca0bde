"""Subtask Planning: the current stage of the planner's plan.

Before the first controller call of an episode the planner makes the plan
(agent/planner.py). By default the stage is completed as in the paper's
contract: the model says DONE when the stage's `DONE WHEN` holds; the plugin
then moves to the next stage and has the controller asked again, and only a
DONE in the last stage ends the episode. With `stage_signal="field"` (the
project's earlier form) the contract carries `"stage_complete"` instead, a
stage may advance in the same answer as a move, and any DONE ends the episode.
"""

from showharness_drake.agent.plugins.base import Plugin, Reply, Turn

STAGE_SIGNALS = ("done", "field")


class SubtaskPlanning(Plugin):
    name = "subtask_planning"

    def __init__(self, stage_signal: str = "done"):
        if stage_signal not in STAGE_SIGNALS:
            raise ValueError(f"unknown stage_signal {stage_signal!r}; choose one of {STAGE_SIGNALS}")
        self.stage_signal = stage_signal

    @classmethod
    def from_options(cls, options):
        return cls(options.stage_signal)

    # -- behaviour ---------------------------------------------------------------------
    def before_call(self, agent, observation, images):
        if agent.plan is None:
            agent.plan = agent.planner.first_plan(observation)
            agent.stage_changed()
        return images

    def after_answer(self, agent, turn: Turn, reply: Reply) -> None:
        plan, parsed = agent.plan, reply.parsed
        if plan is None:
            return
        if self.stage_signal == "field":
            # The earlier contract: a stage may complete in the same answer as a move.
            if (parsed.stage_complete and parsed.resolve is None
                    and plan.current() is not None and not plan.finished):
                self._complete(agent, turn)
        elif (parsed.decision == "DONE" and not (parsed.resolve and plan.open_question())
              and plan.current() is not None and not plan.on_last_stage and not plan.finished):
            # A DONE completes the stage and the next one is asked about; a DONE
            # that answers the open question is Situated Planning's.
            self._complete(agent, turn)
            reply.ask_again = True

    @staticmethod
    def _complete(agent, turn: Turn) -> None:
        done = agent.plan.current()
        agent.plan.advance()
        agent.stage_changed()
        agent.event_log({"step": turn.observation.step, "event": "stage_complete",
                         "stage": done.id, "index": agent.plan.index})

    # -- prompt text -------------------------------------------------------------------
    def slots(self, turn: Turn) -> dict[str, str]:
        plan = turn.plan
        stage = plan.current() if plan else None
        if stage is None:
            return {}
        done = self.stage_signal == "done"
        out = {"plan": self.text(
            "stage", stage=stage.motion, index=min(plan.index + 1, len(plan.items)),
            count=len(plan.items), target=stage.target, affordance=stage.affordance,
            description=stage.description, completion=stage.completion,
            label="DONE WHEN" if done else "COMPLETE WHEN")}
        if done:
            out["done_rule"] = self.text("done_rule")
        return out

    def contract_fields(self, turn: Turn) -> str:
        return self.text("contract_field") if self.stage_signal == "field" else ""

    def contract_rules(self, turn: Turn) -> str:
        return self.text("contract_rule") if self.stage_signal == "field" else ""
