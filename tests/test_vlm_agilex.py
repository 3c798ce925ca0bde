"""The zero-shot VLM agent on the AgileX scenarios, closed loop in Drake,
over real HTTP on 127.0.0.1 in the OpenAI wire format.

The "model" is a scripted answer sequence (a fake for a frontier model's
judgement only): these tests check the harness around it (what each call
carries, how answers become units on which arm, logging, STILL and DONE),
not any model's judgement. The two-arm rig steps slowly on a small machine,
so each episode is a handful of decisions.
"""

import json

import numpy as np
import pytest
from pydrake.math import RigidTransform

from fake_providers import FakeOpenAIServer
from showharness_drake.actions import MOVE_DIRECTIONS, Unit, single
from showharness_drake.agent.backends.factory import make_backend
from showharness_drake.agent.backends.profiles import BackendProfile
from showharness_drake.agent.joint_vlm_policy import JOINT_PLUGINS, JointVlmPolicy
from showharness_drake.agent.policies.independent import IndependentArms
from showharness_drake.agent.policy import HistoryEntry, Observation, Proprioception, pixel_sha256
from showharness_drake.agent.vlm_policy import VlmOptions, VlmPolicy
from showharness_drake.agent.vlm_settings import VlmSettings
from showharness_drake.data.episodes import read_episode
from showharness_drake.episode import run_episode
from showharness_drake.policy_registry import make_policy
from showharness_drake.scenario import load_scenario
from showharness_drake.tasks import get_task
from showharness_drake.tasks.trial import prepare_trial

DUAL_TASK = "tidy_the_table"


@pytest.fixture(scope="module")
def dual():
    return load_scenario("agilex_dual_sim")


def rows(path, name):
    return [json.loads(line) for line in (path / name).read_text().splitlines()]


def profile_for(server):
    return BackendProfile(provider="openai", base_url=server.base_url, model="gpt-test",
                          api_key_env=None, image_size=256, max_retries=1, effort="medium",
                          price_input_per_mtok=1.0, price_output_per_mtok=4.0)


def vlm_settings(server, arms, plugins=None):
    """The registry's path: the local-server profile pointed at the loopback server."""
    return VlmSettings(backend="vllm", base_url=server.base_url, model="scripted", arms=arms,
                       plugins=plugins)


def moved_along(row, spec, unit: str) -> float:
    """How far (m) the tool moved along the unit's semantic direction."""
    delta = np.array(row["ee_pose_after"][:3]) - np.array(row["ee_pose"][:3])
    direction = spec.R_E @ np.array(MOVE_DIRECTIONS[Unit(unit)], dtype=float)
    return float(delta @ direction)


class Script:
    """Answers in order, one per request; records each request's prompt and views."""

    def __init__(self, answers):
        self.answers = list(answers)
        self.prompts, self.views = [], []

    def __call__(self, request):
        self.prompts.append(FakeOpenAIServer.request_text(request))
        self.views.append(FakeOpenAIServer.request_views(request))
        return self.answers.pop(0)


def joint(left, right, reasoning="scripted"):
    return json.dumps({"left": left, "right": right, "reasoning": reasoning})


# -- (a) one Piper, the ordinary single-arm agent -------------------------------------------

def test_single_piper_plays_the_answered_units_and_logs_each_call(tmp_path):
    scenario = load_scenario("piper_sim")
    plan = {"subgoals": [{"id": "grasp_block", "target": "red block", "affordance": "block body",
                          "motion": "GRASP", "description": "reach the block",
                          "completion": "the block is between the fingers"}]}
    units = ["MV_DOWN", "MV_LEFT", "MV_FWD"]
    answers = (["```json\n" + json.dumps(plan) + "\n```"]
               + [json.dumps({"decision": u, "reasoning": "WRIST: YES. scripted"}) for u in units]
               + [json.dumps({"decision": "DONE", "reasoning": "WRIST: YES. the goal is visible"})])
    script = Script(answers)
    with FakeOpenAIServer(script) as server:
        vlm = VlmPolicy(make_backend(profile_for(server)), scenario.embodiment,
                        VlmOptions(reference_view=scenario.reference_view))
        result = run_episode(prepare_trial(scenario, get_task("block_to_plate")), vlm,
                             tmp_path / "piper")
    steps = read_episode(tmp_path / "piper").steps
    calls = rows(tmp_path / "piper", "calls.jsonl")
    assert [s["token"] for s in steps] == units + ["DONE"]
    assert result.steps == 4 and not script.answers
    assert [c["role"] for c in calls] == ["planner"] + ["controller"] * 4
    frames = {s["step"]: s["frame_pixel_sha256"] for s in steps}
    for call in calls[1:]:
        assert call["image_pixel_sha256"] == frames[call["step"]]
        assert set(call["image_pixel_sha256"]) == {"agentview", "wrist"}
        assert "TASK: Pick up the red block" in call["request"]["prompt"]
        assert call["valid"] and call["usage"]["total_tokens"] > 0 and call["latency_s"] > 0
    # The Piper moved as answered (fine steps: the model said the target is in the wrist view).
    for row in steps[:3]:
        assert row["step_size"] == pytest.approx(scenario.embodiment.fine_step)
        assert moved_along(row, scenario.embodiment, row["token"]) > 0.6 * scenario.embodiment.fine_step
    # The prompt carried the Piper's proprioception and the moves made so far.
    assert "Recent moves, newest first: MV_LEFT, MV_DOWN" in calls[3]["request"]["prompt"]


