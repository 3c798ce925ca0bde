"""The zero-shot harness end to end over real HTTP on 127.0.0.1.

The "model" behind the loopback servers is the privileged oracle: it answers
the planner with a fixed plan and the controller with the oracle's next unit,
in each provider's real wire format. So these tests check the harness and the
wire path (prompting, images, parsing, plugins, logging, caching), NOT any
model's judgement.
"""

import dataclasses
import json

import pytest

from fake_providers import FakeGeminiServer, FakeOpenAIServer
from showharness_drake.agent.backends.base import ModelRequest
from showharness_drake.agent.backends.cache import ResponseCache
from showharness_drake.agent.backends.profiles import BackendProfile, make_backend
from showharness_drake.agent.policies import OraclePolicy
from showharness_drake.agent.vlm_policy import VlmOptions, VlmPolicy
from showharness_drake.episode import run_episode
from showharness_drake.tasks import get_task

PLAN = {"subgoals": [
    {"id": "grasp_block", "target": "red block", "affordance": "block body", "motion": "GRASP",
     "description": "centre the open fingers on the block and close", "completion": "block between the fingers"},
    {"id": "lift_block", "target": "red block", "affordance": "block body", "motion": "LIFT",
     "description": "raise the block", "completion": "block above the table"},
    {"id": "place_block", "target": "plate", "affordance": "plate centre", "motion": "PLACE",
     "description": "carry the block over the plate and let go", "completion": "block on the plate"},
    {"id": "retreat", "target": "gripper", "affordance": "none", "motion": "RETREAT",
     "description": "rise clear", "completion": "gripper above the block"}]}


class OracleBehindTheServer:
    """A privileged wrapper: the oracle (playing the model) sees ground truth,
    the VLM harness sees only what a real robot gives it."""

    name = "vlm"
    privileged = True

    def __init__(self, vlm: VlmPolicy, oracle: OraclePolicy):
        self.vlm, self.oracle, self.latest = vlm, oracle, None

    def reset(self, task, seed):
        self.vlm.reset(task, seed)
        self.oracle.reset(task, seed)

    def attach_logs(self, calls, events):
        self.vlm.attach_logs(calls, events)

    def stats(self):
        return self.vlm.stats()

    def decide(self, observation):
        self.latest = observation
        return self.vlm.decide(dataclasses.replace(observation, privileged=None))

    def answer(self, prompt_text: str) -> str:
        if "ROLE: SubgoalPlanner" in prompt_text:
            return "Here is the plan:\n```json\n" + json.dumps(PLAN) + "\n```"
        decision = self.oracle.decide(self.latest)
        unit = decision.actions[0].units[0].value if decision.actions[0].is_move else \
            decision.actions[0].token
        wrist = "YES" if decision.step == "fine" else "NO"
        return json.dumps({"decision": unit, "reasoning": f"WRIST: {wrist}. The oracle moves {unit}.",
                           "stage_complete": unit in ("GRASP", "RELEASE")})


def profile_for(server, provider, model):
    return BackendProfile(provider=provider, base_url=server.base_url, model=model,
                          api_key_env=None, image_size=256, max_retries=1, effort="medium",
                          price_input_per_mtok=1.0, price_output_per_mtok=4.0)


def run(scenario, tmp_path, server_cls, provider, model, cache=None, name="episode"):
    task = get_task("block_to_plate")
    holder = {}
    with server_cls(lambda request: holder["bridge"].answer(server_cls.request_text(request))) as server:
        backend = make_backend(profile_for(server, provider, model), cache=cache)
        vlm = VlmPolicy(backend, scenario.embodiment, VlmOptions(rotation=True))
        holder["bridge"] = OracleBehindTheServer(vlm, OraclePolicy(scenario.embodiment, task.goal))
        result = run_episode(scenario, task, holder["bridge"], 1, tmp_path / name)
        return result, server, tmp_path / name


def rows(path, name):
    return [json.loads(line) for line in (path / name).read_text().splitlines()]


