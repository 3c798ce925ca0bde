"""Structured decoding of the output contract (the paper's default route), per
wire format, against loopback servers that check the schema by each
provider's rules (fake_structured.py); and the paper's default backend."""

import json
import re

import numpy as np
import pytest

from fake_providers import FakeAnthropicServer, FakeGeminiServer, FakeOpenAIServer
from showharness_drake.agent.backends import (
    BadRequestError, BackendProfile, StructuredDecodingRefusedError, load_profile, make_backend)
from showharness_drake.agent.joint_vlm_policy import JOINT_PLUGINS, JointVlmPolicy
from showharness_drake.agent.vlm_policy import BASE_ALPHABET, VlmOptions, VlmPolicy
from showharness_drake.agent.vlm_settings import VlmSettings
from showharness_drake.embodiment import EmbodimentSpec
from test_plugins import observation

ANSWER = '{"decision": "MV_LEFT", "reasoning": "WRIST: NO. the block is to the left"}'
OPENAI_LIKE = ("openai", "vllm", "sglang", "ollama", "openrouter", "gemini_openai")
SERVERS = {**{p: FakeOpenAIServer for p in OPENAI_LIKE},
           "gemini": FakeGeminiServer, "anthropic": FakeAnthropicServer}


def policy_for(server, provider, spec=None, calls=None, **fields):
    fields.setdefault("effort", None)
    model = "gemini-3.1-pro-preview" if provider == "gemini" else "m"
    profile = BackendProfile(provider=provider, base_url=server.base_url, model=model,
                             api_key_env=None, image_size=None, max_retries=0, **fields)
    log = calls if calls is not None else []
    return VlmPolicy(make_backend(profile), spec or EmbodimentSpec(), VlmOptions(plugins=frozenset()),
                     call_log=log.append)


def sent_schema(provider: str, body: dict) -> dict:
    """The contract's schema as the request carried it, back in JSON-schema terms."""
    if provider == "gemini":
        gc = body["generationConfig"]
        assert gc["responseMimeType"] == "application/json"
        return gc["responseSchema"]
    if provider == "anthropic":
        [tool] = body["tools"]
        return tool["input_schema"]
    rf = body["response_format"]
    assert rf["type"] == "json_schema" and rf["json_schema"]["strict"] is True
    return rf["json_schema"]["schema"]


def shown_units(prompt: str) -> list[str]:
    """The units the prompt's contract lists (the line after 'Choose exactly one action')."""
    lines = prompt.splitlines()
    return lines[lines.index("Choose exactly one action:") + 1].split(", ")


@pytest.mark.parametrize("provider", sorted(SERVERS))
def test_the_controller_call_carries_the_contract_schema_in_each_wire_format(provider):
    calls = []
    with SERVERS[provider](lambda r: ANSWER, require_schema=True) as server:
        decision = policy_for(server, provider, calls=calls).decide(observation())
        body = server.last_request.json
    assert [a.token for a in decision.actions] == ["MV_LEFT"]
    schema = sent_schema(provider, body)
    decision_field = schema["properties"]["decision"]
    assert decision_field["enum"] == list(BASE_ALPHABET)
    if provider == "gemini":     # the OpenAPI subset, in the contract's order
        assert decision_field["type"] == "STRING" and "additionalProperties" not in schema
        assert schema["propertyOrdering"] == ["decision", "reasoning"]
    else:
        assert schema["required"] == ["decision", "reasoning"]
        assert schema["additionalProperties"] is False
    if provider == "anthropic":  # forced tool without thinking; the answer came as tool_use
        assert body["tool_choice"] == {"type": "tool", "name": "controller"}
    # calls.jsonl's record shows the body as sent, schema included.
    [record] = calls
    assert sent_schema(provider, record["request"]["body"]) == schema
    assert record["request"]["json_schema"]["properties"]["decision"]["enum"] == list(BASE_ALPHABET)


