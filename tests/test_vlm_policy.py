"""The harness's own behaviours, one decision at a time, over loopback HTTP
(the scripted answers stand in for a model's judgement)."""

import dataclasses
import json

import numpy as np
import pytest

from fake_providers import FakeOpenAIServer
from pydrake.math import RigidTransform
from showharness_drake.actions import parse_action
from showharness_drake.agent.backends.factory import make_backend
from showharness_drake.agent.backends.profiles import BackendProfile
from showharness_drake.agent.plugins import PLUGIN_NAMES
from showharness_drake.agent.policy import HistoryEntry, pixel_sha256
from showharness_drake.agent.vlm_policy import VlmOptions, VlmPolicy
from showharness_drake.embodiment import EmbodimentSpec
from test_plugins import PLAN, observation

STAGES = {"subgoals": [s for s in PLAN["subgoals"] if "question" not in s]}
REST = {"subgoals": [{"id": "place_right", "target": "right plate", "affordance": "plate centre",
                      "motion": "PLACE", "description": "over the right plate and let go",
                      "completion": "block on the right plate"}]}


class Scripted:
    """Answers by role: the planner (first plan, then the rest after a
    question is answered), the locator, the verifier, the analyst, the controller."""

    def __init__(self, controller, plan=STAGES, rest=REST, point='{"point": [500, 250]}',
                 verdicts=None):
        self.controller = list(controller)
        self.plan, self.rest = plan, rest
        self.point = point
        self.verdicts = list(verdicts or [])
        self.prompts = []
        self.views = []

    def __call__(self, request):
        text = FakeOpenAIServer.request_text(request)
        self.prompts.append(text)
        self.views.append(FakeOpenAIServer.request_views(request))
        if "ROLE: SubgoalPlanner" in text:
            return json.dumps(self.rest if "PROGRESS:" in text else self.plan)
        if "ROLE: AffordanceLocator" in text:
            return self.point
        if "ROLE: MarkerVerifier" in text:
            views = self.views[-1]
            verdict = self.verdicts.pop(0) if self.verdicts else True
            return json.dumps({v: verdict for v in views})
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


def test_done_completes_the_stage_and_the_policy_asks_again():
    answers = Scripted(['{"decision":"DONE","reasoning":"WRIST: YES. the block is between the fingers"}',
                        '{"decision":"MV_UP","reasoning":"WRIST: YES. PLAN: MV_UP, MV_UP"}',
                        '{"decision":"DONE","reasoning":"WRIST: YES. the block is above the table"}'])
    with FakeOpenAIServer(answers) as server:
        policy, calls, events = make_policy(server)
        decision = policy.decide(observation())
        # The DONE of a stage never leaves the policy: the next stage is asked at once.
        assert [a.token for a in decision.actions] == ["MV_UP"] and decision.step == "fine"
        assert [c["role"] for c in calls] == ["planner", "controller", "controller"]
        assert "STAGE: GRASP (1 of 2)" in answers.prompts[1]
        assert "STAGE: LIFT (2 of 2)" in answers.prompts[2]
        assert events[-1] == {"step": 2, "event": "stage_complete", "stage": "grasp_block", "index": 1}
        # The stage it was played under goes into the step row (FT conditioning's subtask).
        assert decision.info["subtask"] == "LIFT: red block"
        # The DONE of the last stage is the one that ends the episode.
        final = policy.decide(dataclasses.replace(observation(), step=3))
    assert [a.token for a in final.actions] == ["DONE"]
    assert [e["event"] for e in events] == ["plan", "stage_complete"]
    assert calls[1]["usage"]["total_tokens"] > 0 and calls[1]["cost_usd"] > 0


