"""Every plugin: its fragment appears when on, and when off the prompt is
byte-identical to one built by a harness that has never heard of it."""

import dataclasses
import re

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from showharness_drake.actions import parse_action
from showharness_drake.agent import plugins as plugin_registry
from showharness_drake.agent import vlm_policy
from showharness_drake.agent.plan import Plan
from showharness_drake.agent.plugins import DEFAULT_ENABLED, PLUGIN_NAMES, parse_plugin_list
from showharness_drake.agent.plugins.visual_prompt import VisualPrompt
from showharness_drake.agent.policy import HistoryEntry, Observation, Proprioception
from showharness_drake.agent.vlm_policy import VlmOptions, VlmPolicy
from showharness_drake.embodiment import EmbodimentSpec
from showharness_drake.interpreter import ground

FRAGMENTS = {
    "multi_view": "steer by the wrist view",
    "proprioception": "cm above the table",
    "subtask_planning": "STAGE: GRASP (1 of 3)",
    "situated_planning": "OPEN QUESTION",
    "action_chunking": "ACTION PLAN",
    "adaptive_step": "STEP SIZE is set from your WRIST answer",
    "visual_prompt": "MARKER: the red ring",
    "action_history": "Recent moves, newest first: MV_LEFT, MV_DOWN",
    "failure_recovery": "Recovery: The fingers closed on nothing",
}
PLAN = {"subgoals": [
    {"id": "grasp_block", "target": "red block", "affordance": "block body", "motion": "GRASP",
     "description": "centre the fingers on the block", "completion": "block between fingers"},
    {"id": "lift_block", "target": "red block", "affordance": "block body", "motion": "LIFT",
     "description": "raise the block", "completion": "block above the table"},
    {"id": "which_plate", "question": "which plate is free?", "options": ["left", "right"]}]}


def observation():
    spec = EmbodimentSpec()
    X = RigidTransform(RollPitchYaw(np.pi, 0, 0), [0.5, 0.0, 0.3])
    history = []
    for i, token in enumerate(["MV_DOWN", "MV_LEFT"]):
        _, r = ground(spec, X, parse_action(token), 0.02, np.array([0, 0, -1.0]), seq=i + 1)
        history.append(HistoryEntry(i, parse_action(token), r))
    image = np.zeros((64, 64, 3), np.uint8)
    return Observation(
        step=2, time=1.0, task="Pick up the red block and put it on the plate.",
        images={"agentview": image, "wrist": image},
        proprio=Proprioception(X, X, 0.08, False, np.zeros(7), np.zeros(6)),
        history=tuple(history))


def prompt(enabled, monkeypatch=None, drop=None):
    if drop is not None:
        classes = {k: v for k, v in plugin_registry.PLUGIN_CLASSES.items() if k != drop}
        monkeypatch.setattr(plugin_registry, "PLUGIN_CLASSES", classes)
    policy = VlmPolicy(None, EmbodimentSpec(), VlmOptions(plugins=frozenset(enabled)))
    policy.plan = Plan(Plan.items_from_json(PLAN, allow_questions=True))
    obs = observation()
    turn = policy._turn(obs)
    policy.memory.recovery = "empty_grasp"  # as if failure recovery had just fired
    policy.memory.marked_views = ("agentview",)  # as if the visual prompt had marked it
    return policy.controller_prompt(turn)


@pytest.mark.parametrize("name", PLUGIN_NAMES)
def test_fragment_appears_only_when_on(name):
    everything = frozenset(PLUGIN_NAMES)
    assert FRAGMENTS[name] in prompt(everything)
    assert FRAGMENTS[name] not in prompt(everything - {name})


@pytest.mark.parametrize("name", PLUGIN_NAMES)
@pytest.mark.parametrize("others", ["all", "default", "none"])
def test_off_is_byte_identical_to_never_having_it(name, others, monkeypatch):
    base = {"all": frozenset(PLUGIN_NAMES), "default": DEFAULT_ENABLED, "none": frozenset()}[others]
    off = prompt(base - {name})
    assert off == prompt(base - {name}, monkeypatch, drop=name)
    assert re.search(r"\{[a-z_]+\}", off) is None and "\n\n\n" not in off


