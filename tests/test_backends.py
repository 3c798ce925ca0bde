"""Model backends against real local HTTP servers speaking the providers' formats."""

import base64
import dataclasses
import datetime
import email.utils
import hashlib
import json
import socket

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from fake_providers import FakeAnthropicServer, FakeGeminiServer, FakeOpenAIServer
from showharness_drake.agent.backends import (
    AuthenticationError,
    BackendProfile,
    BackendTimeoutError,
    BackendUnavailableError,
    BadRequestError,
    CacheMissError,
    MalformedAnswerError,
    MissingKeyError,
    ModelBackend,
    ModelRequest,
    RateLimitError,
    ResponseCache,
    ServerError,
    UsageMeter,
    available_profiles,
    complete_json,
    complete_text,
    complete_token,
    extract_json_object,
    load_profile,
    make_backend,
    parse_retry_after,
    parse_token,
    request_hash,
)
from showharness_drake.config_errors import ConfigError

KEY_ENV = "SHOWHARNESS_TEST_KEY"
SECRET = "sk-test-SECRET-4f1c9e0a7b"


@pytest.fixture
def key(monkeypatch):
    monkeypatch.setenv(KEY_ENV, SECRET)
    return SECRET


@pytest.fixture
def rgb():
    """A smooth 480x640 RGB frame (deterministic), larger than the 512 px default."""
    y, x = np.mgrid[0:480, 0:640]
    return np.stack([x * 255 // 639, y * 255 // 479, (x + y) % 256], axis=-1).astype(np.uint8)


class Sleeps(list):
    def __call__(self, seconds):
        self.append(seconds)


@pytest.fixture
def sleeps():
    return Sleeps()


# (server class, provider, model) for the three wire formats.
FORMATS = {
    "openai": (FakeOpenAIServer, "openai", "gpt-test"),
    "gemini": (FakeGeminiServer, "gemini", "gemini-2.5-flash"),
    "anthropic": (FakeAnthropicServer, "anthropic", "claude-test"),
}


_OPEN = []


@pytest.fixture(autouse=True)
def _close_backends():
    yield
    while _OPEN:
        _OPEN.pop().close()


def build(profile, **kw):
    backend = make_backend(profile, **kw)
    _OPEN.append(backend)
    return backend


def backend_for(server, provider, model="test-model", *, sleep=None, cache=None, **fields):
    fields.setdefault("api_key_env", KEY_ENV)
    profile = BackendProfile(provider=provider, base_url=server.base_url, model=model, **fields)
    return build(profile, cache=cache, sleep=sleep if sleep is not None else Sleeps(), seed=0)


def req(prompt="Which way?", images=(), **kw):
    return ModelRequest(role="controller", prompt=prompt, images=images, **kw)


def decode_jpeg(data: bytes) -> np.ndarray:
    assert data[:2] == b"\xff\xd8", "not a JPEG"
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    assert img is not None
    return img


# --------------------------------------------------------------------------
# Success in the three formats
# --------------------------------------------------------------------------

@pytest.mark.parametrize("fmt", sorted(FORMATS))
def test_success_text_usage_cost_images_and_key_placement(fmt, key, rgb, tmp_path):
    server_cls, provider, model = FORMATS[fmt]
    with server_cls(lambda r: "MV_FWD", api_key=key, thinking_text="let me think") as server:
        cache = ResponseCache(tmp_path / "cache")
        backend = backend_for(server, provider, model, cache=cache, effort="low",
                              price_input_per_mtok=2.0, price_output_per_mtok=8.0)
        assert isinstance(backend, ModelBackend)
        text, resp = complete_text(backend, req(images=(("agentview", rgb), ("wrist", rgb)),
                                                system="You steer a robot."))
        assert text == "MV_FWD"                       # thinking is not part of the answer
        assert resp.provider == provider and resp.model == model and not resp.cached
        assert resp.latency_s > 0
        assert resp.usage.prompt_tokens > 0 and resp.usage.completion_tokens > 0
        assert resp.usage.total_tokens == resp.usage.prompt_tokens + resp.usage.completion_tokens
        expected_cost = (resp.usage.prompt_tokens * 2.0 + resp.usage.completion_tokens * 8.0) / 1e6
        assert resp.cost_usd == pytest.approx(expected_cost)

        sent = server.last_request
        # The key goes in the provider's header ...
        if fmt == "openai":
            assert sent.headers["authorization"] == f"Bearer {key}"
            assert sent.path == "/v1/chat/completions"
        elif fmt == "gemini":
            assert sent.headers["x-goog-api-key"] == key
            assert sent.path == f"/v1beta/models/{model}:generateContent"
            assert "key=" not in sent.path
        else:
            assert sent.headers["x-api-key"] == key
            assert sent.headers["anthropic-version"] == "2023-06-01"
            assert sent.path == "/v1/messages"
        assert server_cls.request_text(sent.json) == "Which way?"

        # ... images arrive as JPEGs, longest side 512, in order ...
        jpegs = server_cls.request_images(sent.json)
        assert len(jpegs) == 2
        for data in jpegs:
            assert decode_jpeg(data).shape == (384, 512, 3)
        records = resp.request_record["images"]
        assert [r["view"] for r in records] == ["agentview", "wrist"]
        assert [r["sha256"] for r in records] == [hashlib.sha256(d).hexdigest() for d in jpegs]
        assert all((r["width"], r["height"]) == (512, 384) for r in records)

        # ... and the key is nowhere in the record, nor in the cache file.
        record_text = json.dumps(resp.request_record)
        assert key not in record_text and "authorization" not in record_text.lower()
        assert "x-api-key" not in record_text and "x-goog-api-key" not in record_text
        b64 = base64.b64encode(jpegs[0]).decode()
        assert b64 not in record_text                 # no image data in the record
        assert resp.request_record["prompt"] == "Which way?"
        assert resp.request_record["system"] == "You steer a robot."
        files = list((tmp_path / "cache").glob("*.json"))
        assert len(files) == 1 and files[0].stem == resp.request_hash
        stored = files[0].read_text()
        assert key not in stored and b64 not in stored
        assert json.loads(stored)["raw"] == resp.raw


def test_system_prompt_and_content_order_per_format(key, rgb):
    with FakeOpenAIServer(lambda r: "ok") as s:
        complete_text(backend_for(s, "openai"), req(images=(("a", rgb),), system="SYS"))
        msgs = s.last_request.json["messages"]
        assert msgs[0] == {"role": "system", "content": "SYS"}
        kinds = [p["type"] for p in msgs[1]["content"]]
        assert kinds == ["text", "image_url", "text"]
        assert msgs[1]["content"][1]["image_url"]["url"].startswith("data:image/jpeg;base64,")
    with FakeGeminiServer(lambda r: "ok") as s:
        complete_text(backend_for(s, "gemini", "gemini-2.5-flash"),
                      req(images=(("a", rgb),), system="SYS"))
        body = s.last_request.json
        assert body["systemInstruction"] == {"parts": [{"text": "SYS"}]}
        parts = body["contents"][0]["parts"]
        assert parts[1]["inline_data"]["mime_type"] == "image/jpeg"
        assert parts[-1] == {"text": "Which way?"}
    with FakeAnthropicServer(lambda r: "ok") as s:
        complete_text(backend_for(s, "anthropic", "claude-test"),
                      req(images=(("a", rgb),), system="SYS"))
        body = s.last_request.json
        assert body["system"] == "SYS"
        blocks = body["messages"][0]["content"]
        assert blocks[1]["type"] == "image"
        assert blocks[1]["source"]["type"] == "base64"
        assert blocks[1]["source"]["media_type"] == "image/jpeg"
        assert blocks[-1] == {"type": "text", "text": "Which way?"}


def test_image_size_none_keeps_size_and_quality_is_used(key, rgb):
    with FakeOpenAIServer(lambda r: "ok") as s:
        complete_text(backend_for(s, "vllm", image_size=None, jpeg_quality=50),
                      req(images=(("a", rgb),)))
        small = FakeOpenAIServer.request_images(s.last_request.json)[0]
        assert decode_jpeg(small).shape == (480, 640, 3)
        complete_text(backend_for(s, "vllm", image_size=None, jpeg_quality=98),
                      req(images=(("a", rgb),)))
        big = FakeOpenAIServer.request_images(s.last_request.json)[0]
        assert len(big) > len(small)


def test_dict_of_images_is_accepted(key, rgb):
    r = ModelRequest(role="planner", prompt="p", images={"agentview": rgb})
    assert r.images[0][0] == "agentview"
    with pytest.raises(ValueError, match="uint8"):
        ModelRequest(role="planner", prompt="p", images={"a": rgb.astype(np.float32)})


def test_think_preamble_is_stripped_for_open_model_servers():
    with FakeOpenAIServer(lambda r: "<think>maybe left</think>\nMV_LEFT") as s:
        b = backend_for(s, "vllm", api_key_env=None)
        token, _ = complete_token(b, req(), ["MV_LEFT", "MV_RIGHT"])
        assert token == "MV_LEFT"


# --------------------------------------------------------------------------
# Retries, timeouts and errors
# --------------------------------------------------------------------------

def test_429_then_success_honours_retry_after(key, sleeps):
    with FakeOpenAIServer(lambda r: "ok") as s:
        s.fail_next(429, headers={"Retry-After": "2"})
        text, resp = complete_text(backend_for(s, "openai", sleep=sleeps), req())
        assert text == "ok"
        assert s.request_count == 2
        assert len(sleeps) == 1 and sleeps[0] >= 2.0
        assert resp.request_record["attempts"] == 2


def test_retry_after_as_http_date(key, sleeps):
    when = datetime.datetime.now(datetime.timezone.utc) + datetime.timedelta(seconds=30)
    with FakeAnthropicServer(lambda r: "ok") as s:
        s.fail_next(503, headers={"Retry-After": email.utils.format_datetime(when, usegmt=True)})
        complete_text(backend_for(s, "anthropic", sleep=sleeps), req())
        assert s.request_count == 2
        assert 28.0 <= sleeps[0] <= 30.5


def test_parse_retry_after_forms():
    now = datetime.datetime(2025, 1, 1, tzinfo=datetime.timezone.utc)
    assert parse_retry_after({"retry-after": "3"}) == 3.0
    assert parse_retry_after({"retry-after": "Wed, 01 Jan 2025 00:00:10 GMT"}, now=now) == 10.0
    assert parse_retry_after({"retry-after": "Tue, 31 Dec 2024 00:00:00 GMT"}, now=now) == 0.0
    assert parse_retry_after({"retry-after": "soon"}) is None
    assert parse_retry_after({}) is None
    assert parse_retry_after({"retry-after-ms": "1500"}) == 1.5


@pytest.mark.parametrize("fmt", sorted(FORMATS))
def test_500_on_every_attempt_raises_server_error(fmt, key, sleeps):
    server_cls, provider, model = FORMATS[fmt]
    with server_cls(lambda r: "ok") as s:
        for _ in range(4):
            s.fail_next(500)
        with pytest.raises(ServerError, match="HTTP 500") as e:
            complete_text(backend_for(s, provider, model, sleep=sleeps, max_retries=3), req())
        assert s.request_count == 4 and e.value.attempts == 4
        assert len(sleeps) == 3
        for i, wait in enumerate(sleeps):           # full jitter: 0 <= wait <= 0.5 * 2**i
            assert 0.0 <= wait <= 0.5 * 2 ** i


def test_rate_limit_error_after_retries_run_out(key, sleeps):
    with FakeGeminiServer(lambda r: "ok") as s:
        for _ in range(3):
            s.fail_next(429)
        with pytest.raises(RateLimitError, match="max_retries"):
            complete_text(backend_for(s, "gemini", "gemini-2.5-flash", sleep=sleeps,
                                      max_retries=2), req())
        assert s.request_count == 3 and len(sleeps) == 2


def test_backoff_is_seedable():
    p = BackendProfile(provider="vllm", model="m")
    a = [make_backend(p, seed=7).backoff(i, None) for i in range(5)]
    b = [make_backend(p, seed=7).backoff(i, None) for i in range(5)]
    assert a == b
    assert make_backend(p, seed=7).backoff(10, None) <= 20.0   # capped
    assert make_backend(p, seed=7).backoff(0, 5.0) == 5.0        # Retry-After wins


def test_timeout_after_retries(key, sleeps):
    with FakeOpenAIServer(lambda r: "late") as s:
        s.delay_next(1.5)
        s.delay_next(1.5)
        with pytest.raises(BackendTimeoutError, match="timeout_s") as e:
            complete_text(backend_for(s, "openai", sleep=sleeps, timeout_s=0.2, max_retries=1),
                          req())
        assert s.request_count == 2 and e.value.attempts == 2 and len(sleeps) == 1


def test_timeout_then_success(key, sleeps):
    with FakeOpenAIServer(lambda r: "on time") as s:
        s.delay_next(1.5)
        text, _ = complete_text(backend_for(s, "openai", sleep=sleeps, timeout_s=0.3), req())
        assert text == "on time" and s.request_count == 2


@pytest.mark.parametrize("fmt", sorted(FORMATS))
def test_bad_key_raises_authentication_error_naming_the_variable(fmt, key, sleeps):
    server_cls, provider, model = FORMATS[fmt]
    with server_cls(lambda r: "ok", api_key="the-right-key") as s:
        with pytest.raises(AuthenticationError) as e:
            complete_text(backend_for(s, provider, model, sleep=sleeps), req())
        msg = str(e.value)
        assert KEY_ENV in msg and key not in msg
        assert e.value.env_var == KEY_ENV
        assert s.request_count == 1 and sleeps == []      # never retried


def test_scripted_401_and_403_are_not_retried(key, sleeps):
    with FakeOpenAIServer(lambda r: "ok") as s:
        s.fail_next(401)
        with pytest.raises(AuthenticationError, match=KEY_ENV):
            complete_text(backend_for(s, "openrouter", sleep=sleeps), req())
        s.fail_next(403)
        with pytest.raises(AuthenticationError):
            complete_text(backend_for(s, "openrouter", sleep=sleeps), req())
        assert s.request_count == 2 and sleeps == []


def test_authentication_error_without_key_variable_says_what_to_set(sleeps):
    with FakeOpenAIServer(lambda r: "ok", api_key="needed") as s:
        with pytest.raises(AuthenticationError, match="api_key_env"):
            complete_text(backend_for(s, "vllm", api_key_env=None, sleep=sleeps), req())


@pytest.mark.parametrize("fmt", sorted(FORMATS))
def test_400_raises_bad_request_with_provider_message(fmt, key, sleeps):
    server_cls, provider, model = FORMATS[fmt]
    with server_cls(lambda r: "ok") as s:
        s.fail_next(400, body=s.error_body(400, "Unsupported parameter: 'reasoning_effort'"))
        with pytest.raises(BadRequestError, match="Unsupported parameter") as e:
            complete_text(backend_for(s, provider, model, sleep=sleeps), req())
        assert e.value.provider_message == "Unsupported parameter: 'reasoning_effort'"
        assert e.value.status == 400
        assert s.request_count == 1 and sleeps == []


def test_404_is_not_retried_and_points_at_base_url_and_model(key, sleeps):
    with FakeOpenAIServer(lambda r: "ok") as s:
        profile = BackendProfile(provider="openai", base_url=s.root_url + "/wrong",
                                 model="m", api_key_env=KEY_ENV)
        with pytest.raises(BadRequestError, match="base_url") as e:
            complete_text(build(profile, sleep=sleeps), req())
        assert e.value.status == 404 and s.request_count == 1 and sleeps == []


@pytest.mark.parametrize("fmt", sorted(FORMATS))
def test_malformed_json_body(fmt, key, sleeps):
    server_cls, provider, model = FORMATS[fmt]
    with server_cls(lambda r: "ok") as s:
        s.malformed_next()
        with pytest.raises(MalformedAnswerError, match="not a JSON object") as e:
            complete_text(backend_for(s, provider, model, sleep=sleeps), req())
        assert "Bad Gateway" in e.value.raw_text
        assert s.request_count == 1


def test_json_that_is_not_a_completion(key):
    with FakeOpenAIServer(lambda r: "ok") as s:
        s.fail_next(200, body={"unexpected": True})
        with pytest.raises(MalformedAnswerError, match="base_url"):
            complete_text(backend_for(s, "openai"), req())


@pytest.mark.parametrize("fmt", sorted(FORMATS))
def test_empty_answer(fmt, key):
    server_cls, provider, model = FORMATS[fmt]
    with server_cls(lambda r: "   ") as s:
        with pytest.raises(MalformedAnswerError, match="empty answer") as e:
            complete_text(backend_for(s, provider, model), req())
        assert e.value.response is not None and e.value.response.usage.prompt_tokens > 0


def test_cut_off_answer_says_to_raise_max_tokens(key):
    with FakeOpenAIServer(lambda r: "") as s:
        s.fail_next(200, body={"choices": [{"index": 0, "message": {"role": "assistant",
                                                                     "content": ""},
                                            "finish_reason": "length"}],
                               "usage": {"prompt_tokens": 5, "completion_tokens": 64}})
        with pytest.raises(MalformedAnswerError, match="max_tokens"):
            complete_text(backend_for(s, "openai"), req())


def test_connection_refused_raises_unavailable_after_retries(key, sleeps):
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    profile = BackendProfile(provider="ollama", base_url=f"http://127.0.0.1:{port}/v1",
                             model="m", max_retries=2)
    with pytest.raises(BackendUnavailableError, match="running") as e:
        complete_text(build(profile, sleep=sleeps), req())
    assert e.value.attempts == 3 and len(sleeps) == 2


def test_missing_key_is_raised_before_any_request(monkeypatch):
    monkeypatch.delenv(KEY_ENV, raising=False)
    with FakeOpenAIServer(lambda r: "ok") as s:
        with pytest.raises(MissingKeyError, match=KEY_ENV) as e:
            backend_for(s, "openai")
        assert e.value.env_var == KEY_ENV
        assert s.request_count == 0


# --------------------------------------------------------------------------
# Answer helpers
# --------------------------------------------------------------------------

def test_complete_token_rejects_unknown_token(key):
    with FakeOpenAIServer(lambda r: "I would move forward") as s:
        with pytest.raises(MalformedAnswerError, match="not exactly one of") as e:
            complete_token(backend_for(s, "openai"), req(), ["MV_FWD", "MV_BACK"])
        assert e.value.raw_text == "I would move forward"


def test_complete_token_forgives_quotes_case_and_punctuation(key):
    with FakeOpenAIServer(lambda r: ' "mv_fwd+mv_left". ') as s:
        token, _ = complete_token(backend_for(s, "openai"), req(),
                                  ["MV_FWD", "MV_FWD+MV_LEFT", "ROTATE_CW:x"])
        assert token == "MV_FWD+MV_LEFT"


def test_complete_json_tolerates_prose_and_fences(key):
    answer = 'Sure! Here is the plan:\n```json\n{"subgoals": ["reach", "grasp"], "n": 2}\n```\nDone.'
    with FakeGeminiServer(lambda r: answer) as s:
        value, resp = complete_json(backend_for(s, "gemini", "gemini-2.5-flash"), req())
        assert value == {"subgoals": ["reach", "grasp"], "n": 2}
        gc = s.last_request.json["generationConfig"]
        assert gc["responseMimeType"] == "application/json"


def test_complete_json_without_object(key):
    with FakeAnthropicServer(lambda r: "I cannot see a block.") as s:
        with pytest.raises(MalformedAnswerError, match="JSON object") as e:
            complete_json(backend_for(s, "anthropic"), req())
        assert e.value.raw_text == "I cannot see a block."


# --------------------------------------------------------------------------
# Effort and guided decoding on the wire
# --------------------------------------------------------------------------

THINKING_KEYS = ("reasoning_effort", "reasoning", "chat_template_kwargs")


@pytest.mark.parametrize("provider,effort,expect", [
    ("openai", "high", {"reasoning_effort": "high", "max_completion_tokens": 1024 + 16000}),
    ("gemini_openai", "low", {"reasoning_effort": "low", "max_tokens": 1024 + 1024}),
    ("ollama", "medium", {"reasoning_effort": "medium"}),
    ("openrouter", "medium", {"reasoning": {"effort": "medium"}}),
    ("vllm", "low", {"chat_template_kwargs": {"enable_thinking": True}}),
    ("vllm", "none", {"chat_template_kwargs": {"enable_thinking": False}, "max_tokens": 1024}),
    ("sglang", "high", {"chat_template_kwargs": {"enable_thinking": True}}),
])
def test_effort_mapping_openai_compatible(provider, effort, expect, key):
    with FakeOpenAIServer(lambda r: "ok") as s:
        complete_text(backend_for(s, provider, effort=None), req(effort=effort))
        body = s.last_request.json
        for k, v in expect.items():
            assert body[k] == v, k
        others = set(THINKING_KEYS) - set(expect)
        assert not others & set(body)


@pytest.mark.parametrize("provider", ["openai", "vllm", "openrouter", "sglang"])
def test_effort_none_sends_no_thinking_field(provider, key):
    with FakeOpenAIServer(lambda r: "ok") as s:
        complete_text(backend_for(s, provider, effort=None), req(temperature=0.2))
        body = s.last_request.json
        assert not set(THINKING_KEYS) & set(body)
        assert body["temperature"] == 0.2


def test_profile_effort_applies_unless_request_overrides(key):
    with FakeOpenAIServer(lambda r: "ok") as s:
        b = backend_for(s, "openai", effort="medium")
        complete_text(b, req())
        assert s.last_request.json["reasoning_effort"] == "medium"
        complete_text(b, req(effort="low"))
        assert s.last_request.json["reasoning_effort"] == "low"


@pytest.mark.parametrize("model,effort,thinking,max_out", [
    ("gemini-2.5-flash", "low", {"thinkingBudget": 1024}, 1024 + 1024),
    ("gemini-2.5-flash", "high", {"thinkingBudget": 24576}, 1024 + 24576),
    ("gemini-2.5-flash", "none", {"thinkingBudget": 0}, 1024),
    ("gemini-2.5-pro", "none", {"thinkingBudget": 128}, 1024 + 128),
    ("gemini-3-flash-preview", "medium", {"thinkingLevel": "medium"}, 1024 + 4096),
    ("gemini-3-pro-preview", "high", {"thinkingLevel": "high"}, 1024 + 16000),
    ("gemini-3-flash-preview", "none", {"thinkingLevel": "minimal"}, 1024),
    ("gemini-2.0-flash", "high", None, 1024),
    ("gemini-2.5-flash", None, None, 1024),
])
def test_effort_mapping_gemini(model, effort, thinking, max_out, key):
    with FakeGeminiServer(lambda r: "ok", thinking_text="pondering") as s:
        text, resp = complete_text(backend_for(s, "gemini", model, effort=None), req(effort=effort))
        gc = s.last_request.json["generationConfig"]
        assert gc.get("thinkingConfig") == thinking
        assert gc["maxOutputTokens"] == max_out
        assert text == "ok"
        um = resp.raw["usageMetadata"]
        assert resp.usage.completion_tokens == (um["candidatesTokenCount"]
                                                + um.get("thoughtsTokenCount", 0))


@pytest.mark.parametrize("effort,budget", [("low", 1024), ("medium", 4096), ("high", 16000)])
def test_effort_mapping_anthropic(effort, budget, key):
    with FakeAnthropicServer(lambda r: "ok", thinking_text="pondering") as s:
        text, _ = complete_text(backend_for(s, "anthropic", effort=None),
                                req(effort=effort, temperature=0.3, max_tokens=512))
        body = s.last_request.json
        assert body["thinking"] == {"type": "enabled", "budget_tokens": budget}
        assert body["max_tokens"] == 1024 + budget > budget     # profile floor 1024
        assert "temperature" not in body                       # not allowed while thinking
        assert text == "ok"


def test_anthropic_without_thinking_keeps_temperature(key):
    with FakeAnthropicServer(lambda r: "ok") as s:
        complete_text(backend_for(s, "anthropic", effort="none"),
                      req(temperature=0.3, max_tokens=2048))
        body = s.last_request.json
        assert "thinking" not in body
        assert body["temperature"] == 0.3 and body["max_tokens"] == 2048


def test_vllm_guided_choice_and_json_schema():
    alphabet = ["MV_FWD", "MV_BACK", "GRASP"]
    with FakeOpenAIServer(lambda r: "GRASP") as s:
        b = backend_for(s, "vllm", api_key_env=None, effort=None)
        token, _ = complete_token(b, req(), alphabet)
        assert token == "GRASP"
        body = s.last_request.json
        assert body["structured_outputs"] == {"choice": alphabet}
        assert "authorization" not in s.last_request.headers      # no key configured
        schema = {"type": "object", "properties": {"a": {"type": "integer"}}, "required": ["a"],
                  "additionalProperties": False}
        s.responder = lambda r: '{"a": 3}'
        value, _ = complete_json(b, req(json_schema=schema))
        assert value == {"a": 3}
        rf = s.last_request.json["response_format"]
        assert rf["type"] == "json_schema" and rf["json_schema"]["schema"] == schema


def test_guided_decoding_other_providers(key):
    alphabet = ["MV_UP", "ROTATE_CW:x"]
    with FakeOpenAIServer(lambda r: "MV_UP") as s:
        complete_token(backend_for(s, "sglang", api_key_env=None), req(), alphabet)
        assert s.last_request.json["regex"] == r"(MV_UP|ROTATE_CW:x)"
        complete_token(backend_for(s, "openai"), req(), alphabet)
        assert "structured_outputs" not in s.last_request.json
        s.responder = lambda r: '{"ok": true}'
        complete_json(backend_for(s, "openai"), req())
        assert s.last_request.json["response_format"] == {"type": "json_object"}
    with FakeGeminiServer(lambda r: "MV_UP") as s:
        complete_token(backend_for(s, "gemini", "gemini-2.5-flash"), req(), alphabet)
        gc = s.last_request.json["generationConfig"]
        assert gc["responseMimeType"] == "text/x.enum"
        assert gc["responseSchema"] == {"type": "STRING", "enum": alphabet}


# --------------------------------------------------------------------------
# Cache
# --------------------------------------------------------------------------

def test_cache_hit_makes_no_call_and_replays_bit_for_bit(key, rgb, tmp_path):
    with FakeOpenAIServer(lambda r: "MV_DOWN") as s:
        cache = ResponseCache(tmp_path, "readwrite")
        b = backend_for(s, "openai", cache=cache)
        first = b.complete(req(images=(("agentview", rgb),)))
        assert s.request_count == 1 and not first.cached
        second = b.complete(req(images=(("agentview", rgb),)))
        assert s.request_count == 1 and second.cached
        assert second.text == first.text and second.raw == first.raw
        assert second.usage == first.usage and second.request_hash == first.request_hash
        # A different image is a different request.
        b.complete(req(images=(("agentview", 255 - rgb),)))
        assert s.request_count == 2 and len(cache) == 2


def test_replay_mode_hit_needs_no_key_and_miss_makes_no_call(key, monkeypatch, tmp_path):
    with FakeAnthropicServer(lambda r: "GRASP") as s:
        b = backend_for(s, "anthropic", cache=ResponseCache(tmp_path, "readwrite"))
        recorded = b.complete(req())
        monkeypatch.delenv(KEY_ENV)
        replay = backend_for(s, "anthropic", cache=ResponseCache(tmp_path, "replay"))
        again = replay.complete(req())
        assert again.cached and again.text == recorded.text == "GRASP"
        assert s.request_count == 1
        with pytest.raises(CacheMissError, match=f"with --cache {tmp_path} in place of --replay") as e:
            replay.complete(req(prompt="something never recorded"))
        assert e.value.request_hash
        assert s.request_count == 1


def test_cache_key_ignores_the_key_value(monkeypatch, tmp_path):
    with FakeOpenAIServer(lambda r: "ok") as s:
        monkeypatch.setenv(KEY_ENV, "sk-first-key-000000")
        h1 = backend_for(s, "openai", cache=ResponseCache(tmp_path)).complete(req()).request_hash
        monkeypatch.setenv(KEY_ENV, "sk-second-key-11111")
        r2 = backend_for(s, "openai", cache=ResponseCache(tmp_path)).complete(req())
        assert r2.cached and r2.request_hash == h1 and s.request_count == 1


def test_cache_key_is_what_determines_the_answer_not_the_endpoint():
    body = {"model": "m", "messages": []}
    key = request_hash("openai", "m", body)
    assert key != request_hash("openai", "m2", body)
    assert key != request_hash("openrouter", "m", body)
    assert key != request_hash("openai", "m", {**body, "reasoning_effort": "medium"})


def test_a_recording_replays_from_another_endpoint(key, tmp_path):
    with FakeOpenAIServer(lambda r: "MV_UP") as first:
        recorded = backend_for(first, "openai", cache=ResponseCache(tmp_path)).complete(req())
    with FakeOpenAIServer(lambda r: "never asked") as second:
        again = backend_for(second, "openai", cache=ResponseCache(tmp_path, "replay")).complete(req())
        assert second.request_count == 0
    assert again.cached and again.text == recorded.text == "MV_UP"


def test_cache_write_is_atomic_and_corrupt_entries_are_misses(key, tmp_path):
    with FakeOpenAIServer(lambda r: "ok") as s:
        cache = ResponseCache(tmp_path)
        b = backend_for(s, "openai", cache=cache)
        h = b.complete(req()).request_hash
        assert not list(tmp_path.glob("*.tmp"))
        (tmp_path / f"{h}.json").write_text("{ truncated")
        assert not b.complete(req()).cached and s.request_count == 2
        assert json.loads((tmp_path / f"{h}.json").read_text())["key"] == h


# --------------------------------------------------------------------------
# Profiles and the meter
# --------------------------------------------------------------------------

def test_shipped_profiles_load_and_build(monkeypatch):
    names = available_profiles()
    assert {"openai", "vllm", "sglang", "ollama", "openrouter", "gemini", "gemini_openai",
            "anthropic"} <= set(names)
    for name in names:
        profile = load_profile(name)
        if profile.api_key_env:
            monkeypatch.setenv(profile.api_key_env, "sk-placeholder-value")
        backend = build(profile)
        assert backend.provider == profile.provider and backend.model == profile.model
        assert "sk-placeholder" not in repr(backend)
    assert load_profile("vllm").api_key_env is None
    assert load_profile("gemini").api_key_env == "GEMINI_API_KEY"
    assert load_profile("anthropic").api_key_env == "ANTHROPIC_API_KEY"
    overridden = dataclasses.replace(load_profile("ollama"), model="llava:7b", effort="low")
    assert build(overridden).model == "llava:7b"


@pytest.mark.parametrize("yaml_text,field", [
    ("provider: cohere\nmodel: m\n", "backend.provider"),
    ("provider: openai\nmodel: m\neffort: extreme\n", "backend.effort"),
    ("provider: openai\nmodel: m\nmax_retries: many\n", "backend.max_retries"),
    ("provider: openai\nmodel: ''\n", "backend.model"),
    ("provider: openai\nmodel: m\nbase_url: localhost:8000\n", "backend.base_url"),
    ("provider: openai\nmodel: m\nwhatever: 1\n", "backend"),
])
def test_bad_profiles_name_the_field(yaml_text, field, tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text(yaml_text)
    with pytest.raises(ConfigError) as e:
        load_profile(path)
    assert e.value.field == field


def test_key_pasted_into_api_key_env_is_refused_without_echo(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("provider: openai\nmodel: m\napi_key_env: sk-live-abcdef123456\n")
    with pytest.raises(ConfigError) as e:
        load_profile(path)
    assert e.value.field == "backend.api_key_env" and "abcdef" not in str(e.value)


def test_unknown_profile_name_lists_the_available_ones():
    with pytest.raises(ConfigError, match="vllm"):
        load_profile("no_such_provider")


def test_usage_meter(key, tmp_path):
    with FakeOpenAIServer(lambda r: "ok") as s:
        b = backend_for(s, "openai", cache=ResponseCache(tmp_path),
                        price_input_per_mtok=1.0, price_output_per_mtok=1.0)
        meter = UsageMeter()
        r1 = b.complete(req())
        r2 = b.complete(req())            # cached
        r3 = b.complete(ModelRequest(role="planner", prompt="plan"))
        for r in (r1, r2, r3):
            meter.record(r)
        summary = meter.summary()
        assert summary["calls"] == 3 and summary["cached_calls"] == 1
        assert summary["total_tokens"] == sum(r.usage.total_tokens for r in (r1, r2, r3))
        assert summary["cost_usd"] == pytest.approx(r1.cost_usd + r3.cost_usd)
        assert summary["latency_s"] == pytest.approx(r1.latency_s + r3.latency_s)
        assert summary["by_role"]["controller"]["calls"] == 2
        assert summary["by_role"]["planner"]["calls"] == 1
        json.dumps(summary)


def test_no_prices_means_unknown_cost(key):
    with FakeOpenAIServer(lambda r: "ok") as s:
        assert backend_for(s, "openai").complete(req()).cost_usd is None


# --------------------------------------------------------------------------
# Properties of the answer parsers
# --------------------------------------------------------------------------

json_leaf = (st.none() | st.booleans() | st.integers(-10**12, 10**12)
             | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=20))
json_value = st.recursive(json_leaf, lambda inner: st.lists(inner, max_size=4)
                          | st.dictionaries(st.text(max_size=8), inner, max_size=4),
                          max_leaves=15)
json_object = st.dictionaries(st.text(max_size=8), json_value, max_size=5)
prose = st.text(alphabet=st.characters(blacklist_characters="{`",
                                       blacklist_categories=("Cs",)), max_size=60)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(obj=json_object, before=prose, after=prose, fence=st.sampled_from(
    ["", "```json\n", "```\n", "``` JSON\n"]), indent=st.sampled_from([None, 0, 2]),
    ascii_only=st.booleans())
def test_json_object_is_recovered_from_prose_and_fences(obj, before, after, fence, indent,
                                                       ascii_only):
    body = json.dumps(obj, indent=indent, ensure_ascii=ascii_only)
    closing = "\n```" if fence else ""
    text = f"{before}{fence}{body}{closing}{after}"
    assert extract_json_object(text) == obj


@given(prose)
def test_prose_without_braces_has_no_json_object(text):
    assert extract_json_object(text) is None


token_member = st.from_regex(r"[A-Za-z0-9](?:[A-Za-z0-9_+:]{0,10}[A-Za-z0-9])?", fullmatch=True)
alphabets = st.lists(token_member, min_size=1, max_size=8,
                     unique_by=lambda s: s.casefold())
decoration = st.text(alphabet=" \t\n\"'`.,;:!?()[]*<>“”‘’-", max_size=6)


@settings(max_examples=200, deadline=None)
@given(alphabet=alphabets, data=st.data(), before=decoration, after=decoration,
       case=st.sampled_from([str, str.upper, str.lower, str.swapcase]))
def test_alphabet_member_parses_through_decoration_and_case(alphabet, data, before, after, case):
    member = data.draw(st.sampled_from(alphabet))
    assert parse_token(before + case(member) + after, alphabet) == member


@settings(max_examples=200, deadline=None)
@given(alphabet=st.lists(token_member | st.text(min_size=1, max_size=6), min_size=1,
                         max_size=6), text=st.text(max_size=40))
def test_text_without_any_member_never_parses(alphabet, text):
    assume(not any(m.casefold() in text.casefold() for m in alphabet))
    assert parse_token(text, alphabet) is None


def test_token_parser_examples():
    alphabet = ["MV_FWD", "MV_FWD+MV_LEFT", "ROTATE_CW:x", "DONE"]
    assert parse_token("**DONE**", alphabet) == "DONE"
    assert parse_token("`rotate_cw:x`.", alphabet) == "ROTATE_CW:x"
    assert parse_token("MV_FWD+MV_LEFT", alphabet) == "MV_FWD+MV_LEFT"
    assert parse_token("MV_FWD+", alphabet) == "MV_FWD"
    assert parse_token("I choose DONE", alphabet) is None
    assert parse_token("", alphabet) is None


def test_small_frames_are_not_enlarged(key):
    small = np.full((64, 80, 3), 77, np.uint8)
    with FakeOpenAIServer(lambda r: "ok") as s:
        complete_text(backend_for(s, "vllm", image_size=512), req(images=(("a", small),)))
        assert decode_jpeg(FakeOpenAIServer.request_images(s.last_request.json)[0]).shape == (64, 80, 3)