def test_field_option_keeps_the_earlier_stage_contract():
    answers = Scripted(['{"decision":"GRASP","reasoning":"WRIST: YES","stage_complete":true}',
                        '{"decision":"DONE","reasoning":"WRIST: YES"}'])
    with FakeOpenAIServer(answers) as server:
        policy, calls, events = make_policy(server, stage_signal="field")
        first = policy.decide(observation())
        second = policy.decide(dataclasses.replace(observation(), step=3))
    assert '"stage_complete":false' in answers.prompts[1]
    assert [a.token for a in first.actions] == ["GRASP"] and policy.plan.index == 1
    # Any DONE goes out, with a stage still to do.
    assert [a.token for a in second.actions] == ["DONE"]
    assert [c["role"] for c in calls] == ["planner", "controller", "controller"]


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


def two_views():
    obs = observation()
    frame = np.full((64, 64, 3), 90, np.uint8)
    return dataclasses.replace(obs, images={"agentview": frame, "wrist": frame.copy()}), frame


def moved(obs, dx, step):
    X = RigidTransform(obs.proprio.ee_pose.rotation(), obs.proprio.ee_pose.translation() + [dx, 0, 0])
    return dataclasses.replace(obs, step=step, proprio=dataclasses.replace(obs.proprio, ee_pose=X))


VP = frozenset({"subtask_planning", "visual_prompt", "multi_view"})


def test_visual_prompt_locates_once_per_stage_verifies_and_marks_every_view():
    answers = Scripted(['{"decision":"MV_DOWN","reasoning":"WRIST: YES"}'] * 3
                       + ['{"decision":"DONE","reasoning":"WRIST: YES"}',
                          '{"decision":"MV_UP","reasoning":"WRIST: YES"}'])
    obs, frame = two_views()
    with FakeOpenAIServer(answers) as server:
        policy, calls, events = make_policy(server, plugins=VP)
        policy.decide(obs)
        roles = [c["role"] for c in calls]
        assert roles == ["planner", "visual_prompt", "visual_prompt", "visual_verify", "controller"]
        assert answers.views[1:4] == [["agentview"], ["wrist"], ["agentview", "wrist"]]
        assert "ROLE: MarkerVerifier" in answers.prompts[3] and '"wrist": true or false' in answers.prompts[3]
        controller = calls[-1]
        assert all(h != pixel_sha256(frame) for h in controller["image_pixel_sha256"].values())
        assert ("MARKER: the red ring on the agentview and wrist images marks the block body"
                in controller["request"]["prompt"])
        # Same stage, same hand pose: the marks are kept, no locator call.
        policy.decide(dataclasses.replace(obs, step=3))
        assert [c["role"] for c in calls[5:]] == ["controller"]
        assert calls[-1]["image_pixel_sha256"] == controller["image_pixel_sha256"]
        # The hand moved: only the wrist camera's mark is found again.
        policy.decide(moved(obs, 0.02, 4))
        assert [c["role"] for c in calls[6:]] == ["visual_prompt", "visual_verify", "controller"]
        assert answers.views[6] == ["wrist"]
        # A new stage: both views are located for it.
        policy.decide(moved(obs, 0.02, 5))
    after_done = [c["role"] for c in calls[9:]]
    assert after_done == ["controller", "visual_prompt", "visual_prompt", "visual_verify", "controller"]
    assert "marks the block body" in answers.prompts[-1] and "STAGE: LIFT" in answers.prompts[-1]


def test_a_rejected_mark_is_located_again_and_never_shown_unconfirmed():
    answers = Scripted(['{"decision":"MV_DOWN","reasoning":"WRIST: YES"}'] * 2, verdicts=[False, True])
    obs, frame = two_views()
    with FakeOpenAIServer(answers) as server:
        policy, calls, events = make_policy(server, plugins=VP)
        policy.decide(obs)
        roles = [c["role"] for c in calls]
        assert roles == ["planner"] + ["visual_prompt"] * 2 + ["visual_verify"] \
            + ["visual_prompt"] * 2 + ["visual_verify", "controller"]
        verified = [e for e in events if e["event"] == "visual_prompt_verified"]
        assert [e["verdicts"] for e in verified] == [{"agentview": False, "wrist": False},
                                                    {"agentview": True, "wrist": True}]
    answers = Scripted(['{"decision":"MV_DOWN","reasoning":"WRIST: YES"}'], verdicts=[False, False])
    with FakeOpenAIServer(answers) as server:
        policy, calls, events = make_policy(server, plugins=VP)
        policy.decide(obs)
    assert calls[-1]["image_pixel_sha256"] == {"agentview": pixel_sha256(frame),
                                               "wrist": pixel_sha256(frame)}
    assert "MARKER" not in calls[-1]["request"]["prompt"]