def test_every_plugin_slot_is_in_the_controller_template():
    from showharness_drake.agent.prompting import prompt_text
    template = prompt_text("controller")
    for slot in vlm_policy.PLUGIN_SLOTS:
        assert "{" + slot + "}" in template, slot


@pytest.mark.parametrize("name", ["adaptive_step", "action_chunking"])
def test_plugins_that_read_the_wrist_answer_ask_for_it(name):
    assert "WRIST CHECK" in prompt(frozenset({name, "multi_view"}))
    assert "WRIST CHECK" in prompt(frozenset({"multi_view"}))
    # With the AgentView alone the same answer is about nearness in that view.
    alone = prompt(frozenset({name}))
    assert "NEAR CHECK" in alone and "WRIST" not in alone
    assert "CHECK" not in prompt(frozenset(PLUGIN_NAMES) - {"multi_view", "adaptive_step",
                                                              "action_chunking"})


def test_plugin_free_prompt_keeps_the_contract():
    text = prompt(frozenset())
    assert text.startswith("TASK: Pick up the red block")
    assert text.rstrip().endswith('Return JSON only: {"decision":"ONE_ACTION","reasoning":"one visual sentence"}')
    assert "MV_FWD, MV_BACK, MV_LEFT, MV_RIGHT, MV_UP, MV_DOWN, GRASP, RELEASE, DONE" in text


def test_contract_fields_follow_plugins():
    text = prompt(frozenset({"subtask_planning", "situated_planning"}))
    # The paper's contract: a stage ends with DONE, so there is no stage field.
    assert '"reasoning":"one visual sentence","resolve":null}' in text
    assert "stage_complete" not in text


def policy_prompt(obs=None, plan=PLAN, embodiment=None, **options):
    options.setdefault("plugins", frozenset(PLUGIN_NAMES))
    policy = VlmPolicy(None, embodiment or EmbodimentSpec(), VlmOptions(**options))
    policy.plan = Plan(Plan.items_from_json(plan, allow_questions=True)) if plan else None
    return policy.controller_prompt(policy._turn(obs or observation()))


def test_grasp_rule_asks_both_views_about_the_planned_affordance():
    text = policy_prompt()
    assert ("- GRASP only when BOTH the AgentView and the wrist view confirm the block body is "
            "squarely between the centre of the two fingers") in text
    # Without a plan there is no affordance: the object itself.
    assert "confirm the object is squarely" in prompt(DEFAULT_ENABLED - {"subtask_planning"})
    # With the AgentView alone, the rule cannot ask the wrist view.
    alone = policy_prompt(plugins=DEFAULT_ENABLED - {"multi_view"})
    assert "- GRASP only when the AgentView shows the block body squarely between" in alone


def test_without_multi_view_no_text_mentions_the_wrist_view():
    alone = policy_prompt(plugins=frozenset(PLUGIN_NAMES) - {"multi_view"})
    assert "wrist" not in alone.lower()
    assert "steer by" not in alone and "NEAR CHECK" in alone and "NEAR: NO" in alone
    assert "wrist view" in policy_prompt().lower()


def test_stage_shows_done_when_and_done_completes_it():
    text = policy_prompt()
    assert "DONE WHEN: block between fingers" in text
    assert '- Say DONE only when "DONE WHEN" is already visible in the images' in text
    assert "the task's goal" not in text
    # The earlier contract, kept as an option.
    field = policy_prompt(stage_signal="field")
    assert "COMPLETE WHEN: block between fingers" in field and "DONE WHEN" not in field
    assert '"stage_complete":false' in field and "the task's goal is already visible" in field
    with pytest.raises(ValueError, match="stage_signal"):
        VlmPolicy(None, EmbodimentSpec(), VlmOptions(stage_signal="sometimes"))


def stalled_observation():
    """The newest move was an MV_DOWN that hardly lowered the hand."""
    obs = observation()
    spec = EmbodimentSpec()
    _, r = ground(spec, obs.proprio.ee_setpoint, parse_action("MV_DOWN"), 0.02,
                  np.array([0, 0, -1.0]), seq=3)
    stall = HistoryEntry(2, parse_action("MV_DOWN"), r, moved=(0.0, 0.0, -0.002))
    return dataclasses.replace(obs, step=3, history=obs.history + (stall,))


