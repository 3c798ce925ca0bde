"""FT conditioning (Sec. 5.3): P_min carrying the planner's current subtask
or the task outline, the same text in training and at inference.

A subtask is written `MOTION: target` (`GRASP: block`, `PLACE: plate`): the
stage label and target of a planner stage, and what a demonstrating policy
records in its step rows' `info.subtask` (the oracle, the VLM agent with
Subtask Planning). The outline is the episode's subtasks in order,
numbered. Training (train/samples.py) reads them from the episode folders;
with `subtask` it also adds a DONE sample where one subtask ends and the
next begins, so the model learns to say when a subtask is done, as the
zero-shot agent's DONE completes a stage. At inference (FtPolicy) the
planner role makes the plan once per episode (agent/planner.py, through a
VLM backend); the line shows the current stage, and the model's DONE
advances it until the last stage, whose DONE ends the episode.
"""

from __future__ import annotations

import time

from showharness_drake.agent.minimal_prompt import CONDITIONS, condition_line
from showharness_drake.agent.plan import Plan, Stage
from showharness_drake.agent.planner import Planner

SUBTASK_FIELD = "subtask"     # the step row's info field a demonstrator fills


class MissingSubtask(ValueError):
    pass


def outline_text(subtasks: list[str]) -> str:
    return "; ".join(f"{i}. {s}" for i, s in enumerate(subtasks, 1))


def _distinct(items: list[str]) -> list[str]:
    """Consecutive repeats merged: the subtasks in the order they were worked on."""
    return [s for i, s in enumerate(items) if i == 0 or s != items[i - 1]]


def episode_conditions(episode, kind: str) -> tuple[list[str], dict[int, str]]:
    """(the condition line of each step, {step index: the line of the subtask
    that is complete at that step}) for an episode; all empty for `none`."""
    steps = episode.steps
    if kind not in CONDITIONS:
        raise ValueError(f"unknown P_min condition {kind!r}; choose one of {CONDITIONS}")
    if kind == "none":
        return [""] * len(steps), {}
    subtasks = []
    for index, row in enumerate(steps):
        subtask = (row.get("info") or {}).get(SUBTASK_FIELD)
        if not isinstance(subtask, str) or not subtask.strip():
            raise MissingSubtask(
                f"{episode.path}: step {row.get('step', index)} records no subtask "
                f"(info.{SUBTASK_FIELD}); --condition-on {kind} needs demonstrations by a policy "
                "that names its subtask (the oracle, the VLM agent with Subtask Planning)")
        subtasks.append(subtask.strip())
    if kind == "outline":
        return [condition_line(kind, outline_text(_distinct(subtasks)))] * len(steps), {}
    ends = {i: condition_line(kind, subtasks[i - 1]) for i in range(1, len(subtasks))
            if subtasks[i] != subtasks[i - 1]}
    return [condition_line(kind, s) for s in subtasks], ends


class PlannerAgent:
    """What the Planner calls back, for the ft policy: one backend, its calls
    logged like the VLM agent's (role `planner`)."""

    def __init__(self, backend, views: tuple[str, ...], call_log, event_log):
        from showharness_drake.agent.vlm_policy import VlmOptions
        self.backend, self._views = backend, views
        self.options, self.plugins = VlmOptions(), {}
        self.call_log, self.event_log = call_log, event_log

    def views(self, observation) -> dict:
        return {v: observation.images[v] for v in self._views}

    def json_call(self, role, prompt, images, step):
        from showharness_drake.agent.backends.base import ModelRequest, extract_json_object
        from showharness_drake.agent.vlm_policy import call_model
        request = ModelRequest(role=role, prompt=prompt, images=tuple(images.items()),
                               effort=None, max_tokens=self.options.max_tokens, response="json")
        result, record = call_model(self.backend, request, step)
        obj = extract_json_object(result.text or "")
        record["parsed"] = obj
        self.call_log(record)
        return obj, record


class PlanConditioner:
    """One episode's conditioning line at inference, from the planner's plan."""

    def __init__(self, kind: str, agent: PlannerAgent):
        self.kind, self.agent = kind, agent
        self.plan: Plan | None = None

    def line(self, observation) -> str:
        if self.plan is None:
            start = time.perf_counter()
            self.plan = Planner(self.agent).first_plan(observation)
            self.agent.event_log({"step": observation.step, "event": "condition",
                                  "kind": self.kind, "planner_s": time.perf_counter() - start})
        if self.kind == "outline":
            stages = [i for i in self.plan.items if isinstance(i, Stage)]
            return condition_line(self.kind, outline_text([s.subtask for s in stages]))
        return condition_line(self.kind, self.plan.current().subtask)

    def completes_stage(self, unit: str, step: int) -> bool:
        """A DONE before the plan's last stage completes the stage (subtask
        only): the model is asked again with the next one."""
        plan = self.plan
        if self.kind != "subtask" or unit != "DONE" or plan is None or plan.on_last_stage \
                or plan.finished:
            return False
        done = plan.current()
        plan.advance()
        self.agent.event_log({"step": step, "event": "stage_complete", "stage": done.id,
                              "index": plan.index})
        return True
