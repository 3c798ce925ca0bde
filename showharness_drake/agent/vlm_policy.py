"""The zero-shot VLM agent: c_t = Phi_P(l, o_t, h_t), a_t = pi(c_t).

`VlmPolicy` is a Policy like any other. Each decision it builds the controller
prompt from the base template and the enabled plugins, sends it with the
camera frames to a ModelBackend, and reads the answer. What happens around
that call belongs to the plugins (agent/plugins/base.py), whose hooks it
calls in the registry's order: on the observation (grasp-failure recovery
may take the decision), before each call (the planner, the affordance
marks) and after each answer (stage completion, replanning, chunks, the
step size). A hook may have the controller asked again (a DONE that
completes a stage), so the DecisionSystem only ever sees the DONE that ends
the episode. Every model call is logged through `call_log`, every plan
change through `event_log`; the harness never knows which provider it talks to.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from showharness_drake.actions import Unit, parse_action, single
from showharness_drake.agent.answer_schema import contract_schema
from showharness_drake.agent.answers import AnswerTally, MalformedAnswer, ParsedAnswer, parse_answer
from showharness_drake.agent.backends.base import BackendError, ModelRequest, extract_json_object
from showharness_drake.agent.backends.usage import UsageMeter
from showharness_drake.agent.plan import Plan
from showharness_drake.agent.planner import Planner
from showharness_drake.agent.plugins import DEFAULT_ENABLED, build_plugins
from showharness_drake.agent.plugins.base import Memory, Reply, Turn
from showharness_drake.agent.policy import Decision, Observation, Policy, pixel_sha256
from showharness_drake.agent.prompting import prompt_sections, prompt_text, render, repair_prompt
from showharness_drake.agent.representation import BEFORE_SUFFIX, Representation
from showharness_drake.embodiment import EmbodimentSpec

BASE_ALPHABET = ("MV_FWD", "MV_BACK", "MV_LEFT", "MV_RIGHT", "MV_UP", "MV_DOWN",
                 "GRASP", "RELEASE", "DONE")
ROTATION_UNITS = ("ROTATE_CW", "ROTATE_CCW")
# Offered only when the embodiment grounds composite diagonals.
COMPOSITE_ALPHABET = tuple(f"{a}+{b}" for first, second in (
    (("MV_FWD", "MV_BACK"), ("MV_LEFT", "MV_RIGHT")), (("MV_FWD", "MV_BACK"), ("MV_UP", "MV_DOWN")),
    (("MV_LEFT", "MV_RIGHT"), ("MV_UP", "MV_DOWN"))) for a in first for b in second)
# Every slot of controller.txt that a plugin (or the wrist check) may fill.
PLUGIN_SLOTS = ("plan", "situated", "history", "recovery", "proprio", "visual_prompt",
                "view_guidance", "history_rules", "adaptive_step", "action_chunk", "wrist_check")
# The controller is asked at most this often for one decision (each DONE that
# completes a stage, or answers a question, asks again with the new stage).
MAX_ASKS_PER_DECISION = 6


@dataclasses.dataclass(frozen=True)
class VlmOptions:
    plugins: frozenset[str] = DEFAULT_ENABLED
    effort: str | None = None        # None: the backend profile's effort
    representation: str = "names_conventions"
    rotation: bool = False           # offer ROTATE_CW / ROTATE_CCW (tasks that reorient)
    chunk_size: int = 3
    history_length: int = 5
    gripper_color: str = "black"
    # The global view that defines the directions; the only one sent with
    # Multi-View Guidance off. Every other view is the wrist camera.
    reference_view: str = "agentview"
    # "done": DONE completes a stage (the paper); "field": a stage_complete field.
    stage_signal: str = "done"
    max_tokens: int = 1024
    demo_frames: tuple = ()          # frames of a demonstration video (analyst role)


def call_model(backend, request: ModelRequest, step: int):
    """One model call and its calls.jsonl record (prompt, image hashes, raw
    answer, tokens, latency); the caller adds what it made of the answer and
    logs it. A BackendError (the model never answered) passes through."""
    start = time.perf_counter()
    result = backend.complete(request)
    record = {
        "step": step, "role": request.role, "request": result.request_record,
        "image_pixel_sha256": {name: pixel_sha256(img) for name, img in request.images},
        "answer": result.text, "model": result.model, "provider": result.provider,
        "usage": dataclasses.asdict(result.usage) if result.usage else None,
        "cost_usd": result.cost_usd, "latency_s": result.latency_s, "cached": result.cached,
        "request_hash": result.request_hash,
        "harness_s": time.perf_counter() - start - result.latency_s,
    }
    return result, record


def rotation_rule(spec: EmbodimentSpec) -> str:
    """The controller's rule for the rotation units the embodiment offers."""
    texts = prompt_sections("rotation")
    return render(texts["rule"], {
        "degrees": f"{spec.rotation_step_deg:.0f}",
        "axes": ", ".join(texts[a] for a in spec.rotation_axes)})


