"""The Sec. 5.4 action-representation arms, rendered: A and C spell out what
each move does, B and D do not anywhere; B is D with names (no probing), C is
A with symbols."""

import re

import pytest

from showharness_drake.agent.plugins import PLUGIN_NAMES
from showharness_drake.agent.representation import MOVE_UNITS
from showharness_drake.embodiment import EmbodimentSpec
from test_plugins import policy_prompt, stalled_observation

# Lines of arm A that give a unit's physical effect (the conventions, the
# direction rules of Multi-View Guidance, the MV_UP rules and the plugins'
# rules that lean on a move's direction), as a start of each line.
EFFECT_LINES = (
    "Moves are relative to the AgentView image: MV_LEFT / MV_RIGHT move the gripper toward",
    "Two moves joined by + (for example MV_FWD+MV_LEFT) go both ways in one step",
    "- AFFORD left of the fingers -> MV_LEFT",
    "- AFFORD right of the fingers -> MV_RIGHT",
    "- AFFORD low in the image, far below the fingers -> MV_FWD",
    "- AFFORD between the top of the image and the fingers -> MV_BACK",
    "- AFFORD centred between the fingers -> MV_DOWN",
    "- TARGET toward the image left -> MV_LEFT",
    "- TARGET toward the image right -> MV_RIGHT",
    "- TARGET toward the image bottom -> MV_FWD",
    "- TARGET toward the image top -> MV_BACK",
    "MV_UP when:",
    "- the object has to be lifted",
    "- backing away after a RELEASE",
    "- NO OSCILLATION: never pick the opposite of the newest move (pairs: MV_LEFT/MV_RIGHT",
    "- When opposite moves appear among the recent moves, prefer MV_DOWN or MV_UP",
    "- If the recent moves show GRASP(empty), do not GRASP again on the spot; first MV_UP",
)
# Fragments inside longer lines (the proprioception line, the chunking rule).
EFFECT_FRAGMENTS = ("MV_DOWN first", "The last MV_DOWN lowered", "never plan more MV_DOWN")
# Lines every arm keeps: the task, the plan, the state, the gripper rules.
KEPT_LINES = (
    "TASK: Pick up the red block and put it on the plate.",
    "STAGE: GRASP (1 of 3)", "TARGET: red block", "AFFORD: block body", "Gripper now: open",
    "- RELEASE only when the held object is over its destination and lowered onto it",
    "- GRASP only when BOTH the AgentView and the wrist view confirm the block body is squarely",
    "Is the STAGE a grasp AND is the TARGET inside the wrist view?",
    "WRIST CHECK: start your reasoning with `WRIST: YES`",
)
# A word that says where something goes, on a line that names a move.
DIRECTION = re.compile(r"\b(left|right|top|bottom|toward|up|down|lower(ed|s)?|lift(ed)?|raise"
                       r"|diagonal|both ways|higher|opposite|reverses?|prefer)\b", re.I)
SYMBOL = re.compile(r"(?<![A-Za-z0-9_])A([1-6])(?![A-Za-z0-9_])")
NAME = re.compile(r"(?<![A-Za-z0-9_])(MV_[A-Z]+)(?![A-Za-z0-9_])")


def render(mode: str, composite: bool = True) -> str:
    spec = EmbodimentSpec(composite_moves=composite)
    return policy_prompt(stalled_observation(), embodiment=spec, representation=mode,
                         plugins=frozenset(PLUGIN_NAMES))


def as_names(text: str) -> str:
    """A symbol prompt with each move symbol replaced by its unit again."""
    return SYMBOL.sub(lambda m: MOVE_UNITS[int(m.group(1)) - 1], text)


def starts(text: str) -> list[str]:
    lines = text.splitlines()
    return [start for start in EFFECT_LINES if any(line.startswith(start) for line in lines)]


def named_directions(text: str) -> list[str]:
    """Lines that name a move (by name or symbol) together with a direction word."""
    out = []
    for line in text.splitlines():
        if NAME.search(line) or SYMBOL.search(line):
            rest = SYMBOL.sub("", NAME.sub("", line))
            if DIRECTION.search(rest):
                out.append(line)
    return out


@pytest.mark.parametrize("mode,composite", [("names_conventions", True),
                                            ("symbols_conventions", True)])
def test_arms_with_conventions_spell_out_every_effect(mode, composite):
    text = as_names(render(mode, composite))
    assert starts(text) == list(EFFECT_LINES)
    for fragment in EFFECT_FRAGMENTS:
        assert fragment in text, fragment
    assert [k for k in KEPT_LINES if k not in text] == []


@pytest.mark.parametrize("mode,composite", [("names_only", True), ("names_only", False),
                                            ("symbols_only", False)])
def test_arms_without_conventions_spell_out_no_effect(mode, composite):
    shown = render(mode, composite)
    text = as_names(shown)
    assert starts(text) == []
    assert [f for f in EFFECT_FRAGMENTS if f in text] == []
    assert named_directions(shown) == []
    # What does not say what a move does stays, in the wording that names no unit.
    assert [k for k in KEPT_LINES if k not in text] == []
    assert "- AFFORD" not in text and "steer by the wrist view: bring AFFORD centred" in text
    assert "Something below blocks the gripper" in text
    assert ("make both moves in one step" in text) == composite


def test_b_is_d_with_names_and_c_is_a_with_symbols():
    d = as_names(render("symbols_only", composite=False))
    # D alone is told to probe the symbols and record what they do.
    probe = [line for line in d.splitlines() if line.startswith("SYMBOLS:")]
    assert len(probe) == 1
    d = d.replace(probe[0] + "\n", "").replace(',"learned":{}', "")
    assert render("names_only", composite=False) == d
    assert render("names_conventions") == as_names(render("symbols_conventions"))
    assert "A1" not in render("names_only") and "MV_" not in render("symbols_only", False)
