"""One arm's share of the two-arm joint form: its own subtask plan.

The paper's dual-arm deployment instantiates the single-arm structure once
per arm. With Subtask Planning on, each arm has its own plan, made by the
same planner role (agent/planner.py) told which arm it plans for, and its own
STAGE / TARGET / AFFORD block in the joint prompt. An arm's DONE completes its
current stage (that arm holds still for the decision); only the DONE of its
last stage finishes the arm. `ArmAgent` is what the Planner calls back
(`options`, `plugins`, `json_call`, `views`, `event_log`).
"""

from __future__ import annotations

from showharness_drake.agent.backends.base import extract_json_object
from showharness_drake.agent.plan import Plan
from showharness_drake.agent.planner import Planner
from showharness_drake.agent.policy import Observation
from showharness_drake.agent.prompting import prompt_sections, render


class ArmAgent:
    def __init__(self, joint, arm: str, other: str):
        self.joint, self.arm = joint, arm
        self.options, self.plugins = joint.options, joint.plugins
        self.plan: Plan | None = None
        note = render(prompt_sections("controller_dual")["planner_arm"],
                      {"label": arm.upper(), "other": other.upper()})
        self.planner = Planner(self, arm_note=note)

    def event_log(self, record: dict) -> None:
        self.joint.event_log({**record, "arm": self.arm})

    def views(self, observation: Observation) -> dict:
        return self.joint.images(observation)

    def json_call(self, role, prompt, images, step):
        """A planner call, logged with the arm it is for."""
        result, record = self.joint._call(role, prompt, images, step, alphabet=None)
        obj = extract_json_object(result.text or "")
        record.update(arm=self.arm, parsed=obj)
        self.joint.call_log(record)
        return obj, record

    def ensure_plan(self, observation: Observation) -> None:
        if self.plan is None:
            self.plan = self.planner.first_plan(observation)

    def completes_stage(self, unit: str, step: int) -> bool:
        """True when `unit` is a DONE that completes a stage before the plan's
        last: the stage advances and the arm holds still this decision."""
        plan = self.plan
        if unit != "DONE" or plan is None or plan.finished or plan.on_last_stage \
                or plan.current() is None:
            return False
        done = plan.current()
        plan.advance()
        self.event_log({"step": step, "event": "stage_complete", "stage": done.id,
                        "index": plan.index})
        return True
