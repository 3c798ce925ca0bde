"""The harness's own behaviours, one decision at a time, over loopback HTTP
(the scripted answers stand in for a model's judgement)."""

import dataclasses
import json

import numpy as np
import pytest

from fake_providers import FakeOpenAIServer
from showharness_drake.actions import parse_action
from showharness_drake.agent.backends.profiles import BackendProfile, make_backend
from showharness_drake.agent.policy import HistoryEntry, pixel_sha256
from showharness_drake.agent.vlm_policy import VlmOptions, VlmPolicy
from showharness_drake.embodiment import EmbodimentSpec
from test_plugins import PLAN, observation

STAGES = {"subgoals": [s for s in PLAN["subgoals"] if "question" not in s]}


class Scripted:
    """Answers by role: the planner, the locator, the analyst, the controller."""

    def __init__(self, controller, plan=STAGES):
        self.controller = list(controller)
        self.plan = plan
        self.prompts = []

    def __call__(self, request):
        text = FakeOpenAIServer.request_text(request)
        self.prompts.append(text)
        if "ROLE: SubgoalPlanner" in text:
            return json.dumps(self.plan)
        if "ROLE: AffordanceLocator" in text:
            return '{"point": [500, 250]}'
        if "ROLE: DemoVideoAnalyst" in text:
            return '{"task": "block onto plate", "operations": [{"action": "pick", "object": "red block", "grasp": "body", "destination": "plate"}]}'
        return self.controller.pop(0)


def make_policy(server, embodiment=None, **options):
    profile = BackendProfile(provider="openai", base_url=server.base_url, model="m", api_key_env=None,
                             image_size=None, max_retries=0, price_input_per_mtok=2.0,
                             price_output_per_mtok=8.0)
    calls, events = [], []
    policy = VlmPolicy(make_backend(profile), embodiment or EmbodimentSpec(), VlmOptions(**options),
                       call_log=calls.append, event_log=events.append)
    return policy, calls, events


def test_chunked_plan_runs_open_loop_with_the_coarse_step():
    answers = Scripted(['{"decision":"MV_LEFT","reasoning":"WRIST: NO. PLAN: MV_LEFT, MV_LEFT, MV_DOWN, MV_UP"}'])
    with FakeOpenAIServer(answers) as server:
        policy, calls, events = make_policy(server)
        decision = policy.decide(observation())
    assert [a.token for a in decision.actions] == ["MV_LEFT", "MV_LEFT", "MV_DOWN"]  # chunk of 3
    assert decision.step == "coarse"
    assert [c["role"] for c in calls] == ["planner", "controller"] and events[0]["event"] == "plan"
    assert policy.stats()["valid_answer_rate"] == 1.0


def test_near_the_target_one_fine_step_and_stage_advance():
    answers = Scripted(['{"decision":"GRASP","reasoning":"WRIST: YES. PLAN: GRASP, MV_UP","stage_complete":true}'])
    with FakeOpenAIServer(answers) as server:
        policy, calls, events = make_policy(server)
        decision = policy.decide(observation())
    assert [a.token for a in decision.actions] == ["GRASP"] and decision.step == "fine"
    assert events[-1] == {"step": 2, "event": "stage_complete", "stage": "grasp_block", "index": 1}
    assert calls[1]["usage"]["total_tokens"] > 0 and calls[1]["cost_usd"] > 0


def test_empty_grasp_reopens_rolls_back_and_says_so_next_time():
    answers = Scripted(['{"decision":"MV_UP","reasoning":"WRIST: YES"}'])
    obs = observation()
    with FakeOpenAIServer(answers) as server:
        policy, calls, events = make_policy(server)
        policy.decide(obs)  # makes the plan
        policy.plan.advance()
        grasp = HistoryEntry(2, parse_action("GRASP"), None)
        empty = dataclasses.replace(obs, step=3, history=obs.history + (grasp,),
                                    proprio=dataclasses.replace(obs.proprio, gripper_closed=True,
                                                                gripper_width=0.001))
        decision = policy.decide(empty)
        assert [a.token for a in decision.actions] == ["RELEASE"] and len(server.requests) == 2
        assert events[-1]["event"] == "failure_recovery" and policy.plan.index == 0
        reopened = dataclasses.replace(empty, step=4, history=empty.history + (
            HistoryEntry(3, parse_action("RELEASE"), None),),
            proprio=dataclasses.replace(obs.proprio, gripper_closed=False))
        answers.controller.append('{"decision":"MV_UP","reasoning":"WRIST: NO"}')
        policy.decide(reopened)
        answers.controller.append('{"decision":"MV_UP","reasoning":"WRIST: NO"}')
        policy.decide(dataclasses.replace(reopened, step=5))
    after_reopen, later = answers.prompts[-2], answers.prompts[-1]
    assert "Recent moves, newest first: RELEASE, GRASP(empty), MV_LEFT, MV_DOWN" in after_reopen
    assert "Recovery: The fingers closed on nothing" in after_reopen
    assert "WRIST CHECK" in after_reopen and "STAGE: GRASP (1 of 2)" in after_reopen
    assert "Recovery:" not in later  # said once


