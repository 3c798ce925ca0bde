"""Situated Planning: the plan may end at a deferred question; the model
answers it from the current view (`"resolve": "<answer>"`), and the plugin
then asks the planner to rebuild the rest of the plan from what is visible
(the replanning call, logged as a `replan` event). A DONE while the question
still blocks the way, or in the answer that settles it, asks the controller
again about the plan as it now stands."""

from showharness_drake.agent.planner import whole_task_stage
from showharness_drake.agent.plugins.base import Plugin, Reply, Turn


class SituatedPlanning(Plugin):
    name = "situated_planning"
    plan_questions = True

    # -- behaviour ---------------------------------------------------------------------
    def after_answer(self, agent, turn: Turn, reply: Reply) -> None:
        plan, parsed, step = agent.plan, reply.parsed, turn.observation.step
        if plan is None:
            return
        question = plan.open_question() if parsed.resolve else None
        if question is not None:
            listed = parsed.resolve.lower() in {o.lower() for o in question.options}
            agent.event_log({"step": step, "event": "question_answered",
                             "question": question.question, "answer": parsed.resolve,
                             "foreseen": listed})
            self._replan(agent, turn.observation, question, parsed.resolve)
        if parsed.decision != "DONE" or agent.options.stage_signal != "done":
            return
        if question is not None:
            reply.ask_again = True   # the plan was just rebuilt: ask about its first stage
        elif plan.current() is None:
            agent.event_log({"step": step, "event": "done_with_open_question",
                             "question": plan.open_question().question})
            reply.ask_again = True

    def _replan(self, agent, obs, question, answer: str) -> None:
        """The rest of the plan, rebuilt by the planner from what is visible
        now that the question is answered."""
        progress = self.replan_progress(agent.plan.completed(), question, answer)
        items = agent.planner.ask(obs, progress)
        event = "replan"
        if items is None:
            items, event = whole_task_stage(obs.task), "replan_fallback"
        agent.plan.replace_rest(items)
        agent.stage_changed()
        agent.event_log({"step": obs.step, "event": event, "question": question.question,
                         "answer": answer, "plan": agent.plan.to_json()})

    # -- prompt text -------------------------------------------------------------------
    def slots(self, turn: Turn) -> dict[str, str]:
        question = turn.plan.open_question() if turn.plan else None
        if question is None:
            return {}
        options = (self.text("options", options=", ".join(question.options))
                   if question.options else "")
        return {"situated": self.text("open_question", question=question.question,
                                      options=options)}

    def contract_fields(self, turn: Turn) -> str:
        question = turn.plan.open_question() if turn.plan else None
        return self.text("contract_field") if question else ""

    def planner_slots(self) -> dict[str, str]:
        return {"situated_planning": self.planner_rule()}

    def planner_rule(self) -> str:
        return self.text("planner_rule")

    def replan_progress(self, completed, question, answer: str) -> str:
        """What the planner is told when it is asked for the rest of the plan."""
        done = "; ".join(f"{s.id} ({s.description})" for s in completed) or "none"
        return self.text("progress", completed=done, question=question.question, answer=answer)
