"""The two-arm joint form's prompt, straight against the policy over real
HTTP on 127.0.0.1 (no simulation): a plan per arm with its STAGE / TARGET /
AFFORD block, per-arm stage completion, and no line naming a term the prompt
never defines."""

import json
import re

import numpy as np
import pytest
from pydrake.math import RigidTransform

from fake_providers import FakeOpenAIServer
from showharness_drake.agent.backends.factory import make_backend
from showharness_drake.agent.backends.profiles import BackendProfile
from showharness_drake.agent.joint_vlm_policy import JOINT_PLUGINS, JointVlmPolicy
from showharness_drake.agent.policy import Observation, Proprioception
from showharness_drake.agent.vlm_policy import VlmOptions
from showharness_drake.scenario import load_scenario

PLANS = {
    "LEFT": {"subgoals": [
        {"id": "grasp_cup", "target": "blue cup", "affordance": "cup rim", "motion": "GRASP",
         "description": "close on the rim", "completion": "rim between the fingers"},
        {"id": "place_cup", "target": "tray", "affordance": "tray centre", "motion": "PLACE",
         "description": "set it down", "completion": "cup on the tray"}]},
    "RIGHT": {"subgoals": [
        {"id": "grasp_ball", "target": "tennis ball", "affordance": "ball body", "motion": "GRASP",
         "description": "centre on the ball", "completion": "ball between the fingers"}]},
}
# Terms the controller may use only after a line defines them ("TERM: ...").
DEFINED_TERMS = ("STAGE", "TARGET", "AFFORD", "DONE WHEN")


@pytest.fixture(scope="module")
def dual():
    return load_scenario("agilex_dual_sim")


def observation(arm, step=0):
    pose = RigidTransform([0.4, 0.2, 0.18])
    proprio = Proprioception(ee_pose=pose, ee_setpoint=pose, gripper_width=0.07,
                             gripper_closed=False, joint_positions=np.zeros(6), wrench=np.zeros(6))
    images = {name: np.full((8, 8, 3), i * 40, np.uint8)
              for i, name in enumerate(("agentview", "left_wrist", "right_wrist"))}
    return Observation(step, 0.0, "tidy up", images, proprio, (), arm=arm)


class Model:
    """A planner answer for whichever arm the planner prompt names, then the
    scripted joint answers in order; records every prompt by role."""

    def __init__(self, answers):
        self.answers, self.prompts = list(answers), []

    def __call__(self, request):
        prompt = FakeOpenAIServer.request_text(request)
        self.prompts.append(prompt)
        if "ROLE: SubgoalPlanner" in prompt:
            label = re.search(r"Plan the (LEFT|RIGHT) arm's part only", prompt).group(1)
            return json.dumps(PLANS[label])
        left, right = self.answers.pop(0)
        return json.dumps({"left": left, "right": right, "reasoning": "scripted"})


def policy_for(dual, server, plugins, events=None, representation="names_conventions"):
    profile = BackendProfile(provider="openai", base_url=server.base_url, model="gpt-test",
                             api_key_env=None, image_size=256, max_retries=1)
    return JointVlmPolicy(make_backend(profile), {a.name: a.embodiment for a in dual.arms},
                          {a.name: a.views for a in dual.arms},
                          VlmOptions(plugins=plugins, representation=representation),
                          event_log=(events.append if events is not None else None))


def undefined_terms(prompt: str) -> list[str]:
    return [t for t in DEFINED_TERMS
            if re.search(rf"\b{t}\b", prompt) and not re.search(rf"^{t}: ", prompt, re.M)]


def test_each_arm_has_its_own_plan_and_its_done_completes_only_its_stage(dual):
    assert "subtask_planning" in JOINT_PLUGINS     # the default, as for one arm
    model, events = Model([("DONE", "MV_DOWN"), ("MV_UP", "GRASP")]), []
    with FakeOpenAIServer(model) as server:
        policy = policy_for(dual, server, JOINT_PLUGINS, events)
        first = policy.decide_joint({arm: observation(arm) for arm in ("left", "right")})
        second = policy.decide_joint({arm: observation(arm, 1) for arm in ("left", "right")})
    planners = [p for p in model.prompts if "ROLE: SubgoalPlanner" in p]
    controllers = [p for p in model.prompts if "ROLE: SubgoalPlanner" not in p]
    assert len(planners) == 2 and len(controllers) == 2          # one plan per arm, once
    assert "Plan the LEFT arm's part only; the RIGHT arm has its own plan." in planners[0]
    left, right = controllers[0].split("RIGHT ARM:")
    assert "STAGE: GRASP (1 of 2)\nTARGET: blue cup\nAFFORD: cup rim" in left.split("LEFT ARM:")[1]
    assert "STAGE: GRASP (1 of 1)\nTARGET: tennis ball\nAFFORD: ball body" in right
    assert "DONE WHEN: rim between the fingers" in left and "DONE WHEN: ball between" in right
    # The left arm's DONE completed its first stage: it held still, and the next
    # prompt shows its second stage while the right arm's stays.
    assert first["left"].actions[0].token == "STILL" and first["right"].actions[0].token == "MV_DOWN"
    assert "STAGE: PLACE (2 of 2)\nTARGET: tray" in controllers[1]
    assert "STAGE: GRASP (1 of 1)\nTARGET: tennis ball" in controllers[1]
    assert [e for e in events if e["event"] == "stage_complete"] == [
        {"step": 0, "event": "stage_complete", "stage": "grasp_cup", "index": 1, "arm": "left"}]
    assert [e["arm"] for e in events if e["event"] == "plan"] == ["left", "right"]
    assert second["left"].actions[0].token == "MV_UP"
    assert first["left"].info["subtask"] == "GRASP: blue cup"       # the stage it completed
    assert second["left"].info["subtask"] == "PLACE: tray"
    assert second["right"].info["subtask"] == "GRASP: tennis ball"
    assert undefined_terms(controllers[0]) == []


@pytest.mark.parametrize("plugins", [JOINT_PLUGINS, JOINT_PLUGINS - {"subtask_planning"},
                                     frozenset({"action_history"}), frozenset()])
def test_no_line_names_a_term_the_prompt_never_defines(dual, plugins):
    model = Model([("STILL", "STILL")])
    with FakeOpenAIServer(model) as server:
        policy_for(dual, server, plugins).decide_joint(
            {arm: observation(arm) for arm in ("left", "right")})
    prompt = model.prompts[-1]
    assert undefined_terms(prompt) == []
    assert ("STAGE:" in prompt) == ("subtask_planning" in plugins)
    assert re.search(r"\{[a-z_]+\}", prompt) is None and "\n\n\n" not in prompt


def test_names_only_joint_prompt_says_no_move_effect(dual):
    """Arm B of the representation study in the joint form: as for one arm."""
    from test_representation import named_directions
    model = Model([("STILL", "STILL")])
    with FakeOpenAIServer(model) as server:
        policy_for(dual, server, JOINT_PLUGINS, representation="names_only").decide_joint(
            {arm: observation(arm) for arm in ("left", "right")})
    prompt = model.prompts[-1]
    assert named_directions(prompt) == [] and "MV_UP when:" not in prompt
    assert "Moves are relative" not in prompt and "descend first" in prompt
