"""What every plugin shares: the Turn it reads, the Reply it may shape, and
the Plugin contract.

A plugin is one module plus one prompt text file (``<name>.txt`` beside it),
switched by one boolean, and owns its behaviour through hooks that the VLM
policy calls in the registry's order:

- ``from_options(options)``: built from the policy's VlmOptions (once per
  episode, so whatever the plugin keeps is episode state);
- ``observe(agent, turn)``: on each observation, before anything is asked;
  returning a Decision takes this decision without asking the model;
- ``before_call(agent, observation, images)``: before each controller call;
  returns the images to send (the planner and the visual prompt call here);
- ``after_answer(agent, turn, reply)``: after each valid controller answer;
  may shape the units and step of `reply` or set `reply.ask_again` (the
  answer is used up: the controller is asked again, later hooks skipped);
- ``slots(turn)``, ``contract_fields(turn)``, ``contract_rules(turn)`` and
  ``planner_slots()``: its text in the controller and planner prompts.

`agent` is the VlmPolicy; hooks use only `options`, `spec`, `memory`,
`plan`, `plan_version`, `plugins`, `planner`, `event_log`,
`json_call(role, prompt, images, step)`, `views(observation)` and
`stage_changed()`. A disabled plugin is never built, so none of its hooks
run, and the renderer drops lines whose slot is empty: the prompt is
byte-identical to one built without the plugin.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

from showharness_drake.actions import Action
from showharness_drake.agent.answers import ParsedAnswer
from showharness_drake.agent.plan import Plan
from showharness_drake.agent.policy import Decision, Observation
from showharness_drake.agent.prompting import plugin_sections, render
from showharness_drake.embodiment import EmbodimentSpec


@dataclasses.dataclass
class Memory:
    """What the harness carries from one decision to the next."""

    recent: list[str] = dataclasses.field(default_factory=list)  # labels, oldest first
    wrist_visible: bool | None = None       # the model's last WRIST answer
    holding_width: float | None = None      # width seen while an object was held
    width_after_grasp: float | None = None  # width at the first decision after GRASP
    recovery: str | None = None             # failure_recovery note key for this turn
    marked_views: tuple[str, ...] = ()      # views visual_prompt marked this turn
    empty_grasps: set[int] = dataclasses.field(default_factory=set)  # steps of GRASP(empty)
    table_height: float = 0.0


@dataclasses.dataclass
class Turn:
    observation: Observation
    embodiment: EmbodimentSpec
    memory: Memory
    plan: Plan | None
    gripper_color: str = "black"
    wrist_sent: bool = True                 # the wrist image goes to the model
    hides_meaning: bool = False             # names_only, symbols_only: no text may say what a move does
    coarse_steps: bool = False              # a plugin picks the coarse step while the target is far

    @property
    def check(self) -> str:
        """The label of the model's nearness answer: the wrist view when it
        is sent, else the AgentView alone."""
        return "WRIST" if self.wrist_sent else "NEAR"


@dataclasses.dataclass
class Reply:
    """A valid controller answer on its way to a Decision."""

    parsed: ParsedAnswer
    actions: tuple[Action, ...]             # the answered unit; a chunk once shaped
    step: str = "fine"
    ask_again: bool = False                 # the answer is used up: ask the controller again


class Plugin:
    name: ClassVar[str] = ""
    # True when the plugin relies on the model's `WRIST: YES/NO` answer.
    needs_wrist_check: ClassVar[bool] = False
    # True when the wrist view goes to the model with the plugin on.
    sends_wrist_view: ClassVar[bool] = False
    # True when the plugin moves by the coarse step while the target is far.
    varies_step: ClassVar[bool] = False
    # True when the plan may end at a question the controller answers later.
    plan_questions: ClassVar[bool] = False

    @classmethod
    def from_options(cls, options) -> Plugin:
        return cls()

    def text(self, section: str, turn: Turn | None = None, **values) -> str:
        """A section of the plugin's text file; given the turn, its
        `<section>_no_meaning` variant when the prompt may not say what a
        move does and the file has one."""
        texts = plugin_sections(self.name)
        if turn is not None and turn.hides_meaning and f"{section}_no_meaning" in texts:
            section = f"{section}_no_meaning"
        return render(texts[section], {k: str(v) for k, v in values.items()})

    # -- behaviour ---------------------------------------------------------------------
    def observe(self, agent, turn: Turn) -> Decision | None:
        return None

    def before_call(self, agent, observation: Observation, images: dict) -> dict:
        return images

    def after_answer(self, agent, turn: Turn, reply: Reply) -> None:
        pass

    # -- prompt text -------------------------------------------------------------------
    def slots(self, turn: Turn) -> dict[str, str]:
        return {}

    def contract_fields(self, turn: Turn) -> str:
        return ""

    def contract_rules(self, turn: Turn) -> str:
        return ""

    def planner_slots(self) -> dict[str, str]:
        return {}
