"""JSON nested past any real answer (docs/reliability.md, "What a model server
cannot do"): a body the decoder cannot finish, or one deeper than
json_limits.MAX_DEPTH, is the server's failure (MalformedAnswerError, an
infrastructure_error episode, an eval error row of kind infrastructure), never
a RecursionError; a deeply nested object in the model's answer text is an
unusable answer, repaired like any other. Real HTTP servers on 127.0.0.1
(tests/fake_providers.py)."""

import json
import time

import pytest

from fake_providers import FakeOpenAIServer
from showharness_drake.agent.answers import MalformedAnswer, parse_answer
from showharness_drake.agent.backends.base import (
    BadRequestError, MalformedAnswerError, ModelRequest, ServerError, extract_json_object)
from showharness_drake.agent.backends.cache import ResponseCache
from showharness_drake.agent.backends.json_limits import MAX_DEPTH
from showharness_drake.agent.backends.factory import make_backend
from showharness_drake.agent.backends.profiles import BackendProfile
from showharness_drake.agent.vlm_policy import VlmOptions, VlmPolicy
from showharness_drake.agent.vlm_settings import VlmSettings
from showharness_drake.data.episodes import read_metadata
from showharness_drake.episode import run_episode
from showharness_drake.eval import Cell, run_suite
from showharness_drake.tasks import get_task
from showharness_drake.tasks.trial import prepare_trial

DONE = json.dumps({"decision": "DONE", "reasoning": "The task looks finished."})
KEY, KEY_ENV = "sk-deep-3b9f1c7e5a2d", "SHOWHARNESS_TEST_DEEP_KEY"


def nested(depth: int, inner: str = "1") -> str:
    return "[" * depth + inner + "]" * depth


def deep_body(depth: int) -> str:
    """An OpenAI answer whose usable part is fine, with one field nested `depth` deep."""
    return json.dumps({"choices": [{"index": 0, "finish_reason": "stop", "message": {
        "role": "assistant", "content": DONE}}]})[:-1] + f', "extra": {nested(depth)}}}'


BODIES = {"100000_deep": nested(100_000), "past_the_limit": deep_body(MAX_DEPTH + 1),
          "just_under_the_recursion_limit": deep_body(900)}


def profile(base_url: str, **fields) -> BackendProfile:
    values = dict(provider="vllm", base_url=base_url, model="test-model", api_key_env=None,
                  image_size=64, effort=None, max_retries=0)
    values.update(fields)
    return BackendProfile(**values)


@pytest.mark.parametrize("with_key", [False, True], ids=["no_key", "redacted"])
@pytest.mark.parametrize("status,error", [(200, MalformedAnswerError), (503, ServerError),
                                          (400, BadRequestError)])
@pytest.mark.parametrize("body", sorted(BODIES))
def test_a_too_deep_body_is_a_server_failure(tmp_path, monkeypatch, body, status, error,
                                             with_key):
    monkeypatch.setenv(KEY_ENV, KEY)
    with FakeOpenAIServer(lambda r: DONE) as server:
        server.fail_next(status, body=BODIES[body])
        cache = ResponseCache(tmp_path / "cache")
        backend = make_backend(profile(server.base_url, api_key_env=KEY_ENV if with_key else None),
                               cache=cache)
        with pytest.raises(error) as e:
            backend.complete(ModelRequest(role="controller", prompt="Answer with one unit."))
    assert len(str(e.value)) < 2000 and len(getattr(e.value, "raw_text", "")) <= 5000
    if status == 200:
        assert f"nested deeper than {MAX_DEPTH} levels" in str(e.value)
    assert len(cache) == 0
    # The shallow version of the same body is an answer.
    with FakeOpenAIServer(lambda r: DONE) as server:
        server.fail_next(200, body=deep_body(MAX_DEPTH - 3))
        assert make_backend(profile(server.base_url)).complete(
            ModelRequest(role="controller", prompt="Answer.")).text == DONE


def test_an_episode_against_a_deep_json_server_ends_as_an_outage_with_small_logs(scenario,
                                                                                  tmp_path):
    with FakeOpenAIServer(lambda r: DONE) as server:
        for _ in range(3):
            server.fail_next(200, body=BODIES["100000_deep"])
        backend = make_backend(profile(server.base_url))
        policy = VlmPolicy(backend, scenario.embodiment, VlmOptions(plugins=frozenset()))
        out = tmp_path / "episode"
        result = run_episode(prepare_trial(scenario, get_task("block_to_plate")), policy, out)
    assert result.reason == "infrastructure_error" and not result.success
    assert "MalformedAnswerError" in result.detail and "nested deeper" in result.detail
    logs = [p for p in out.iterdir() if p.suffix in (".json", ".jsonl")]
    assert sum(p.stat().st_size for p in logs) < 100_000
    assert read_metadata(out)["status"] == "finished"


def test_a_deep_json_server_in_eval_is_an_infrastructure_error_row(tmp_path):
    profile_path = tmp_path / "local.yaml"
    out = tmp_path / "run"
    with FakeOpenAIServer(lambda r: DONE) as server:
        profile_path.write_text(f"provider: vllm\nbase_url: {server.base_url}\nmodel: m\n"
                                "api_key_env: null\neffort: null\nimage_size: 64\n"
                                "timeout_s: 10\nmax_retries: 1\n")
        server.fail_next(200, body=BODIES["100000_deep"])
        [row] = run_suite([Cell("block_to_plate")], [f"vlm:{profile_path}"], trials=1, seed=0,
                          workers=1, out=out, progress=False,
                          vlm_settings=VlmSettings(plugins="none"))
    assert row["reason"] == "error" and row["error_kind"] == "infrastructure"
    assert row["detail"].startswith("MalformedAnswerError") and len(row["detail"]) < 2000
    assert sum(p.stat().st_size for p in out.rglob("*.json*")) < 100_000


@pytest.mark.parametrize("depth", [MAX_DEPTH + 1, 900, 100_000])
def test_a_deeply_nested_decision_is_an_unusable_answer_not_a_crash(depth):
    # DONE counts only inside a JSON object, so no prose reading can save it.
    text = '{"decision": ' + nested(depth, '"DONE"') + ', "reasoning": "deep"}'
    start = time.perf_counter()
    assert extract_json_object(text) is None
    with pytest.raises(MalformedAnswer):
        parse_answer(text, ("MV_UP", "DONE"))
    # A deep object the decoder could finish is skipped; the answer after it counts.
    if depth < 1000:
        assert extract_json_object(text + " " + DONE) == json.loads(DONE)
    # 100 000 '{' that each open an object the decoder cannot finish: one try, not one per '{'.
    assert extract_json_object('{"a":' * 100_000) is None
    assert time.perf_counter() - start < 2.0


def test_an_episode_repairs_a_deeply_nested_decision(scenario, tmp_path):
    answers = iter([None, DONE])          # first a bomb, then the repaired answer

    def respond(request):
        answer = next(answers, DONE)
        return answer or '{"decision": ' + nested(100_000, '"DONE"') + "}"

    with FakeOpenAIServer(respond) as server:
        backend = make_backend(profile(server.base_url))
        policy = VlmPolicy(backend, scenario.embodiment, VlmOptions(plugins=frozenset()))
        result = run_episode(prepare_trial(scenario, get_task("block_to_plate")), policy,
                             tmp_path / "ep")
    assert result.reason == "done"          # the policy's own decision, scored as such
    calls = [json.loads(line) for line in (tmp_path / "ep" / "calls.jsonl").read_text().splitlines()]
    assert calls[0]["valid"] is False and calls[1]["valid"] is True
