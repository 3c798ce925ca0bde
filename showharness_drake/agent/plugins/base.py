"""What every plugin shares: the Turn it reads and the Plugin contract.

A plugin is one module plus one prompt text file (``<name>.txt`` beside it),
switched by one boolean. It fills named slots of the controller prompt and
may add fields to the output contract. A disabled plugin is simply not
asked, and the renderer drops lines whose slot is empty, so the prompt is
byte-identical to one built without the plugin.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

from showharness_drake.agent.plan import Plan
from showharness_drake.agent.policy import Observation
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
    marked_view: str | None = None          # visual_prompt marked this view this turn
    table_height: float = 0.0


@dataclasses.dataclass
class Turn:
    observation: Observation
    embodiment: EmbodimentSpec
    memory: Memory
    plan: Plan | None
    enabled: frozenset[str]                 # names of the enabled plugins
    gripper_color: str = "black"


class Plugin:
    name: ClassVar[str] = ""
    # True when the plugin relies on the model's `WRIST: YES/NO` answer.
    needs_wrist_check: ClassVar[bool] = False

    def text(self, section: str, **values) -> str:
        return render(plugin_sections(self.name)[section], {k: str(v) for k, v in values.items()})

    def slots(self, turn: Turn) -> dict[str, str]:
        return {}

    def contract_fields(self, turn: Turn) -> str:
        return ""

    def contract_rules(self, turn: Turn) -> str:
        return ""
