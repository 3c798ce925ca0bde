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
from showharness_drake.tasks.trial import prepare_trial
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
        trial = prepare_trial(scenario, task, seed=seed)
        result = run_episode(trial, make_policy("cap", trial, settings), tmp_path / "episode")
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


# One turn each: how it ends, and what its row must say.
HOSTILE = [
    ("import os\ndone()", "rejected", "imports are not allowed"),
    ("x = ().__class__", "rejected", "attribute access"),
    ("def f(:\n", "rejected", "syntax error"),
    ("while True:\n    pass", "timeout", "1 s cap"),
    ("x = [0] * 10 ** 10", "error", "MemoryError"),
    ("move_to(0.5, 0.1)", "error", "takes 3 arguments"),
    ("locate('banana')", "error", "objects: block, plate"),
    ("move_by(0, 0, -1.0)", "error", "blocked: would leave the safe workspace"),
]


@pytest.mark.slow
def test_hostile_programs_end_their_turns_with_a_row(scenario, tmp_path):
    from showharness_drake.agent.backends.factory import make_backend
    from showharness_drake.agent.backends.profiles import load_profile
    from showharness_drake.agent.cap.policy import CapOptions, CapPolicy
    from showharness_drake.agent.cap.sandbox import SandboxLimits
    import dataclasses

    answers = iter(f"```python\n{text}\n```" for text, _, _ in HOSTILE)
    task = get_task("block_to_plate")
    with FakeOpenAIServer(lambda request: next(answers)) as server:
        profile = dataclasses.replace(load_profile("vllm"), base_url=server.base_url,
                                      model="coder", max_retries=0)
        options = CapOptions(max_turns=len(HOSTILE), limits=SandboxLimits(wall_s=1.0))
        policy = CapPolicy(make_backend(profile), scenario.embodiment, options, task.bodies)
        result = run_episode(prepare_trial(scenario, task, seed=1), policy, tmp_path / "episode")
        prompts = [FakeOpenAIServer.request_text(r.json) for r in server.requests]
    assert not result.success
    steps, calls = rows(tmp_path / "episode", "steps.jsonl"), rows(tmp_path / "episode", "calls.jsonl")
    ends = [r for r in steps if r["token"] == "STILL"]
    assert [(e["info"]["cap"]["turn"], e["info"]["cap"]["end"]) for e in ends] == [
        (i + 1, how) for i, (_, how, _) in enumerate(HOSTILE)]
    for end, (_, _, what) in zip(ends, HOSTILE):
        assert what in end["reasoning"], end["reasoning"]
    # The refused move's own row says blocked, with the interpreter's reason.
    blocked = [r for r in steps if (r.get("result") or {}).get("status") == "blocked"]
    assert len(blocked) == 1 and blocked[0]["info"]["cap"]["call"]["name"] == "move_by"
    assert steps[-1]["token"] == "DONE" and steps[-1]["info"]["cap"]["end"] == "turn_cap"
    assert [c["check"] for c in calls] == ["rejected"] * 3 + ["ok"] * 5
    # Each next program is asked with how the last one ended.
    assert "It ended: rejected: imports are not allowed (line 1)" in prompts[1]
    assert "import os" in prompts[1]


def test_visual_perception_on_a_moving_reference_camera_is_one_clear_error(scenario):
    import dataclasses
    from showharness_drake.agent.cap.settings import CapSettings
    on_hand = dataclasses.replace(scenario, reference_view="wrist")
    with pytest.raises(UnknownPolicyError, match="perception=visual: camera 'wrist' rides on "
                                                 "'panda::panda_hand'"):
        make_policy("cap", prepare_trial(on_hand, get_task("block_to_plate")),
                    CapSettings(backend="vllm", perception="visual"))