@pytest.mark.parametrize("spec,options,extra", [
    (EmbodimentSpec(rotation_axes=["z"]), {"rotation": True}, ()),
    (EmbodimentSpec(rotation_axes=["x", "y", "z"]), {"rotation": True}, ()),
    (EmbodimentSpec(composite_moves=True), {}, ()),
    (EmbodimentSpec(), {"representation": "symbols_conventions"}, ()),
    (EmbodimentSpec(), {"representation": "symbols_only"}, ("learned",)),
    (EmbodimentSpec(), {"plugins": frozenset({"subtask_planning"}), "stage_signal": "field"},
     ("stage_complete",)),
    (EmbodimentSpec(), {"plugins": frozenset({"action_chunking"})}, ()),
])
def test_the_enum_is_the_units_the_prompt_offers_this_step(spec, options, extra):
    """Whatever the embodiment and the arm, the schema's enum is the contract
    line's units as the prompt spells them, and its fields the contract's."""
    answers = []

    def answer(request):
        text = FakeOpenAIServer.request_text(request)
        answers.append(text)
        if "ROLE: SubgoalPlanner" in text:
            return json.dumps({"subgoals": [{"id": "all", "target": "block", "affordance": "body",
                                             "motion": "GRASP", "description": "d",
                                             "completion": "c"}]})
        first = shown_units(text)[0]
        return json.dumps({"decision": first, "reasoning": "r", "stage_complete": False,
                           "learned": {}})

    options = {"plugins": frozenset(), **options}
    with FakeOpenAIServer(answer) as server:     # (the planner's call carries no schema)
        profile = BackendProfile(provider="openai", base_url=server.base_url, model="m",
                                 api_key_env=None, image_size=None, max_retries=0, effort=None)
        policy = VlmPolicy(make_backend(profile), spec, VlmOptions(**options))
        obs = observation()
        policy.decide(obs)
        body = server.last_request.json
    schema = body["response_format"]["json_schema"]["schema"]
    enum = schema["properties"]["decision"]["enum"]
    assert enum == shown_units(answers[-1]) and "STILL" not in enum
    assert schema["required"] == ["decision", "reasoning", *extra]
    if options.get("rotation"):
        assert {u for u in enum if u.startswith("ROTATE")} == {
            f"{u}:{a}" for a in spec.rotation_axes for u in ("ROTATE_CW", "ROTATE_CCW")}
    if "learned" in extra:       # keyed by the symbols the prompt probes, each a note or null
        learned = schema["properties"]["learned"]
        assert learned["required"] == [f"A{i}" for i in range(1, 7)]
        assert all(v == {"type": ["string", "null"]} for v in learned["properties"].values())


def test_a_contract_with_nested_and_list_fields_has_their_schema_and_gemini_form():
    from showharness_drake.agent.answer_schema import contract_schema
    from showharness_drake.agent.backends.structured import openapi_schema
    schema = contract_schema('Return JSON only: {"left":{"decision":"ONE_ACTION","plan":'
                             '["ONE_ACTION"]},"reasoning":"r"}', ("MV_UP", "STILL"))
    left = schema["properties"]["left"]
    assert left["required"] == ["decision", "plan"] and left["additionalProperties"] is False
    assert left["properties"]["plan"] == {"type": "array",
                                          "items": {"type": "string", "enum": ["MV_UP", "STILL"]}}
    gemini = openapi_schema(schema)
    assert gemini["properties"]["left"]["properties"]["plan"]["items"] == {
        "type": "STRING", "enum": ["MV_UP", "STILL"]}
    with pytest.raises(ValueError, match="no JSON example"):
        contract_schema("Choose one action.", ("MV_UP",))


def test_a_schema_answer_with_null_notes_records_only_what_was_learned():
    from showharness_drake.agent.answers import parse_answer
    parsed = parse_answer('{"decision": "A1", "reasoning": "r", "learned": {"A1": "moves left", '
                          '"A2": null}}', ("A1", "A2"))
    assert parsed.learned == {"A1": "moves left"}


def _dual_observations():
    from pydrake.math import RigidTransform
    from showharness_drake.agent.policy import Observation, Proprioception
    proprio = Proprioception(RigidTransform([0.4, 0.2, 0.18]), RigidTransform([0.4, 0.2, 0.18]),
                             0.07, False, np.zeros(6), np.zeros(6))
    images = {n: np.full((8, 8, 3), 40 * i, np.uint8)
              for i, n in enumerate(("agentview", "left_wrist", "right_wrist"))}
    return {arm: Observation(0, 0.0, "tidy up", images, proprio, (), arm=arm)
            for arm in ("left", "right")}


def test_the_joint_form_decodes_one_unit_per_arm_with_still():
    spec = EmbodimentSpec()
    answer = json.dumps({"left": "MV_FWD", "right": "STILL", "reasoning": "left first"})
    with FakeOpenAIServer(lambda r: answer, require_schema=True) as server:
        profile = BackendProfile(provider="vllm", base_url=server.base_url, model="m",
                                 api_key_env=None, image_size=None, max_retries=0, effort=None)
        policy = JointVlmPolicy(make_backend(profile), {"left": spec, "right": spec},
                                {"left": ["agentview", "left_wrist"],
                                 "right": ["agentview", "right_wrist"]},
                                # Without the planners: their calls carry no schema.
                                VlmOptions(plugins=JOINT_PLUGINS - {"subtask_planning"}))
        decisions = policy.decide_joint(_dual_observations())
        body = server.last_request.json
    assert {a: d.actions[0].token for a, d in decisions.items()} == {"left": "MV_FWD",
                                                                     "right": "STILL"}
    schema = body["response_format"]["json_schema"]["schema"]
    assert schema["required"] == ["left", "right", "reasoning"]
    for arm in ("left", "right"):
        assert schema["properties"][arm]["enum"] == [*policy.alphabet, "STILL"]