# -- (b) the joint form on the two-arm rig ---------------------------------------------------

def test_joint_form_moves_both_arms_with_one_call_per_decision(dual, tmp_path):
    answers = [joint("MV_UP", "MV_LEFT"),
               joint("STILL", "MV_UP"),
               joint("DONE", "MV_RIGHT"),
               # The left arm is finished: its answer is ignored, the right one ends the episode.
               joint("MV_FWD", "DONE")]
    script = Script(answers)
    task = get_task(DUAL_TASK)
    with FakeOpenAIServer(script) as server:
        trial = prepare_trial(dual, task)
        policy = make_policy("vlm", trial, vlm_settings(server, "joint", plugins="-subtask_planning"))
        assert isinstance(policy, JointVlmPolicy)
        result = run_episode(trial, policy, tmp_path / "joint")
    out = tmp_path / "joint"
    steps, calls = read_episode(out).steps, rows(out, "calls.jsonl")
    events = rows(out, "events.jsonl") if (out / "events.jsonl").exists() else []
    assert not script.answers and result.reason == "done"
    # One call per decision, carrying the shared view then each wrist view, in that order.
    assert len(calls) == 4 and all(c["role"] == "controller" and c["valid"] for c in calls)
    assert script.views == [["agentview", "left_wrist", "right_wrist"]] * 4
    assert all(list(c["image_pixel_sha256"]) == ["agentview", "left_wrist", "right_wrist"]
               for c in calls)
    assert [c["arms_asked"] for c in calls] == [["left", "right"]] * 3 + [["right"]]
    # Each arm ran its own answer; the finished left arm was not asked again
    # (the DecisionSystem holds it, an idle STILL, not the ignored MV_FWD).
    by_arm = {arm: [(s["token"], s["source"]) for s in steps if s["arm"] == arm]
              for arm in ("left", "right")}
    assert by_arm == {"left": [("MV_UP", "policy"), ("STILL", "policy"), ("DONE", "policy"),
                               ("STILL", "idle")],
                      "right": [(u, "policy") for u in ("MV_LEFT", "MV_UP", "MV_RIGHT", "DONE")]}
    first = {s["arm"]: s for s in steps if s["step"] == steps[0]["step"]}
    for arm, unit in (("left", "MV_UP"), ("right", "MV_LEFT")):
        assert moved_along(first[arm], dual.arm(arm).embodiment, unit) > 0.01
    still = next(s for s in steps if s["arm"] == "left" and s["token"] == "STILL")
    assert np.linalg.norm(np.subtract(still["ee_pose_after"][:3], still["ee_pose"][:3])) < 0.003
    # Both arms' state is in the one prompt; the last says the left arm is finished.
    prompts = [c["request"]["prompt"] for c in calls]
    assert "LEFT ARM:" in prompts[0] and "RIGHT ARM:" in prompts[0]
    assert '{"left":"ONE_ACTION","right":"ONE_ACTION"' in prompts[0]
    assert "Recent moves, newest first: MV_UP, MV_LEFT" in prompts[2]   # the right arm's
    assert "LEFT ARM: finished" in prompts[3]
    assert [e["units"] for e in events if e["event"] == "finished_arm_answer_ignored"] == \
        [{"left": "MV_FWD"}]
    frames = {s["step"]: s["frame_pixel_sha256"] for s in steps}
    for call in calls:
        sent = call["image_pixel_sha256"]
        assert all(sent[v] == frames[call["step"]][v] for v in sent)
    assert result.policy_stats["model_calls"] == 4
    assert result.policy_stats["valid_answer_rate"] == 1.0


def _observation(dual, arm, step, history=()):
    proprio = Proprioception(ee_pose=RigidTransform([0.4, 0.2, 0.18]),
                             ee_setpoint=RigidTransform([0.4, 0.2, 0.18]), gripper_width=0.07,
                             gripper_closed=False, joint_positions=np.zeros(6), wrench=np.zeros(6))
    images = {name: np.full((8, 8, 3), i * 40, np.uint8)
              for i, name in enumerate(("agentview", "left_wrist", "right_wrist"))}
    return Observation(step, 0.0, "tidy up", images, proprio, history, arm=arm)


