"""The planner role: the subtask plan made from the task (and the outline of
a demonstration video, when one is given), asked for with the plugins'
planner text. Subtask Planning makes the first plan with it, Situated
Planning the rest of the plan once its question is answered."""

from __future__ import annotations

import json

from showharness_drake.agent.plan import Plan, PlanError
from showharness_drake.agent.policy import Observation
from showharness_drake.agent.prompting import prompt_text, render, repair_prompt


def whole_task_stage(task: str) -> list:
    """One stage that is the whole task, so control can go on without a plan."""
    return Plan.items_from_json({"subgoals": [{
        "id": "task", "target": task, "affordance": "the object named in the task",
        "motion": "GRASP", "description": task,
        "completion": "the task is visibly done"}]}, allow_questions=False)


class Planner:
    """One episode's planner calls, made through the agent (a VlmPolicy)."""

    def __init__(self, agent, arm_note: str = ""):
        self.agent = agent
        self.arm_note = arm_note      # the two-arm joint form: which arm this plan is for
        self.demo_outline: str | None = None

    def _analyse_demo(self, obs: Observation) -> None:
        frames = self.agent.options.demo_frames
        prompt = render(prompt_text("analyst"), {"num_frames": len(frames)})
        images = {f"demo_{i:02d}": f for i, f in enumerate(frames)}
        outline, _ = self.agent.json_call("analyst", prompt, images, obs.step)
        self.demo_outline = json.dumps(outline) if outline else None
        self.agent.event_log({"step": obs.step, "event": "demo_outline", "outline": outline})

    def prompt(self, task: str, progress: str = "") -> str:
        values = {"task": task, "arm": self.arm_note, "progress": progress, "situated_planning": "",
                  "video_ref": (render(prompt_text("video_ref"), {"outline": self.demo_outline})
                                if self.demo_outline else "")}
        for plugin in self.agent.plugins.values():
            values.update(plugin.planner_slots())
        return render(prompt_text("planner"), values)

    def ask(self, obs: Observation, progress: str = "") -> list | None:
        """The planner's items, after one repair request; None if both were unusable."""
        prompt = self.prompt(obs.task, progress)
        questions = any(p.plan_questions for p in self.agent.plugins.values())
        for attempt in range(2):
            data, record = self.agent.json_call("planner", prompt, self.agent.views(obs), obs.step)
            try:
                return Plan.items_from_json(data, questions)
            except PlanError as e:
                prompt = repair_prompt(prompt, str(e), record["answer"],
                                       "Return the JSON plan only.")
        return None

    def first_plan(self, obs: Observation) -> Plan:
        """The episode's plan (the whole task as one stage when the planner failed)."""
        if self.agent.options.demo_frames and self.demo_outline is None:
            self._analyse_demo(obs)
        items = self.ask(obs)
        if items is None:
            plan = Plan(whole_task_stage(obs.task))
            self.agent.event_log({"step": obs.step, "event": "plan_fallback", "plan": plan.to_json()})
        else:
            plan = Plan(items)
            self.agent.event_log({"step": obs.step, "event": "plan", "plan": plan.to_json()})
        return plan