@pytest.mark.parametrize("provider", ["openai", "vllm", "gemini", "anthropic"])
def test_structured_output_false_sends_the_contract_in_the_prompt_only(provider):
    calls = []
    with SERVERS[provider](lambda r: ANSWER) as server:
        decision = policy_for(server, provider, calls=calls, structured_output=False).decide(
            observation())
        body = server.last_request.json
    assert [a.token for a in decision.actions] == ["MV_LEFT"]
    text = json.dumps(body)
    assert "enum" not in text and "tools" not in body and calls[0]["request"]["json_schema"] is None
    if provider in ("openai", "vllm"):
        assert body["response_format"] == {"type": "json_object"}


@pytest.mark.parametrize("provider", ["vllm", "ollama", "gemini", "anthropic"])
def test_a_server_that_refuses_the_schema_is_one_clear_error_not_a_silent_fallback(provider):
    with SERVERS[provider](lambda r: ANSWER, reject_schema=True) as server:
        policy = policy_for(server, provider)
        with pytest.raises(StructuredDecodingRefusedError) as e:
            policy.decide(observation())
        assert server.request_count == 1          # never asked again without the schema
    message = str(e.value)
    assert "structured_output: false" in message and e.value.status == 400
    assert message.count("\n") == 0 and provider in message


def test_another_400_to_a_structured_request_stays_a_bad_request():
    with FakeOpenAIServer(lambda r: ANSWER) as server:
        server.fail_next(400, body={"error": {"message": "max_tokens is too large: 99999",
                                              "type": "invalid_request_error"}})
        with pytest.raises(BadRequestError) as e:
            policy_for(server, "openai").decide(observation())
    assert not isinstance(e.value, StructuredDecodingRefusedError)


@pytest.mark.parametrize("effort,choice", [("low", {"type": "auto"}), ("high", {"type": "auto"})])
def test_anthropic_with_thinking_offers_the_tool_without_forcing_it(effort, choice):
    """The API refuses a forced tool while thinking (the fake does as well)."""
    with FakeAnthropicServer(lambda r: ANSWER, require_schema=True) as server:
        decision = policy_for(server, "anthropic", effort=effort).decide(observation())
        body = server.last_request.json
    assert body["tool_choice"] == choice and body["thinking"]["type"] == "enabled"
    assert [a.token for a in decision.actions] == ["MV_LEFT"]


@pytest.mark.parametrize("provider", ["openai", "gemini", "anthropic"])
def test_repair_then_still_stays_the_fallback(provider):
    """A model that ignores the schema (prose twice): the repair request, then
    a logged STILL, both calls structured."""
    calls = []
    with SERVERS[provider](lambda r: "I am not sure.", require_schema=True) as server:
        policy = policy_for(server, provider, calls=calls)
        decision = policy.decide(observation())
    assert [a.token for a in decision.actions] == ["STILL"] and decision.info["valid"] is False
    assert [c["role"] for c in calls] == ["controller", "repair"]
    assert all(c["request"]["json_schema"] for c in calls)


# -- the paper's default configuration ------------------------------------------------------

def test_the_default_backend_is_the_papers_gemini_at_medium_effort():
    profile = load_profile(VlmSettings().backend)
    assert (profile.provider, profile.model, profile.effort) == (
        "gemini", "gemini-3.1-pro-preview", "medium")
    assert profile.api_key_env == "GEMINI_API_KEY" and profile.structured_output is True


def test_sim_without_flags_and_without_the_key_is_one_error_naming_the_variable(
        monkeypatch, capsys, tmp_path):
    from showharness_drake.cli import main
    monkeypatch.delenv("GEMINI_API_KEY", raising=False)
    assert main(["sim", "--policy", "vlm", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and "GEMINI_API_KEY" in err
    assert not (tmp_path / "run" / "steps.jsonl").exists()


def test_sim_without_flags_sends_gemini_the_schema_at_medium_thinking(monkeypatch, tmp_path):
    from showharness_drake.cli import main
    monkeypatch.setenv("GEMINI_API_KEY", "AIza-test-key-0000000000")
    out = tmp_path / "run"
    done = '{"decision": "DONE", "reasoning": "WRIST: YES. done"}'
    with FakeGeminiServer(lambda r: done, api_key="AIza-test-key-0000000000",
                          require_schema=True) as server:
        code = main(["sim", "--policy", "vlm", "--plugins", "none", "--base-url",
                     server.base_url, "--out", str(out)])
        paths = [r.path for r in server.requests]
    assert code == 1        # DONE at once: the task is not done
    assert paths and all(re.search(r"/models/gemini-3\.1-pro-preview:generateContent$", p)
                         for p in paths)
    [call] = [json.loads(line) for line in (out / "calls.jsonl").read_text().splitlines()]
    gc = call["request"]["body"]["generationConfig"]
    assert gc["thinkingConfig"] == {"thinkingLevel": "medium"}
    assert gc["responseSchema"]["properties"]["decision"]["enum"] == list(BASE_ALPHABET)