def test_joint_form_repairs_once_then_holds_both_arms_still(dual):
    """Straight against the policy (no simulation needed): a malformed answer
    gets one repair request with the dual contract; a second one, both arms STILL."""
    script = Script(["I would move the left arm forward.", joint("MV_FWD", "WAVE"),
                     "not json", joint("GRASP", "STILL")])
    logged = []
    with FakeOpenAIServer(script) as server:
        policy = JointVlmPolicy(make_backend(profile_for(server)),
                                {a.name: a.embodiment for a in dual.arms},
                                {a.name: a.views for a in dual.arms},
                                VlmOptions(plugins=JOINT_PLUGINS - {"subtask_planning"}),
                                call_log=logged.append)
        observations = {arm: _observation(dual, arm, 0) for arm in ("left", "right")}
        held = policy.decide_joint(observations)
        history = (HistoryEntry(0, single(Unit.STILL), None),)
        repaired = policy.decide_joint({arm: _observation(dual, arm, 1, history)
                                        for arm in ("left", "right")})
    assert {arm: d.actions[0].token for arm, d in held.items()} == {"left": "STILL", "right": "STILL"}
    assert all(d.info["valid"] is False for d in held.values())
    assert {arm: d.actions[0].token for arm, d in repaired.items()} == {"left": "GRASP",
                                                                        "right": "STILL"}
    assert [r["role"] for r in logged] == ["controller", "repair", "controller", "repair"]
    assert logged[1]["outcome"] == "no_motion" and "WAVE" in logged[1]["problem"]
    assert "could not be used" in script.prompts[1] and '"left":"ONE_ACTION"' in script.prompts[1]
    stats = policy.stats()
    assert stats["fallback_no_motion"] == 1 and stats["repaired_answers"] == 1
    # As the single-arm agent counts: a repaired answer is not a valid first answer.
    assert stats["valid_answer_rate"] == 0.0 and stats["model_calls"] == 4
    assert logged[0]["image_pixel_sha256"]["right_wrist"] == pixel_sha256(
        observations["right"].images["right_wrist"])


def test_joint_form_refuses_what_it_cannot_play(dual):
    trial = prepare_trial(dual, get_task(DUAL_TASK))
    with pytest.raises(ValueError, match="action_chunking"):
        make_policy("vlm", trial, VlmSettings(backend="vllm", plugins="+action_chunking"))
    with pytest.raises(ValueError, match="symbols_only"):
        make_policy("vlm", trial, VlmSettings(backend="vllm", representation="symbols_only"))
    with pytest.raises(ValueError, match="arms: 'both'"):
        make_policy("vlm", trial, VlmSettings(backend="vllm", arms="both"))


# -- (c) two independent single-arm agents ---------------------------------------------------

@pytest.mark.parametrize("name, arms", [("vlm", "independent"), ("vlm-independent", "joint")])
def test_independent_agents_each_see_only_their_own_views(dual, tmp_path, name, arms):
    """`vlm` with arms=independent and the `vlm-independent` entry (whatever
    the run-wide arms option says) play one single-arm agent per arm."""
    scripts = {"left_wrist": ["MV_UP", "DONE"], "right_wrist": ["MV_LEFT", "MV_DOWN", "DONE"]}
    seen = []

    def answer(request):
        views = FakeOpenAIServer.request_views(request)
        seen.append(views)
        unit = scripts[views[-1]].pop(0)
        return json.dumps({"decision": unit, "reasoning": "WRIST: YES. scripted"})

    task = get_task(DUAL_TASK)
    with FakeOpenAIServer(answer) as server:
        trial = prepare_trial(dual, task)
        policy = make_policy(name, trial,
                             vlm_settings(server, arms, plugins="multi_view,proprioception,action_history"))
        assert isinstance(policy, IndependentArms)
        result = run_episode(trial, policy, tmp_path / name)
    out = tmp_path / name
    steps, calls = read_episode(out).steps, rows(out, "calls.jsonl")
    assert result.reason == "done" and not any(scripts.values())
    # Each agent's calls carry the shared view and its own wrist view, nothing else.
    assert {tuple(v) for v in seen} == {("agentview", "left_wrist"), ("agentview", "right_wrist")}
    for call in calls:
        assert list(call["image_pixel_sha256"]) == ["agentview", f"{call['arm']}_wrist"]
    assert sorted(c["arm"] for c in calls) == ["left"] * 2 + ["right"] * 3
    # The left agent's DONE ended its part; the rig held it (idle) while the right one went on.
    assert {arm: [(s["token"], s["source"]) for s in steps if s["arm"] == arm]
            for arm in ("left", "right")} == \
        {"left": [("MV_UP", "policy"), ("DONE", "policy"), ("STILL", "idle")],
         "right": [(u, "policy") for u in ("MV_LEFT", "MV_DOWN", "DONE")]}
    first = {s["arm"]: s for s in steps if s["step"] == steps[0]["step"]}
    assert moved_along(first["left"], dual.arm("left").embodiment, "MV_UP") > 0.01
    assert moved_along(first["right"], dual.arm("right").embodiment, "MV_LEFT") > 0.01
    assert set(result.policy_stats) == {"left", "right"}


