"""The two-arm joint form of the zero-shot agent (the paper's dual-arm
deployment): one model call per decision sees every view (the shared
AgentView, then each arm's wrist view) and names one unit per arm, STILL for
an idle arm. Its controller prompt instantiates the single-arm structure once
per arm (its plan's STAGE / TARGET / AFFORD block, gripper state,
proprioception and recent moves, from the same plugins the single-arm
VlmPolicy uses; the plans: agent/joint_arms.py) under one set of direction
rules and the dual output contract (vlm_policy.dual_arm_contract, read by
answers.parse_dual_answer). No line names something the prompt does not
define: without plans the texts speak of what an arm is working on, not of
its TARGET.

An arm that said DONE is no longer asked for (the DecisionSystem leaves it
out): the prompt says it is finished and whatever the model still answers
for it is logged and ignored. A malformed answer gets one repair request,
then both arms hold STILL (logged). The per-arm plugins are the ones this
form takes (JOINT_PLUGINS); situated planning, chunking, adaptive steps,
visual prompts and failure recovery rest on one WRIST answer or one plan
question per call and belong to the single-arm agent, played per arm by the
independent form (agent/policies/independent.py).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from showharness_drake.actions import Unit, parse_action, single
from showharness_drake.agent.answer_schema import contract_schema
from showharness_drake.agent.answers import (
    AnswerTally, DualAnswer, MalformedAnswer, parse_dual_answer)
from showharness_drake.agent.backends.base import BackendError, ModelRequest
from showharness_drake.agent.backends.usage import UsageMeter
from showharness_drake.agent.joint_arms import ArmAgent
from showharness_drake.agent.plugins import build_plugins
from showharness_drake.agent.plugins.base import Memory, Turn
from showharness_drake.agent.policy import Decision, JointPolicy, Observation
from showharness_drake.agent.prompting import prompt_sections, render, repair_prompt
from showharness_drake.agent.vlm_policy import (VlmOptions, alphabet_for, call_model,
                                                dual_arm_contract, rotation_rule)
from showharness_drake.embodiment import EmbodimentSpec

# The plugins instantiated per arm (its plan and its state); also the default.
JOINT_PLUGINS = frozenset({"multi_view", "proprioception", "action_history", "subtask_planning"})
# The arm names the dual contract's fields are.
ARMS = ("left", "right")
# Only these representations name the units the dual contract's fields take.
REPRESENTATIONS = ("names_conventions", "names_only")
STILL = "STILL"


class JointVlmPolicy(JointPolicy):
    name = "vlm"
    privileged = False

    def __init__(self, backend, embodiments: dict[str, EmbodimentSpec],
                 views: dict[str, list[str]], options: VlmOptions = VlmOptions(plugins=JOINT_PLUGINS),
                 call_log=None, event_log=None):
        self.alphabet = self.check(embodiments, options)
        self.backend = backend
        self.options = options
        self.arms = ARMS
        self.embodiments = dict(embodiments)
        reference = options.reference_view
        # Each arm's own views other than the shared reference view: its wrist view.
        self.wrist_views = {arm: tuple(v for v in views.get(arm, ()) if v != reference)
                            for arm in ARMS}
        self.plugins = build_plugins(options)
        self.call_log = call_log or (lambda record: None)
        self.event_log = event_log or (lambda record: None)
        self.reset("", 0)

    @staticmethod
    def check(embodiments: dict[str, EmbodimentSpec], options: VlmOptions) -> tuple[str, ...]:
        """The units both arms are offered; a ValueError when this rig or
        these options cannot be played in the joint form."""
        if set(embodiments) != set(ARMS):
            raise ValueError(f"the joint form answers for arms {list(ARMS)}; this rig has "
                             f"{sorted(embodiments)}: use the independent form (--arms independent)")
        unsupported = set(options.plugins) - JOINT_PLUGINS
        if unsupported:
            raise ValueError(f"the joint form takes the plugins {sorted(JOINT_PLUGINS)}, not "
                             f"{sorted(unsupported)}: leave them out, or play one agent per arm "
                             "(--arms independent)")
        if options.representation not in REPRESENTATIONS:
            raise ValueError(f"the joint form shows the units by name ({', '.join(REPRESENTATIONS)}), "
                             f"not {options.representation!r}")
        alphabets = {alphabet_for(embodiments[arm], options.rotation) for arm in ARMS}
        if len(alphabets) != 1:
            raise ValueError("the two arms offer different units; one joint answer cannot name both")
        return alphabets.pop()

    def attach_logs(self, call_log, event_log) -> None:
        self.call_log, self.event_log = call_log, event_log

    @property
    def wrist_sent(self) -> bool:
        return any(p.sends_wrist_view for p in self.plugins.values())

    def reset(self, task: str, seed: int) -> None:
        self.arm_agents = {arm: ArmAgent(self, arm, other)
                           for arm, other in zip(ARMS, reversed(ARMS))}
        self.tally = AnswerTally()
        self.usage = UsageMeter()
        self.infrastructure_failure: BackendError | None = None

    def stats(self) -> dict:
        return self.tally.stats(self.usage)

    # -- what is sent ------------------------------------------------------------------
    def images(self, observation: Observation) -> dict[str, np.ndarray]:
        """The shared reference view first, then each arm's wrist view in arm
        order (with Multi-View Guidance; the reference view alone without)."""
        names = [self.options.reference_view]
        if self.wrist_sent:
            names += [v for arm in self.arms for v in self.wrist_views[arm]]
        missing = [n for n in names if n not in observation.images]
        if missing:
            raise ValueError(f"views {missing} are not among the cameras {sorted(observation.images)}")
        return {name: observation.images[name] for name in names}

    def contract(self) -> str:
        return dual_arm_contract(self.alphabet)

    @property
    def planning(self) -> bool:
        return "subtask_planning" in self.plugins

    def _turn(self, arm: str, observation: Observation) -> Turn:
        memory = Memory(recent=[entry.action.token for entry in observation.history])
        return Turn(observation, self.embodiments[arm], memory, self.arm_agents[arm].plan,
                    self.options.gripper_color, wrist_sent=self.wrist_sent,
                    hides_meaning=self.options.representation == "names_only")

    def controller_prompt(self, observations: dict[str, Observation]) -> str:
        texts = prompt_sections("controller_dual")
        rules = prompt_sections("controller_rules")
        blocks, history_rules = [], ""
        for arm in self.arms:
            label = arm.upper()
            observation = observations.get(arm)
            if observation is None:
                blocks.append(render(texts["arm_finished"], {"label": label}))
                continue
            turn = self._turn(arm, observation)
            slots = {"plan": "", "proprio": "", "history": ""}
            for plugin in self.plugins.values():
                slots.update(plugin.slots(turn))
            history_rules = slots.get("history_rules", "")
            blocks.append(render(texts["arm"], {
                "label": label, "plan": slots["plan"], "proprio": slots["proprio"],
                "history": slots["history"],
                "gripper_state": "closed" if observation.proprio.gripper_closed else "open"}))
        reference = self.options.reference_view
        if self.wrist_sent:
            wrists = "\n".join(render(texts["wrist"], {"view": view, "label": arm.upper(),
                                                       "gripper_color": self.options.gripper_color})
                               for arm in self.arms for view in self.wrist_views[arm])
            views = render(texts["views_all"], {
                "reference": reference, "wrists": wrists,
                "steer": texts["steer_plan" if self.planning else "steer"]})
        else:
            views = render(texts["views_reference"], {"reference": reference})
        task = next(iter(observations.values())).task
        first = self.embodiments[self.arms[0]]
        return render(texts["prompt"], {
            "task": task, "views": views, "arms": "\n\n".join(blocks),
            "conventions": prompt_sections("conventions")[self.options.representation],
            # The MV_UP rules say what a move does (left out in names_only) and
            # name the TARGET, which only a plan defines.
            "up_rules": ("" if self.options.representation == "names_only"
                         else rules["up_rules"] if self.planning else texts["up_rules"]),
            "history_rules": history_rules,
            "done_rule": texts["done_plan" if self.planning else "done"],
            "grasp_rule": render(texts["grasp_two_views" if self.wrist_sent else "grasp_one_view"],
                                 {"what": "its AFFORD" if self.planning else "the object"}),
            "rotation": rotation_rule(first) if self.options.rotation else "",
            "output_contract": self.contract()})

    # -- the decision ------------------------------------------------------------------
    def decide_joint(self, observations: dict[str, Observation]) -> dict[str, Decision]:
        unknown = sorted(set(observations) - set(self.arms))
        if unknown:
            raise ValueError(f"the joint form drives arms {list(self.arms)}, not {unknown}")
        acting = [arm for arm in self.arms if arm in observations]
        if not acting:
            return {}
        first = observations[acting[0]]
        images = self.images(first)   # the frames are the rig's, the same in every observation
        if self.planning:
            for arm in acting:
                self.arm_agents[arm].ensure_plan(observations[arm])
        answer = self._ask(self.controller_prompt(observations), images, first.step, acting)
        if answer is None:
            return {arm: Decision((single(Unit.STILL),), "fine",
                                  "no usable answer after one repair request: holding still",
                                  info={"valid": False}) for arm in acting}
        decisions = {}
        for arm in acting:
            unit, plan = getattr(answer, arm), self.arm_agents[arm].plan
            info = {"valid": True}
            if plan is not None and plan.current() is not None:
                info["subtask"] = plan.current().subtask   # the stage it was answered under
            if self.arm_agents[arm].completes_stage(unit, first.step):
                decisions[arm] = Decision((single(Unit.STILL),), "fine",
                                          f"stage complete: {answer.reasoning}",
                                          info=dict(info, stage_complete=True))
            else:
                decisions[arm] = Decision((parse_action(unit),), "fine", answer.reasoning,
                                          info=info)
        return decisions

    def _call(self, role: str, prompt: str, images: dict, step: int, alphabet=()):
        """One logged model call; the controller's alphabet unless told (None: a planner)."""
        request = ModelRequest(
            role=role, prompt=prompt, images=tuple(images.items()), effort=self.options.effort,
            max_tokens=self.options.max_tokens, response="json",
            alphabet=self.alphabet + (STILL,) if alphabet == () else alphabet,
            json_schema=(contract_schema(self.contract(), self.alphabet + (STILL,))
                         if alphabet == () else None))
        try:
            result, record = call_model(self.backend, request, step)
        except BackendError as e:
            self.infrastructure_failure = e   # the episode ends having measured nothing
            raise
        self.tally.model_calls += 1
        self.usage.record(result)
        return result, record

    def _ask(self, prompt: str, images: dict, step: int, acting: list[str]) -> DualAnswer | None:
        """The model's joint answer, after one repair request; None when both were unusable."""
        self.tally.decisions += 1
        result, record = self._call("controller", prompt, images, step)
        record["arms_asked"] = acting
        try:
            answer = parse_dual_answer(result.text, self.alphabet)
        except MalformedAnswer as e:
            record.update(valid=False, problem=e.problem)
            self.call_log(record)
            repair = repair_prompt(prompt, e.problem, e.text, self.contract())
            result, record = self._call("repair", repair, images, step)
            record["arms_asked"] = acting
            try:
                answer = parse_dual_answer(result.text, self.alphabet)
            except MalformedAnswer as e2:
                record.update(valid=False, problem=e2.problem, outcome="no_motion")
                self.call_log(record)
                self.tally.fallbacks += 1
                return None
            self.tally.repaired += 1
        else:
            self.tally.valid += 1
        record.update(parsed=dataclasses.asdict(answer), valid=True)
        self.call_log(record)
        ignored = {arm: getattr(answer, arm) for arm in self.arms
                   if arm not in acting and getattr(answer, arm) != STILL}
        if ignored:
            self.event_log({"step": step, "event": "finished_arm_answer_ignored", "units": ignored})
        return answer