def dual_arm_contract(actions: tuple[str, ...], extra_fields: str = "") -> str:
    """The output contract of the two-arm joint form (parsed by
    answers.parse_dual_answer); the dual-arm rig's harness renders its
    controller prompt with this in place of the single-arm contract."""
    return render(prompt_text("output_contract_dual"),
                  {"actions": ", ".join(actions), "extra_fields": extra_fields})


def alphabet_for(embodiment: EmbodimentSpec, rotation: bool) -> tuple[str, ...]:
    """The units offered to the model: rotations about each axis the
    embodiment supports when the task needs rotation, diagonals when it grounds them."""
    rotations = tuple(f"{unit}:{axis}" for axis in embodiment.rotation_axes
                      for unit in ROTATION_UNITS) if rotation else ()
    return (BASE_ALPHABET[:6] + rotations + BASE_ALPHABET[6:]
            + (COMPOSITE_ALPHABET if embodiment.composite_moves else ()))


class VlmPolicy(Policy):
    name = "vlm"
    privileged = False

    def __init__(self, backend, embodiment: EmbodimentSpec, options: VlmOptions = VlmOptions(),
                 call_log=None, event_log=None):
        self.backend = backend
        self.spec = embodiment
        self.options = options
        self.call_log = call_log or (lambda record: None)
        self.event_log = event_log or (lambda record: None)
        self.plugins = build_plugins(options)   # checks the names and the plugins' options
        self.representation = Representation(options.representation,
                                             alphabet_for(embodiment, options.rotation))
        if self.representation.probes and embodiment.composite_moves:
            # Which symbols may be joined would tell which ones share an axis.
            raise ValueError("representation symbols_only cannot offer composite moves: "
                             "turn composite_moves off in the embodiment")
        self.reset("", 0)

    def attach_logs(self, call_log, event_log) -> None:
        self.call_log, self.event_log = call_log, event_log

    @property
    def wrist_sent(self) -> bool:
        return any(p.sends_wrist_view for p in self.plugins.values())

    # -- episode state -----------------------------------------------------------------
    def reset(self, task: str, seed: int) -> None:
        self.plugins = build_plugins(self.options)   # what a plugin keeps is episode state
        self.planner = Planner(self)
        self.memory = Memory(table_height=0.0)
        self.plan: Plan | None = None
        self.plan_version = 0            # bumped whenever the current stage changes
        self._symbol_notes: dict[str, str] = {}
        self._previous_reference: np.ndarray | None = None
        self.tally = AnswerTally()
        self.usage = UsageMeter()
        self.infrastructure_failure: BackendError | None = None

    def stage_changed(self) -> None:
        self.plan_version += 1

    def stats(self) -> dict:
        return self.tally.stats(self.usage)

    # -- model calls -------------------------------------------------------------------
    def _call(self, role: str, prompt: str, images: dict[str, np.ndarray], step: int,
              response: str = "json", alphabet=None, json_schema=None):
        request = ModelRequest(
            role=role, prompt=prompt, images=tuple(images.items()), effort=self.options.effort,
            max_tokens=self.options.max_tokens, response=response, alphabet=alphabet,
            json_schema=json_schema)
        try:
            result, record = call_model(self.backend, request, step)
        except BackendError as e:
            # The model never answered: the episode ends, having measured
            # nothing of the policy (episode.py reports it as such).
            self.infrastructure_failure = e
            raise
        self.tally.model_calls += 1
        self.usage.record(result)
        return result, record

    def json_call(self, role, prompt, images, step) -> tuple[dict | None, dict]:
        """A model call answered with one JSON object (None when there is none), logged."""
        result, record = self._call(role, prompt, images, step)
        obj = extract_json_object(result.text or "")
        record["parsed"] = obj
        self.call_log(record)
        return obj, record

    # -- what is sent ------------------------------------------------------------------
    def views(self, obs: Observation) -> dict[str, np.ndarray]:
        """The camera frames the model may see: all of them with Multi-View
        Guidance, the global reference view alone without it."""
        cameras = {k: v for k, v in obs.images.items() if not k.endswith(BEFORE_SUFFIX)}
        if self.wrist_sent:
            return cameras
        view = self.options.reference_view
        if view not in obs.images:
            raise ValueError(f"reference_view {view!r} is not among the cameras "
                             f"{sorted(obs.images)}")
        return {view: obs.images[view]}

    def _before_view(self) -> str:
        return self.options.reference_view + BEFORE_SUFFIX

    # -- prompt ------------------------------------------------------------------------
    def _turn(self, obs: Observation) -> Turn:
        empty = self.memory.empty_grasps
        self.memory.recent = [f"{e.action.token}(empty)" if e.step in empty else e.action.token
                              for e in obs.history]
        return Turn(obs, self.spec, self.memory, self.plan, self.options.gripper_color,
                    wrist_sent=self.wrist_sent, hides_meaning=self.representation.hides_meaning,
                    coarse_steps=any(p.varies_step for p in self.plugins.values()))

    def contract(self, turn: Turn) -> str:
        extra = "".join(p.contract_fields(turn) for p in self.plugins.values())
        if self.representation.probes:
            extra += prompt_sections("symbol_probe")["contract_field"]
        text = render(prompt_text("output_contract"), {
            "actions": ", ".join(self.representation.shown), "extra_fields": extra})
        rules = [p.contract_rules(turn) for p in self.plugins.values()]
        return "\n".join([text] + [r for r in rules if r])

    def _symbol_texts(self, turn: Turn) -> tuple[str, str]:
        """Setting D: the probe instruction and what the model recorded so far."""
        if not self.representation.probes:
            return "", ""
        texts = prompt_sections("symbol_probe")
        symbols = self.representation.move_symbols
        before = self._before_view()
        probe = render(texts["probe"], {
            "symbols": ", ".join(symbols), "example": symbols[0], "before": before,
            "after": self.options.reference_view})
        if before not in turn.observation.images:
            probe = render(texts["probe_first"], {
                "symbols": ", ".join(symbols), "example": symbols[0]})
        notes = "; ".join(f"{s}: {self._symbol_notes[s]}" for s in symbols
                          if s in self._symbol_notes)
        return probe, render(texts["notes"], {"notes": notes}) if notes else ""

    def controller_prompt(self, turn: Turn) -> str:
        obs = turn.observation
        rules = prompt_sections("controller_rules")
        values = {slot: "" for slot in PLUGIN_SLOTS}
        values["done_rule"] = rules["done_task"]
        for plugin in self.plugins.values():
            values.update(plugin.slots(turn))
        if any(p.needs_wrist_check for p in self.plugins.values()):
            values["wrist_check"] = prompt_sections("wrist_check")[
                "wrist" if turn.wrist_sent else "near"]
        # The grasp rule names the affordance of the stage the prompt shows.
        stage = turn.plan.current() if values["plan"] else None
        grasp = rules["grasp_two_views" if turn.wrist_sent else "grasp_one_view"]
        conventions = prompt_sections("conventions")[self.representation.mode]
        probe, notes = self._symbol_texts(turn)
        values.update(
            task=obs.task,
            gripper_state="closed" if obs.proprio.gripper_closed else "open",
            conventions=render(conventions, self.representation.symbol_values()),
            diagonal=prompt_sections("diagonal")["no_meaning" if turn.hides_meaning
                                                 else "conventions"] if self.spec.composite_moves else "",
            up_rules="" if turn.hides_meaning else rules["up_rules"],
            grasp_rule=render(grasp, {"affordance": stage.affordance if stage else "object"}),
            rotation=rotation_rule(self.spec) if self.options.rotation else "",
            probe=probe, symbol_notes=notes,
            output_contract=self.contract(turn))
        return self.representation.translate(render(prompt_text("controller"), values))

    # -- the decision ------------------------------------------------------------------
    def decide(self, obs: Observation) -> Decision:
        views = self.views(obs)
        before, self._previous_reference = (self._previous_reference,
                                            views[self.options.reference_view]
                                            if self.options.reference_view in views else None)
        turn = self._turn(obs)
        for plugin in self.plugins.values():
            decision = plugin.observe(self, turn)
            if decision is not None:
                return decision
        obs = self._with_before_frame(obs, views, before)
        for _ in range(MAX_ASKS_PER_DECISION):
            images = dict(obs.images)
            for plugin in self.plugins.values():
                images = plugin.before_call(self, obs, images)
            turn = self._turn(obs)
            prompt = self.controller_prompt(turn)
            parsed, record = self._ask_controller(prompt, images, obs.step, turn)
            if parsed is None:
                return Decision((single(Unit.STILL),), "fine",
                                "no usable answer after one repair request: holding still",
                                info={"valid": False, "call": record.get("request_hash")})
            self._record_learned(obs, parsed)
            reply = Reply(parsed, (parse_action(parsed.decision),))
            for plugin in self.plugins.values():
                plugin.after_answer(self, turn, reply)
                if reply.ask_again:
                    break
            if reply.ask_again:
                continue
            self.memory.wrist_visible = parsed.wrist_visible
            info = {"valid": True, "wrist": parsed.wrist_visible, "chunk": len(reply.actions),
                    "from_prose": parsed.from_prose}
            stage = self.plan.current() if self.plan else None
            if stage is not None:    # what FT conditioning trains on (train/conditioning.py)
                info["subtask"] = stage.subtask
            return Decision(reply.actions, reply.step, parsed.reasoning, info=info)
        return Decision((single(Unit.STILL),), "fine",
                        f"DONE {MAX_ASKS_PER_DECISION} times in one decision without ending "
                        "the plan: holding still", info={"valid": True})

    def _with_before_frame(self, obs: Observation, views: dict, before) -> Observation:
        """The images of this decision; in setting D with the reference view
        at the previous decision put first, so the model can see what it did."""
        images = dict(views)
        if self.representation.probes and before is not None:
            images = {self._before_view(): before, **images}
        return dataclasses.replace(obs, images=images)

    def _record_learned(self, obs: Observation, parsed: ParsedAnswer) -> None:
        if not self.representation.probes or not parsed.learned:
            return
        symbols = set(self.representation.move_symbols)
        learned = {k: v for k, v in parsed.learned.items() if k in symbols and v}
        if learned:
            self._symbol_notes.update(learned)
            # The true units go to the log only, to score the inferred mappings.
            self.event_log({"step": obs.step, "event": "symbols_learned", "learned": learned,
                            "truth": {s: self.representation.unit_of(s) for s in learned}})

    def _ask_controller(self, prompt, images, step, turn) -> tuple[ParsedAnswer | None, dict]:
        self.tally.decisions += 1
        alphabet = self.representation.shown
        contract = self.contract(turn)
        # The contract decoded as a schema (where the profile and provider take one).
        schema = contract_schema(contract, alphabet, self.representation.move_symbols)
        result, record = self._call("controller", prompt, images, step, response="json",
                                    alphabet=alphabet, json_schema=schema)
        try:
            parsed = self._parse(result.text)
            record.update(parsed=dataclasses.asdict(parsed), valid=True)
            self.call_log(record)
            self.tally.valid += 1
            self.tally.from_prose += parsed.from_prose
            return parsed, record
        except MalformedAnswer as e:
            record.update(valid=False, problem=e.problem)
            self.call_log(record)
            repair = repair_prompt(prompt, e.problem, e.text,
                                   self.representation.translate(contract))
            result, record = self._call("repair", repair, images, step, response="json",
                                        alphabet=alphabet, json_schema=schema)
            try:
                parsed = self._parse(result.text)
            except MalformedAnswer as e2:
                record.update(valid=False, problem=e2.problem, outcome="no_motion")
                self.call_log(record)
                self.tally.fallbacks += 1
                return None, record
            record.update(parsed=dataclasses.asdict(parsed), valid=True)
            self.call_log(record)
            self.tally.repaired += 1
            return parsed, record

    def _parse(self, text: str) -> ParsedAnswer:
        parsed = parse_answer(text, self.representation.shown)
        return dataclasses.replace(parsed, decision=self.representation.unit_of(parsed.decision),
                                   plan=tuple(self.representation.unit_of(m) for m in parsed.plan))
