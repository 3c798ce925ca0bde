"""The zero-shot harness end to end over real HTTP on 127.0.0.1.

The "model" behind the loopback servers is the privileged oracle: it answers
the planner with a fixed plan and the controller with the oracle's next unit,
in each provider's real wire format. So these tests check the harness and the
wire path (prompting, images, parsing, plugins, logging, caching), NOT any
model's judgement.
"""

import dataclasses
import json
import re

import numpy as np
import pytest

from fake_providers import FakeGeminiServer, FakeOpenAIServer
from showharness_drake.agent.backends.cache import ResponseCache
from showharness_drake.agent.backends.factory import make_backend
from showharness_drake.agent.backends.profiles import BackendProfile
from showharness_drake.agent.policies import OraclePolicy
from showharness_drake.agent.policy import Policy
from showharness_drake.agent.vlm_policy import VlmOptions, VlmPolicy
from showharness_drake.episode import run_episode
from showharness_drake.agent.plugins import DEFAULT_ENABLED
from showharness_drake.data.episodes import read_episode, read_metadata
from showharness_drake.tasks import get_task
from showharness_drake.tasks.capability import CUPS
from showharness_drake.tasks.trial import prepare_trial



def stage(id_, target, affordance, motion, description, completion):
    return {"id": id_, "target": target, "affordance": affordance, "motion": motion,
            "description": description, "completion": completion}


def pick_and_place(name, affordance, destination, prefix):
    return [stage(f"grasp_{prefix}", name, affordance, "GRASP", f"centre the open fingers on the {affordance} and close",
                  f"the {name} is between the fingers"),
            stage(f"lift_{prefix}", name, affordance, "LIFT", f"raise the {name}", f"the {name} is above the table"),
            stage(f"place_{prefix}", destination, "its centre", "PLACE", f"carry the {name} over {destination} and let go",
                  f"the {name} rests on {destination}"),
            stage(f"retreat_{prefix}", "gripper", "none", "RETREAT", "rise clear", f"the gripper is above the {name}")]


PLAN = {"subgoals": pick_and_place("red block", "block body", "the plate", "block")}


def stage_is_done(motion: str, observation, next_unit: str) -> bool:
    """The scripted model's judgement of DONE WHEN, from what last happened:
    a stage is complete once its key unit has run (RETREAT: once the oracle
    stops rising)."""
    last = observation.history[-1].action.unit.value if observation.history else None
    closed = observation.proprio.gripper_closed
    return {"GRASP": last == "GRASP" and closed,
            "LIFT": last == "MV_UP" and closed,
            "PLACE": last == "RELEASE",
            "RETREAT": last == "MV_UP" and not closed and next_unit != "MV_UP"}.get(motion, False)


class OracleBehindTheServer(Policy):
    """A privileged wrapper: the oracle (playing the model) sees ground truth,
    the VLM harness sees only what a real robot gives it.

    It answers whichever stage contract the prompt shows: DONE when the
    stage's DONE WHEN holds (then, asked again for the next stage, the
    oracle's unit), or the unit with "stage_complete" in the field option.
    `planner(prompt)` gives the plans; `resolver(observation)` answers an
    open question once no stage is current."""

    name = "vlm"
    privileged = True

    def __init__(self, vlm: VlmPolicy, oracle: OraclePolicy, planner=None, resolver=None):
        self.vlm, self.oracle, self.latest = vlm, oracle, None
        self.planner = planner or (lambda prompt: PLAN)
        self.resolver = resolver
        self._decision = None

    def reset(self, task, seed):
        self.vlm.reset(task, seed)
        self.oracle.reset(task, seed)

    def attach_logs(self, calls, events):
        self.vlm.attach_logs(calls, events)

    def stats(self):
        return self.vlm.stats()

    def decide(self, observation):
        self.latest, self._decision = observation, None
        return self.vlm.decide(dataclasses.replace(observation, privileged=None))

    def _oracle_unit(self) -> tuple[str, str]:
        """The oracle's unit for this step, asked once however often the harness asks."""
        if self._decision is None:
            self._decision = self.oracle.decide(self.latest)
        action = self._decision.actions[0]
        if action.is_move:
            unit = action.units[0].value
        elif action.is_rotation:
            unit = f"{action.unit.value}:{action.axis}"
        else:
            unit = action.token
        return unit, "YES" if self._decision.step == "fine" else "NO"

    def answer(self, prompt_text: str) -> str:
        if "ROLE: SubgoalPlanner" in prompt_text:
            return "Here is the plan:\n```json\n" + json.dumps(self.planner(prompt_text)) + "\n```"
        unit, wrist = self._oracle_unit()
        current = re.search(r"^STAGE: (\S+)", prompt_text, re.MULTILINE)
        complete = current is not None and stage_is_done(current.group(1), self.latest, unit)
        reply = {"decision": unit, "reasoning": f"WRIST: {wrist}. The oracle moves {unit}."}
        if '"stage_complete"' in prompt_text:
            reply["stage_complete"] = complete
        elif complete:
            reply = {"decision": "DONE", "reasoning": f"WRIST: {wrist}. DONE WHEN holds."}
        if current is None and "OPEN QUESTION" in prompt_text and self.resolver:
            reply["resolve"] = self.resolver(self.latest)
        return json.dumps(reply)