def test_the_locator_saying_not_visible_leaves_the_view_unmarked():
    answers = Scripted(['{"decision":"MV_DOWN","reasoning":"WRIST: NO"}'], point='{"point": null}')
    obs, frame = two_views()
    with FakeOpenAIServer(answers) as server:
        policy, calls, events = make_policy(server, plugins=VP)
        policy.decide(obs)
    assert [c["role"] for c in calls] == ["planner", "visual_prompt", "visual_prompt", "controller"]
    assert "MARKER" not in calls[-1]["request"]["prompt"]


@pytest.mark.parametrize("multi_view", [True, False])
def test_multi_view_off_sends_the_agentview_alone(multi_view):
    """The paper's leave-one-out arm is global-view input alone: no wrist
    image on the wire, for any role, and no text that names it."""
    answers = Scripted(['{"decision":"MV_DOWN","reasoning":"NEAR: YES"}'])
    obs, _ = two_views()
    plugins = frozenset(PLUGIN_NAMES) if multi_view else frozenset(PLUGIN_NAMES) - {"multi_view"}
    with FakeOpenAIServer(answers) as server:
        policy, calls, events = make_policy(server, plugins=plugins)
        policy.decide(obs)
        sent = [FakeOpenAIServer.request_views(r.json) for r in server.requests]
        images = [len(FakeOpenAIServer.request_images(r.json)) for r in server.requests]
    roles = [c["role"] for c in calls]
    assert roles[0] == "planner" and roles[-1] == "controller"
    expected = ["agentview", "wrist"] if multi_view else ["agentview"]
    assert sent[0] == sent[-1] == expected and images[-1] == len(expected)
    assert all(views and set(views) <= set(expected) for views in sent)
    if not multi_view:
        assert all("wrist" not in p.lower() for p in answers.prompts)


def test_an_answered_question_makes_the_planner_rebuild_the_rest():
    answers = Scripted(['{"decision":"DONE","reasoning":"WRIST: YES. grasped"}',
                        '{"decision":"MV_UP","reasoning":"WRIST: YES"}',
                        '{"decision":"DONE","reasoning":"WRIST: NO. lifted"}',
                        # The stages are done, the question is open.
                        '{"decision":"DONE","reasoning":"WRIST: NO. all done?"}',
                        '{"decision":"MV_RIGHT","reasoning":"WRIST: NO. the right plate is free",'
                        '"resolve":"the right one, the left holds a cup"}',
                        '{"decision":"MV_RIGHT","reasoning":"WRIST: NO"}'],
                       plan=PLAN)
    with FakeOpenAIServer(answers) as server:
        policy, calls, events = make_policy(server, plugins=frozenset({"subtask_planning",
                                                                       "situated_planning"}))
        policy.decide(observation())
        # The open question is shown from the start, so the model can settle
        # it as soon as the evidence is in view.
        assert "OPEN QUESTION (not yet decided): which plate is free?" in answers.prompts[-1]
        assert "Foreseen answers: left, right" in answers.prompts[-1]
        assert '"resolve":null' in answers.prompts[-1]
        decision = policy.decide(dataclasses.replace(observation(), step=3))
        # The answer's move runs; the next decision works on the rebuilt plan.
        policy.decide(dataclasses.replace(observation(), step=4))
    assert [a.token for a in decision.actions] == ["MV_RIGHT"]
    assert [e["event"] for e in events] == ["plan", "stage_complete", "stage_complete",
                                            "done_with_open_question", "question_answered", "replan"]
    replan = [c for c in calls if c["role"] == "planner"][1]["request"]["prompt"]
    assert "ROLE: SubgoalPlanner" in replan and "PROGRESS: stages already complete: grasp_block" in replan
    assert "lift_block (raise the block)" in replan
    assert '"which plate is free?" has been answered from the current images: the right one' in replan
    answered = next(e for e in events if e["event"] == "question_answered")
    assert answered["foreseen"] is False   # an outcome the planner did not list is fine
    assert [s["id"] for s in policy.plan.to_json()["subgoals"]] == ["grasp_block", "lift_block",
                                                                     "place_right"]
    assert "STAGE: PLACE (3 of 3)" in answers.prompts[-1] and "OPEN QUESTION" not in answers.prompts[-1]


