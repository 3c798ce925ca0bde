"""The code-as-policy agent (`--policy cap`) end to end: a loopback
OpenAI-format server answers programs, the sandbox runs them, their
primitives play as semantic units in Drake, and the episode folder records
each call. The server's programs are scripted: these tests check the harness,
the sandbox and the wire, not a model's judgement."""

import json

import pytest

from fake_providers import FakeOpenAIServer
from showharness_drake.agent.vlm_settings import VlmSettings
from showharness_drake.episode import run_episode
from showharness_drake.policy_registry import UnknownPolicyError, make_policy
from showharness_drake.tasks import get_task

GOOD = """\
b = locate("block")
p = locate("plate")
move_to(b[0], b[1], b[2] + 0.10)
move_to(b[0], b[1], b[2] + 0.005)
grasp()
move_by(0, 0, 0.10)
move_to(p[0], p[1], b[2] + 0.12)
move_to(p[0], p[1], p[2] + 0.04)
release()
move_by(0, 0, 0.08)
done()
"""


def rows(folder, name):
    return [json.loads(line) for line in (folder / name).read_text().splitlines()]


def run_cap(scenario, tmp_path, answers, settings=None, seed=1):
    """One block_to_plate episode of `cap` against a server answering `answers` in turn."""
    answers = iter(answers)
    with FakeOpenAIServer(lambda request: next(answers)) as server:
        settings = settings or VlmSettings()
        settings = type(settings)(**{**settings.__dict__, "backend": "vllm",
                                     "base_url": server.base_url, "model": "coder"})
        task = get_task("block_to_plate")
        policy = make_policy("cap", scenario, task, seed, settings)
        result = run_episode(scenario, task, policy, seed, tmp_path / "episode")
        return result, server, tmp_path / "episode"


@pytest.mark.slow
def test_a_good_program_plays_block_to_plate(scenario, tmp_path):
    result, server, out = run_cap(scenario, tmp_path, [f"Here:\n```python\n{GOOD}```"])
    assert result.success, result
    steps, calls = rows(out, "steps.jsonl"), rows(out, "calls.jsonl")
    assert len(calls) == 1 and calls[0]["program"] == GOOD.rstrip("\n")
    assert calls[0]["check"] == "ok" and calls[0]["role"] == "cap"
    played = [r["info"]["cap"]["call"]["name"] for r in steps]
    assert played[-1] == "done" and "grasp" in played and "release" in played
    assert steps[0]["info"]["cap"]["located"][0]["name"] == "block"
    assert {r["token"] for r in steps} <= {"MV_FWD", "MV_BACK", "MV_LEFT", "MV_RIGHT", "MV_UP",
                                           "MV_DOWN", "GRASP", "RELEASE", "DONE"}
    # No unit longer than the embodiment's per-step limit: the program commands what units can.
    assert max(r["step_size"] for r in steps if r["kind"] == "move") <= 0.06 + 1e-9
    assert "locate(name)" in FakeOpenAIServer.request_text(server.requests[0].json)