def profile_for(server, provider, model):
    return BackendProfile(provider=provider, base_url=server.base_url, model=model,
                          api_key_env=None, image_size=256, max_retries=1, effort="medium",
                          price_input_per_mtok=1.0, price_output_per_mtok=4.0)


def run(scenario, tmp_path, server_cls, provider, model, cache=None, name="episode",
        task_name="block_to_plate", seed=1, planner=None, resolver=None, **options):
    task = get_task(task_name)
    holder = {}
    with server_cls(lambda request: holder["bridge"].answer(server_cls.request_text(request))) as server:
        backend = make_backend(profile_for(server, provider, model), cache=cache)
        vlm = VlmPolicy(backend, scenario.embodiment, VlmOptions(rotation=True, **options))
        holder["bridge"] = OracleBehindTheServer(vlm, OraclePolicy.for_task(scenario.embodiment, task),
                                                 planner, resolver)
        result = run_episode(prepare_trial(scenario, task, seed=seed), holder["bridge"], tmp_path / name)
        return result, server, tmp_path / name


CUP_SIDES = ("left", "middle", "right")
BLOCK_SEEN = {"id": "block_seen", "question": "Is the red block visible now?", "options": ["yes", "no"]}


class SearchPlanner:
    """The scripted planner of hidden_block: it cannot know which cup hides
    the block, so it plans to set one cup aside and defers the rest to the
    question; told the block is seen, it plans the block onto the plate."""

    def __init__(self):
        self.prompts, self.cups = [], 0

    def __call__(self, prompt):
        self.prompts.append(prompt)
        if "has been answered from the current images: yes" in prompt:
            return {"subgoals": pick_and_place("red block", "block body", "the plate", "block")}
        side = CUP_SIDES[self.cups]
        self.cups += 1
        return {"subgoals": pick_and_place(f"{side} cup", "cup body", "the table in front of it",
                                           f"{side}_cup") + [BLOCK_SEEN]}


def block_seen(observation) -> str:
    """The scripted model's reading of the images: is any cup still over the block?"""
    poses = observation.privileged
    block = poses["small_block::small_block"].translation()[:2]
    covered = any(np.linalg.norm(poses[c.body].translation()[:2] - block) < 0.02 for c in CUPS)
    return "no, it is still hidden" if covered else "yes, it lies where the cup stood"


def rows(path, name):
    return [json.loads(line) for line in (path / name).read_text().splitlines()]


def test_openai_wire_episode_succeeds_and_logs_every_call(scenario, tmp_path):
    result, server, out = run(scenario, tmp_path, FakeOpenAIServer, "openai", "gpt-test")
    assert result.success, result
    assert result.policy_stats["valid_answer_rate"] == 1.0
    calls = rows(out, "calls.jsonl")
    steps = read_episode(out).steps
    events = rows(out, "events.jsonl")
    completed = [e for e in events if e["event"] == "stage_complete"]
    # The planner, one call per unit, and one more for each stage a DONE completed.
    assert len(server.requests) == len(calls) == 1 + result.steps + len(completed)
    assert [e["stage"] for e in completed] == ["grasp_block", "lift_block", "place_block"]
    assert calls[0]["role"] == "planner" and calls[0]["parsed"]["subgoals"][0]["id"] == "grasp_block"
    controller = [c for c in calls if c["role"] == "controller"]
    # Each controller call saw exactly the frames saved for its step.
    frames = {s["step"]: s["frame_pixel_sha256"] for s in steps}
    for call in controller:
        assert call["image_pixel_sha256"] == frames[call["step"]]
        assert "TASK: Pick up the red block" in call["request"]["prompt"]
        assert call["usage"]["total_tokens"] > 0 and call["cost_usd"] > 0
    # A stage's DONE stays inside the policy; the last stage's DONE leaves it
    # and ends the episode (the paper's protocol: success is judged then).
    tokens = [s["token"] for s in steps]
    assert tokens.count("DONE") == 1 and tokens[-1] == "DONE"
    assert events[0]["event"] == "plan"
    # The adaptive step followed the model's WRIST answer.
    assert {s["step_size"] for s in steps if s["kind"] == "move"} == {0.02, 0.04}
    meta = read_metadata(out)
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
    replay = run_episode(prepare_trial(scenario, task, seed=1), vlm, tmp_path / "replay")
    assert replay.success and replay.steps == first.steps
    assert [r["token"] for r in read_episode(tmp_path / "replay").steps] == \
        [r["token"] for r in read_episode(out).steps]
    assert all(c["cached"] for c in rows(tmp_path / "replay", "calls.jsonl"))