@pytest.mark.parametrize("column, why", [
    ("cap:vllm,perception=visual", "perception=visual: camera 'wrist' rides on"),
    ("cap:vllm,perception=sonar", "'sonar' is not one of privileged, visual"),
    ("cap:vllm,turns=0", "turns must be at least 1"),
    ("cap:vllm,turns=many", "got 'turns=many'"),
])
def test_eval_refuses_bad_cap_columns_in_one_line(tmp_path, capsys, column, why):
    from showharness_drake.cli import main
    # The wrist camera as the reference view: visual perception needs a fixed one.
    assert main(["eval", "--suite", "smoke", "--policy", column, "--trials", "1",
                 "--scenario-text", "reference_view: wrist", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and why in err and "Traceback" not in err


def program_or_unit(request) -> str:
    """The cap agent gets the good program, the vlm agent a DONE."""
    if "ROLE: code-as-policy" in FakeOpenAIServer.request_text(request):
        return f"```python\n{GOOD}```"
    return '{"decision": "DONE", "reasoning": "nothing to do"}'


@pytest.mark.slow
def test_eval_has_a_cap_column_next_to_vlm(tmp_path):
    from showharness_drake.cli import main
    from showharness_drake.eval.results import read_results
    out = tmp_path / "run"
    with FakeOpenAIServer(program_or_unit) as server:
        profile = tmp_path / "coder.yaml"
        profile.write_text(f"provider: openai\nbase_url: {server.base_url}\nmodel: coder\n"
                           "api_key_env: null\n")
        code = main(["eval", "--suite", "smoke", "--policy", f"cap:{profile},turns=2",
                     "--policy", f"vlm:{profile}", "--plugins", "none", "--trials", "1",
                     "--out", str(out)])
    assert code == 0
    by_policy = {row["policy"]: row for row in read_results(out / "results.jsonl")}
    cap, vlm = by_policy[f"cap:{profile},turns=2"], by_policy[f"vlm:{profile}"]
    assert cap["success"] and not vlm["success"]
    table = (out / "summary.md").read_text()
    assert f"cap:{profile},turns=2" in table and f"vlm:{profile}" in table


def test_an_eval_column_keeps_its_cap_options_and_takes_the_runs():
    from showharness_drake.eval.columns import column_options, parse_policy
    options = column_options(parse_policy("cap:vllm,turns=2"), VlmSettings(plugins="none"))
    assert (options.backend, options.turns, options.plugins) == ("vllm", 2, "none")
    vlm = column_options(parse_policy("vlm:ollama"), VlmSettings(plugins="none", effort="low"))
    assert (type(vlm), vlm.backend, vlm.plugins, vlm.effort) == (VlmSettings, "ollama", "none", "low")


@pytest.mark.parametrize("flags, why", [
    (["--policy", "cap", "--perception", "visual", "--scenario-text", "reference_view: wrist"],
     "perception=visual: camera 'wrist' rides on"),
    (["--policy", "cap", "--turns", "0"], "turns must be at least 1"),
    (["--policy", "oracle", "--perception", "visual"], "--perception plays only with --policy cap"),
    (["--policy", "random", "--turns", "2"], "--turns plays only with --policy cap"),
])
def test_sim_refuses_bad_cap_flags_in_one_line(tmp_path, capsys, flags, why):
    from showharness_drake.cli import main
    assert main(["sim", *flags, "--backend", "vllm", "--out", str(tmp_path / "episode")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and why in err and "Traceback" not in err
    assert not (tmp_path / "episode").exists()


@pytest.mark.slow
def test_sim_plays_cap_with_visual_perception_and_its_turns(tmp_path):
    # `sim --policy cap --perception visual --turns 1`: the program is told
    # locate() points in the reference view, and one program is all it gets.
    from showharness_drake.cli import main
    from showharness_drake.data.episodes import read_episode
    with FakeOpenAIServer(lambda request: "```python\nmove_by(0, 0, 0.02)\n```") as server:
        code = main(["sim", "--policy", "cap", "--perception", "visual", "--turns", "1",
                     "--backend", "vllm", "--base-url", server.base_url, "--model", "coder",
                     "--out", str(tmp_path / "episode")])
        requests = [FakeOpenAIServer.request_text(r.json) for r in server.requests]
    assert code == 1                                   # the program never called done()
    [program] = [r for r in requests if "ROLE: code-as-policy" in r]
    assert "agentview" in program.split("locate(name)")[1].splitlines()[0]
    episode = read_episode(tmp_path / "episode")
    assert episode.tokens[0] == "MV_UP" and episode.tokens[-1] == "DONE"