# -- both forms as columns of one eval table --------------------------------------------------

PLAN_ONE_STAGE = {"subgoals": [{"id": "tidy", "target": "the objects on its side",
                                "affordance": "object body", "motion": "GRASP",
                                "description": "tidy", "completion": "the bowl holds them"}]}


def _done_at_once(request):
    """DONE in whichever contract the prompt shows (the planner gets a one-stage plan)."""
    prompt = FakeOpenAIServer.request_text(request)
    if "ROLE: SubgoalPlanner" in prompt:
        return json.dumps(PLAN_ONE_STAGE)
    if '"left":"ONE_ACTION"' in prompt:
        return joint("DONE", "DONE")
    return json.dumps({"decision": "DONE", "reasoning": "WRIST: YES. done"})


def test_eval_has_the_joint_and_the_independent_form_as_columns(tmp_path):
    from showharness_drake.eval import Cell, EvalError, run_suite, write_report
    cells = [Cell(DUAL_TASK, scenario="agilex_dual_sim")]
    policies = ["vlm:vllm", "vlm-independent:vllm"]
    with FakeOpenAIServer(_done_at_once) as server:
        settings = VlmSettings(base_url=server.base_url, model="scripted")
        # A plugin the joint form lacks is refused before any trial, the column named.
        with pytest.raises(EvalError, match=r"vlm:vllm.*action_chunking"):
            run_suite(cells, policies, 1, 0, 1, tmp_path / "bad", progress=False,
                      vlm_settings=VlmSettings(base_url=server.base_url, plugins="+action_chunking"))
        assert server.request_count == 0
        results = run_suite(cells, policies, 1, 0, 1, tmp_path / "run", progress=False,
                            vlm_settings=settings)
        write_report(results, tmp_path / "run")
    by_policy = {row["policy"]: row for row in results}
    assert set(by_policy) == set(policies)
    assert all(row["reason"] == "done" for row in results)
    calls = {p: rows(tmp_path / "run" / by_policy[p]["episode"], "calls.jsonl") for p in policies}
    # The joint form: a plan per arm, then one controller call for both arms;
    # independent: a planner and a controller per arm, each with its own wrist view.
    assert [(c["role"], c.get("arm"), list(c["image_pixel_sha256"])) for c in calls["vlm:vllm"]] == \
        [("planner", arm, ["agentview", "left_wrist", "right_wrist"]) for arm in ("left", "right")] \
        + [("controller", None, ["agentview", "left_wrist", "right_wrist"])]
    assert sorted((c["arm"], c["role"]) for c in calls["vlm-independent:vllm"]) == \
        [("left", "controller"), ("left", "planner"), ("right", "controller"), ("right", "planner")]
    table = (tmp_path / "run" / "summary.md").read_text()
    assert "vlm:vllm" in table and "vlm-independent:vllm" in table



def test_cli_arms_flag_picks_the_form(tmp_path, capsys):
    from showharness_drake.cli import main
    with FakeOpenAIServer(_done_at_once) as server:
        common = ["sim", "--scenario", "agilex_dual_sim", "--task", DUAL_TASK, "--policy", "vlm",
                  "--backend", "vllm", "--base-url", server.base_url, "--model", "scripted"]
        # Exit 1: the episodes run to the end, the scripted DONE leaves the table untidy.
        assert main(common + ["--arms", "independent", "--plugins", "none",
                              "--out", str(tmp_path / "independent")]) == 1
        assert main(common + ["--out", str(tmp_path / "joint")]) == 1
        capsys.readouterr()
        assert main(common + ["--plugins=+visual_prompt", "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "visual_prompt" in err[0]
    independent = rows(tmp_path / "independent", "calls.jsonl")
    assert sorted(c["arm"] for c in independent) == ["left", "right"]
    joint_calls = rows(tmp_path / "joint", "calls.jsonl")
    assert [(c["role"], c.get("arm")) for c in joint_calls] == [
        ("planner", "left"), ("planner", "right"), ("controller", None)]
    assert not (tmp_path / "bad").exists()