def test_unusable_answers_get_one_repair_then_a_logged_no_motion(scenario, tmp_path):
    answers = iter(["Looking at both views, my final choice is MV_LEFT.", "MOVE_LEFT_PLEASE", '{"decision": "JUMP"}',
                    '{"decision": "DONE", "reasoning": "finished"}'])
    task = get_task("block_to_plate")
    with FakeOpenAIServer(lambda request: next(answers)) as server:
        backend = make_backend(profile_for(server, "openai", "gpt-test"))
        vlm = VlmPolicy(backend, scenario.embodiment, VlmOptions(plugins=frozenset()))
        result = run_episode(prepare_trial(scenario, task), vlm, tmp_path / "bad")
    steps = read_episode(tmp_path / "bad").steps
    calls = rows(tmp_path / "bad", "calls.jsonl")
    # Prose naming a unit is recovered; junk gets one repair; junk twice -> STILL.
    assert [s["token"] for s in steps] == ["MV_LEFT", "STILL", "DONE"]
    assert [c["role"] for c in calls] == ["controller", "controller", "repair", "controller"]
    assert calls[1]["valid"] is False and calls[2]["outcome"] == "no_motion"
    assert result.policy_stats["fallback_no_motion"] == 1
    assert result.policy_stats["valid_answer_rate"] == pytest.approx(2 / 3)


def test_hidden_block_search_replans_after_each_lifted_cup(scenario, tmp_path):
    """Situated Planning closed loop: the block is under the middle cup (seed
    7). The plan lifts the left cup and asks; the answer "no" makes the
    planner plan the middle cup, the answer "yes" the block onto the plate."""
    planner = SearchPlanner()
    result, server, out = run(scenario, tmp_path, FakeOpenAIServer, "openai", "gpt-test",
                              task_name="hidden_block", seed=7, planner=planner, resolver=block_seen,
                              plugins=DEFAULT_ENABLED | {"situated_planning"})
    assert result.success, result
    events = rows(out, "events.jsonl")
    answered = [e["answer"] for e in events if e["event"] == "question_answered"]
    assert answered == ["no, it is still hidden", "yes, it lies where the cup stood"]
    replans = [e for e in events if e["event"] == "replan"]
    assert len(replans) == 2 and len(planner.prompts) == 3
    assert "PROGRESS" not in planner.prompts[0]
    assert "stages already complete: grasp_left_cup" in planner.prompts[1]
    assert "retreat_left_cup" in planner.prompts[2] and "retreat_middle_cup" in planner.prompts[2]
    final = [s["id"] for s in replans[-1]["plan"]["subgoals"]]
    assert final == ([f"{m}_left_cup" for m in ("grasp", "lift", "place", "retreat")]
                     + [f"{m}_middle_cup" for m in ("grasp", "lift", "place", "retreat")]
                     + [f"{m}_block" for m in ("grasp", "lift", "place", "retreat")])
    # Every replanning call went over the wire, with the current frames.
    calls = rows(out, "calls.jsonl")
    planner_calls = [c for c in calls if c["role"] == "planner"]
    assert [c["step"] for c in planner_calls[1:]] == [e["step"] for e in replans]
    assert all(set(c["image_pixel_sha256"]) == {"agentview", "wrist"} for c in planner_calls)
    assert "DONE" not in [s["token"] for s in read_episode(out).steps][:-1]


def test_both_stage_contracts_play_the_same_episode(scenario, tmp_path):
    """The paper's DONE-per-stage contract against the field option, one
    scripted server: the same units, one extra controller call per stage."""
    runs = {signal: run(scenario, tmp_path, FakeOpenAIServer, "openai", "gpt-test", name=signal,
                        stage_signal=signal) for signal in ("done", "field")}
    tokens = {k: [s["token"] for s in read_episode(out).steps] for k, (_, _, out) in runs.items()}
    assert all(result.success for result, _, _ in runs.values())
    assert tokens["done"] == tokens["field"]
    completed = {k: [e["stage"] for e in rows(out, "events.jsonl") if e["event"] == "stage_complete"]
                 for k, (_, _, out) in runs.items()}
    assert completed["done"] == completed["field"][:len(completed["done"])]
    calls = {k: result.policy_stats["model_calls"] for k, (result, _, _) in runs.items()}
    assert calls["done"] == calls["field"] + len(completed["done"])