MEANING = re.compile(r"image (left|right|top|bottom)|toward the image|MV_|\bup\b.*\bdown\b")


def test_symbols_only_carries_no_meaning_anywhere():
    text = policy_prompt(stalled_observation(), representation="symbols_only", rotation=True)
    assert MEANING.search(text) is None, MEANING.search(text)
    assert "pushes" not in text and "Something below blocks the gripper" in text
    # Only the six moves are symbols, as in the paper; the others keep their names.
    assert "A1, A2, A3, A4, A5, A6, ROTATE_CW:x" in text and "ROTATE_CCW:z, GRASP, RELEASE, DONE\n" in text
    assert "STAGE: GRASP (1 of 3)" in text
    # A symbol only ever appears in the alphabet, the probe, and the moves the agent made.
    for line in text.splitlines():
        if re.search(r"\bA[1-6]\b", line):
            assert line.startswith(("A1, A2", "SYMBOLS:", "Recent moves")), line
    assert "Recent moves, newest first: A6, A3, A6" in text
    # The same prompt with conventions states what each symbol does.
    spec = EmbodimentSpec(composite_moves=True)
    conventions = policy_prompt(stalled_observation(), embodiment=spec,
                                representation="symbols_conventions")
    assert "A3 / A4 move the gripper toward the image left / right" in conventions
    assert "A5 when:" in conventions and "SYMBOLS:" not in conventions
    assert "(for example A1+A3)" in conventions and "A2+A4" in conventions
    # Which symbols may be joined would say which ones share an axis.
    with pytest.raises(ValueError, match="symbols_only cannot offer composite moves"):
        VlmPolicy(None, spec, VlmOptions(representation="symbols_only"))


@pytest.mark.parametrize("axes", [["x", "y", "z"], ["z"]])
def test_rotation_offers_the_embodiment_axes_only_when_needed(axes):
    spec = EmbodimentSpec(rotation_axes=axes)
    text = policy_prompt(embodiment=spec, rotation=True)
    offered = re.findall(r"ROTATE_C{1,2}W:[xyz]", text.split("Choose exactly one action:")[1])
    assert offered == [f"{u}:{a}" for a in axes for u in ("ROTATE_CW", "ROTATE_CCW")]
    assert ("x points toward the viewer of the AgentView" in text) == ("x" in axes)
    assert "z up" in text and "15 degrees clockwise / counter-clockwise about <axis>" in text
    assert "ROTATE" not in policy_prompt(embodiment=spec)


def test_rotation_axes_are_checked():
    from showharness_drake.config_errors import ConfigError
    with pytest.raises(ConfigError, match="rotation_axes"):
        EmbodimentSpec(rotation_axes=["z", "w"])
    with pytest.raises(ConfigError, match="rotation_axes"):
        EmbodimentSpec(rotation_axes=[])


def test_plugin_list_syntax():
    assert parse_plugin_list("-action_chunking") == DEFAULT_ENABLED - {"action_chunking"}
    assert parse_plugin_list("multi_view,proprioception") == {"multi_view", "proprioception"}
    assert parse_plugin_list("all") == frozenset(PLUGIN_NAMES)
    assert parse_plugin_list("none,+visual_prompt") == {"visual_prompt"}
    with pytest.raises(ValueError, match="unknown plugin 'telepathy'"):
        parse_plugin_list("-telepathy")


@pytest.mark.parametrize("point", [[True, 500], [500, False], [10**400, 5], [float("nan"), 5],
                                   [5, 1001], ["5", 5], [1, 2, 3]])
def test_the_visual_prompts_locator_refuses_a_point_that_is_not_two_numbers_in_range(point):
    # A bad point is a ValueError (the plugin skips the mark), never an OverflowError or a bool read as 0/1.
    with pytest.raises(ValueError):
        VisualPrompt.parse_point({"point": point})
    assert VisualPrompt.parse_point({"point": [250, 750.5]}) == (250.0, 750.5)
    assert VisualPrompt.parse_point({"point": None}) is None