def test_openai_wire_episode_succeeds_and_logs_every_call(scenario, tmp_path):
    result, server, out = run(scenario, tmp_path, FakeOpenAIServer, "openai", "gpt-test")
    assert result.success, result
    assert result.policy_stats["valid_answer_rate"] == 1.0
    calls = rows(out, "calls.jsonl")
    steps = rows(out, "steps.jsonl")
    assert len(server.requests) == len(calls) == 1 + result.steps  # planner + one per unit
    assert calls[0]["role"] == "planner" and calls[0]["parsed"]["subgoals"][0]["id"] == "grasp_block"
    controller = [c for c in calls if c["role"] == "controller"]
    # Each controller call saw exactly the frames saved for its step.
    for call, step in zip(controller, steps):
        assert call["image_pixel_sha256"] == step["frame_pixel_sha256"]
        assert "TASK: Pick up the red block" in call["request"]["prompt"]
        assert call["usage"]["total_tokens"] > 0 and call["cost_usd"] > 0
    events = [e["event"] for e in rows(out, "events.jsonl")]
    assert events[0] == "plan" and "stage_complete" in events
    # The adaptive step followed the model's WRIST answer.
    assert {s["step_size"] for s in steps if s["kind"] == "move"} == {0.02, 0.04}
    meta = json.loads((out / "metadata.json").read_text())
    stats = meta["result"]["policy_stats"]
    assert stats["model_calls"] == stats["usage"]["calls"] == len(calls)
    assert stats["usage"]["cost_usd"] == pytest.approx(sum(c["cost_usd"] for c in calls))


def test_gemini_wire_episode_succeeds(scenario, tmp_path):
    result, server, out = run(scenario, tmp_path, FakeGeminiServer, "gemini", "gemini-test")
    assert result.success, result
    assert all(":generateContent" in r["path"] for r in server.requests)


def test_cached_episode_replays_with_zero_network_calls(scenario, tmp_path):
    cache_dir = tmp_path / "cache"
    first, server, out = run(scenario, tmp_path, FakeOpenAIServer, "openai", "gpt-test",
                             cache=ResponseCache(cache_dir, mode="readwrite"), name="first")
    assert first.success and len(server.requests) > 0
    # Replay: the same profile, but the server is gone and the cache is read-only.
    task = get_task("block_to_plate")
    profile = dataclasses.replace(profile_for(server, "openai", "gpt-test"), max_retries=0)
    vlm = VlmPolicy(make_backend(profile, cache=ResponseCache(cache_dir, mode="replay")),
                    scenario.embodiment, VlmOptions(rotation=True))
    replay = run_episode(scenario, task, vlm, 1, tmp_path / "replay")
    assert replay.success and replay.steps == first.steps
    assert [r["token"] for r in rows(tmp_path / "replay", "steps.jsonl")] == \
        [r["token"] for r in rows(out, "steps.jsonl")]
    assert all(c["cached"] for c in rows(tmp_path / "replay", "calls.jsonl"))


def test_unusable_answers_get_one_repair_then_a_logged_no_motion(scenario, tmp_path):
    answers = iter(["Looking at both views, my final choice is MV_LEFT.", "MOVE_LEFT_PLEASE", '{"decision": "JUMP"}',
                    '{"decision": "DONE", "reasoning": "finished"}'])
    task = get_task("block_to_plate")
    with FakeOpenAIServer(lambda request: next(answers)) as server:
        backend = make_backend(profile_for(server, "openai", "gpt-test"))
        vlm = VlmPolicy(backend, scenario.embodiment, VlmOptions(plugins=frozenset()))
        result = run_episode(scenario, task, vlm, 0, tmp_path / "bad")
    steps = rows(tmp_path / "bad", "steps.jsonl")
    calls = rows(tmp_path / "bad", "calls.jsonl")
    # Prose naming a unit is recovered; junk gets one repair; junk twice -> STILL.
    assert [s["token"] for s in steps] == ["MV_LEFT", "STILL", "DONE"]
    assert [c["role"] for c in calls] == ["controller", "controller", "repair", "controller"]
    assert calls[1]["valid"] is False and calls[2]["outcome"] == "no_motion"
    assert result.policy_stats["fallback_no_motion"] == 1
    assert result.policy_stats["valid_answer_rate"] == pytest.approx(2 / 3)
