"""Every plugin: its fragment appears when on, and when off the prompt is
byte-identical to one built by a harness that has never heard of it."""

import re

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from showharness_drake.actions import parse_action
from showharness_drake.agent import plugins as plugin_registry
from showharness_drake.agent import vlm_policy
from showharness_drake.agent.plan import Plan
from showharness_drake.agent.plugins import DEFAULT_ENABLED, PLUGIN_NAMES, parse_plugin_list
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
    {"id": "which_plate", "question": "which plate is free?",
     "options": {"left": [{"id": "place_left", "target": "left plate", "affordance": "centre",
                           "motion": "PLACE", "description": "over the left plate",
                           "completion": "block on the left plate"}],
                 "right": [{"id": "place_right", "target": "right plate", "affordance": "centre",
                            "motion": "PLACE", "description": "over the right plate",
                            "completion": "block on the right plate"}]}},
    {"id": "retreat", "target": "gripper", "affordance": "none", "motion": "RETREAT",
     "description": "rise", "completion": "gripper above the plate"}]}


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
        monkeypatch.setattr(vlm_policy, "PLUGIN_CLASSES", classes)
    policy = VlmPolicy(None, EmbodimentSpec(), VlmOptions(plugins=frozenset(enabled)))
    policy.plan = Plan.from_json(PLAN, allow_branches=True)
    obs = observation()
    turn = policy._turn(obs)
    policy.memory.recovery = "empty_grasp"  # as if failure recovery had just fired
    policy.memory.marked_view = "agentview"  # as if the visual prompt had marked it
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


@pytest.mark.parametrize("name", ["multi_view", "adaptive_step", "action_chunking"])
def test_plugins_that_read_the_wrist_answer_ask_for_it(name):
    assert "WRIST CHECK" in prompt(frozenset({name}))
    assert "WRIST CHECK" not in prompt(frozenset(PLUGIN_NAMES) - {"multi_view", "adaptive_step",
                                                                    "action_chunking"})


def test_plugin_free_prompt_keeps_the_contract():
    text = prompt(frozenset())
    assert text.startswith("TASK: Pick up the red block")
    assert text.rstrip().endswith('Return JSON only: {"decision":"ONE_ACTION","reasoning":"one visual sentence"}')
    assert "MV_FWD, MV_BACK, MV_LEFT, MV_RIGHT, MV_UP, MV_DOWN, GRASP, RELEASE, DONE" in text


def test_contract_fields_follow_plugins():
    text = prompt(frozenset({"subtask_planning", "situated_planning"}))
    assert '"stage_complete":false,"resolve":null}' in text


def test_symbols_only_hides_every_unit_name():
    policy = VlmPolicy(None, EmbodimentSpec(), VlmOptions(
        plugins=frozenset(PLUGIN_NAMES), representation="symbols_only"))
    policy.plan = Plan.from_json(PLAN, allow_branches=True)
    text = policy.controller_prompt(policy._turn(observation()))
    assert not re.search(r"MV_|GRASP\b|RELEASE\b", text)
    assert "A1, A2, A3" in text and policy.representation.unit_of("A5") == "MV_UP"


def test_plugin_list_syntax():
    assert parse_plugin_list("-action_chunking") == DEFAULT_ENABLED - {"action_chunking"}
    assert parse_plugin_list("multi_view,proprioception") == {"multi_view", "proprioception"}
    assert parse_plugin_list("all") == frozenset(PLUGIN_NAMES)
    assert parse_plugin_list("none,+visual_prompt") == {"visual_prompt"}
    with pytest.raises(ValueError, match="unknown plugin 'telepathy'"):
        parse_plugin_list("-telepathy")