def test_visual_prompt_marks_the_image_sent_to_the_controller():
    answers = Scripted(['{"decision":"MV_DOWN","reasoning":"WRIST: YES"}'])
    obs = observation()
    frame = np.full((64, 64, 3), 90, np.uint8)
    obs = dataclasses.replace(obs, images={"agentview": frame, "wrist": frame.copy()})
    with FakeOpenAIServer(answers) as server:
        policy, calls, events = make_policy(server, plugins=frozenset({"subtask_planning", "visual_prompt"}))
        policy.decide(obs)
    roles = [c["role"] for c in calls]
    assert roles == ["planner", "visual_prompt", "controller"]
    controller = calls[-1]
    assert controller["image_pixel_sha256"]["wrist"] == pixel_sha256(frame)
    assert controller["image_pixel_sha256"]["agentview"] != pixel_sha256(frame)
    assert "MARKER: the red ring on the agentview image marks the block body" in controller["request"]["prompt"]


def test_situated_plan_branch_is_resolved_from_the_view():
    answers = Scripted(['{"decision":"MV_UP","reasoning":"WRIST: NO","stage_complete":true}',
                        '{"decision":"MV_RIGHT","reasoning":"WRIST: NO. the right plate is free","resolve":"right"}'],
                       plan=PLAN)
    with FakeOpenAIServer(answers) as server:
        policy, calls, events = make_policy(server, plugins=frozenset({"subtask_planning", "situated_planning"}))
        policy.decide(observation())
        # The open question is shown from the start, so the model can settle
        # it as soon as the evidence is in view.
        assert "OPEN QUESTION (not yet decided): which plate is free?" in answers.prompts[-1]
        assert '"resolve":null' in answers.prompts[-1]
        policy.decide(dataclasses.replace(observation(), step=3))
    assert "OPEN QUESTION" not in policy.controller_prompt(policy._turn(observation()))
    assert [e["event"] for e in events] == ["plan", "stage_complete", "branch_resolved"]
    assert [s["id"] for s in policy.plan.to_json()["subgoals"]] == ["grasp_block", "place_right", "retreat"]


def test_completion_cannot_skip_an_open_branch():
    answers = Scripted(['{"decision":"MV_UP","reasoning":"WRIST: NO","stage_complete":true}',
                        '{"decision":"MV_UP","reasoning":"WRIST: NO","stage_complete":true}',
                        '{"decision":"MV_UP","reasoning":"WRIST: NO","resolve":"Left","stage_complete":true}'],
                       plan=PLAN)
    with FakeOpenAIServer(answers) as server:
        policy, calls, events = make_policy(server, plugins=frozenset({"subtask_planning", "situated_planning"}))
        for step in (2, 3, 4):
            policy.decide(dataclasses.replace(observation(), step=step))
    assert [e["event"] for e in events] == ["plan", "stage_complete", "branch_resolved"]
    assert policy.plan.current().id == "place_left"


def test_demo_video_outline_feeds_the_planner():
    answers = Scripted(['{"decision":"MV_UP","reasoning":"WRIST: NO"}'])
    frames = tuple(np.full((32, 32, 3), v, np.uint8) for v in (10, 120, 240))
    with FakeOpenAIServer(answers) as server:
        policy, calls, events = make_policy(server, demo_frames=frames)
        policy.decide(observation())
    assert [c["role"] for c in calls] == ["analyst", "planner", "controller"]
    assert len(calls[0]["image_pixel_sha256"]) == 3
    assert 'REFERENCE DEMONSTRATION (follow its procedure): {"task": "block onto plate"' in answers.prompts[1]


def test_symbol_answers_map_back_to_units():
    answers = Scripted(['{"decision":"A5","reasoning":"probing"}'])
    with FakeOpenAIServer(answers) as server:
        policy, calls, _ = make_policy(server, plugins=frozenset(), representation="symbols_only")
        decision = policy.decide(observation())
    assert decision.actions[0].token == "MV_UP"
    assert "A1, A2, A3, A4, A5, A6, A7, A8, A9" in calls[0]["request"]["prompt"]


def test_effort_reaches_the_wire():
    answers = Scripted(['{"decision":"MV_UP","reasoning":"x"}'])
    with FakeOpenAIServer(answers) as server:
        policy, _, _ = make_policy(server, plugins=frozenset(), effort="high")
        policy.decide(observation())
        assert server.requests[-1]["json"]["reasoning_effort"] == "high"


@pytest.mark.parametrize("diagonals", [False, True])
def test_diagonals_are_offered_only_when_the_embodiment_grounds_them(diagonals):
    answers = Scripted(['{"decision":"MV_FWD+MV_LEFT","reasoning":"the plate is off to the front left"}',
                        '{"decision":"MV_FWD","reasoning":"one axis at a time"}'])
    with FakeOpenAIServer(answers) as server:
        policy, calls, _ = make_policy(server, EmbodimentSpec(composite_moves=diagonals),
                                       plugins=frozenset())
        decision = policy.decide(observation())
    prompt = calls[0]["request"]["prompt"]
    assert ("MV_FWD+MV_LEFT" in prompt) == diagonals
    assert ("go both ways in one step" in prompt) == diagonals
    # Off, a diagonal is not in the alphabet: the harness asks for a repair.
    assert decision.actions[0].token == ("MV_FWD+MV_LEFT" if diagonals else "MV_FWD")
    assert len(calls) == (1 if diagonals else 2)