def test_the_initial_planner_prompt_asks_to_defer_and_is_unchanged_without_it():
    answers = Scripted(['{"decision":"MV_UP","reasoning":"x"}'] * 2)
    with FakeOpenAIServer(answers) as server:
        policy, calls, _ = make_policy(server, plugins=frozenset({"subtask_planning"}))
        policy.decide(observation())
        situated, _, _ = make_policy(server, plugins=frozenset({"subtask_planning",
                                                                "situated_planning"}))
        situated.decide(observation())
    plain, deferring = answers.prompts[0], answers.prompts[2]
    assert "do not plan every case" in deferring and "do not plan every case" not in plain
    assert "PROGRESS" not in plain + deferring
    assert deferring.replace(situated.plugins["situated_planning"].planner_rule() + "\n", "") == plain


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
    assert "A1, A2, A3, A4, A5, A6, GRASP, RELEASE, DONE" in calls[0]["request"]["prompt"]


def test_symbols_only_probes_and_keeps_what_it_learned():
    """Setting D: the agent tries a symbol, sees the view from before and
    after it, and what it records stays in its context."""
    answers = Scripted(['{"decision":"A3","reasoning":"probing A3","learned":{}}',
                        '{"decision":"A5","reasoning":"the gripper went left",'
                        '"learned":{"A3":"moves the gripper to the image left","MV_UP":"no"}}',
                        '{"decision":"A1","reasoning":"probing A1"}'])
    obs, frame = two_views()
    after = np.full((64, 64, 3), 200, np.uint8)
    with FakeOpenAIServer(answers) as server:
        policy, calls, events = make_policy(server, plugins=frozenset({"multi_view"}),
                                            representation="symbols_only")
        policy.decide(obs)
        second = dataclasses.replace(obs, step=3, images={"agentview": after, "wrist": frame})
        policy.decide(second)
        policy.decide(dataclasses.replace(second, step=4))
    first_prompt, second_prompt, third_prompt = answers.prompts
    assert answers.views[0] == ["agentview", "wrist"]
    assert answers.views[1] == ["agentview_before", "agentview", "wrist"]
    assert calls[1]["image_pixel_sha256"]["agentview_before"] == pixel_sha256(frame)
    assert calls[2]["image_pixel_sha256"]["agentview_before"] == pixel_sha256(after)
    assert "SYMBOLS: what A1, A2, A3, A4, A5, A6 do is not given" in first_prompt
    assert "'agentview_before' was taken before your newest decision" in second_prompt
    assert '"learned":{}}' in first_prompt and "What you recorded" not in second_prompt
    assert "What you recorded about the symbols: A3: moves the gripper to the image left" in third_prompt
    assert events == [{"step": 3, "event": "symbols_learned",
                       "learned": {"A3": "moves the gripper to the image left"},
                       "truth": {"A3": "MV_LEFT"}}]


def test_a_rotation_about_an_offered_axis_reaches_the_decision():
    answers = Scripted(['{"decision":"ROTATE_CW:x","reasoning":"tilt to match the carrot"}'])
    with FakeOpenAIServer(answers) as server:
        policy, calls, _ = make_policy(server, plugins=frozenset(), rotation=True)
        decision = policy.decide(observation())
    assert decision.actions[0].unit.value == "ROTATE_CW" and decision.actions[0].axis == "x"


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
