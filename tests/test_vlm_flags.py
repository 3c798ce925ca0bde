"""The VLM flags are one definition (VlmSettings' fields): every subcommand
that runs the VLM agent takes the same flags and reads them into the same
settings, and what a flag asks for reaches the agent the command builds."""

import subprocess
import sys

import pytest

from showharness_drake.agent.joint_vlm_policy import JointVlmPolicy
from showharness_drake.agent.policies.independent import IndependentArms
from showharness_drake.agent.vlm_settings import VlmSettings
from showharness_drake.cli import build_parser
from showharness_drake.commands.vlm_flags import vlm_settings_from_args

CLI = [sys.executable, "-m", "showharness_drake.cli"]

SHARED = ["--plugins=-action_chunking", "--effort", "low", "--cache", "c",
          "--representation", "symbols_only", "--rotation", "--demo-video", "demo.mp4",
          "--arms", "independent"]
SHARED_SETTINGS = dict(plugins="-action_chunking", effort="low", cache="c",
                       representation="symbols_only", rotation=True, demo_video="demo.mp4",
                       arms="independent")
PROFILE = ["--backend", "vllm", "--model", "m", "--base-url", "http://127.0.0.1:9/v1"]
PROFILE_SETTINGS = dict(backend="vllm", model="m", base_url="http://127.0.0.1:9/v1")

COMMANDS = {   # the command line before the VLM flags, and whether it names a profile
    "sim": (["sim"], True),
    "run": (["run", "--scenario", "piper_hardware"], True),
    "gumi": (["gumi"], True),
    "eval": (["eval"], False),
    "dataset collect": (["dataset", "collect", "--out", "o"], False),
}


@pytest.mark.parametrize("command", COMMANDS)
def test_every_vlm_command_reads_the_same_flags_into_the_same_settings(command):
    head, profile = COMMANDS[command]
    typed = build_parser().parse_args(head + SHARED + (PROFILE if profile else []))
    expected = {**SHARED_SETTINGS, **(PROFILE_SETTINGS if profile else {})}
    assert vlm_settings_from_args(typed) == VlmSettings(**expected)
    # Nothing typed: the dataclass's defaults, whatever the command.
    assert vlm_settings_from_args(build_parser().parse_args(head)) == VlmSettings()


@pytest.mark.parametrize("command", ["eval", "dataset collect"])
def test_commands_that_name_the_profile_per_column_take_no_profile_flags(command):
    head, _ = COMMANDS[command]
    for flag in PROFILE[::2]:
        with pytest.raises(SystemExit):
            build_parser().parse_args(head + [flag, "x"])


def test_engine_commands_cap_concurrent_calls_through_the_settings():
    for head in (["eval"], ["dataset", "collect", "--out", "o"]):
        args = build_parser().parse_args(head + ["--max-concurrent-model-calls", "3"])
        assert vlm_settings_from_args(args).max_concurrent_calls == 3


def _watched_by_gumi(*flags):
    from showharness_drake.commands.gumi import _gumi_policy_factory
    from showharness_drake.paths import resolve_scenario
    from showharness_drake.scenario import load_scenario
    from showharness_drake.tasks.registry import get_task
    from showharness_drake.tasks.trial import prepare_trial

    args = build_parser().parse_args(["gumi", "--policy", "vlm", "--backend", "vllm", *flags])
    scenario, task = load_scenario(resolve_scenario(args.scenario)), get_task(args.task)
    return _gumi_policy_factory(args, scenario, task)(prepare_trial(scenario, task))


def test_gumi_builds_the_watched_agent_with_the_flags_asked_for():
    assert _watched_by_gumi().representation.mode == "names_conventions"
    assert _watched_by_gumi("--representation", "symbols_only").representation.mode == "symbols_only"
    assert not any(u.startswith("ROTATE") for u in _watched_by_gumi().representation.units)
    assert any(u.startswith("ROTATE") for u in _watched_by_gumi("--rotation").representation.units)
    dual = ["--scenario", "agilex_dual_sim", "--task", "pass_the_banana"]
    assert isinstance(_watched_by_gumi(*dual), JointVlmPolicy)
    independent = _watched_by_gumi(*dual, "--arms", "independent")
    assert isinstance(independent, IndependentArms) and len(independent.arms) == 2


@pytest.mark.parametrize("argv", [
    ["gumi", "--port", "0", "--policy", "vlm", "--backend", "vllm"],
    ["dataset", "collect", "--policy", "vlm:vllm", "--episodes", "1"],
])
def test_an_unreadable_demo_video_is_one_error_line_before_anything_runs(tmp_path, argv):
    out = tmp_path / "out"
    video = tmp_path / "missing.mp4"
    done = subprocess.run(CLI + argv + ["--demo-video", str(video), "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1, done.stdout + done.stderr
    assert lines[0].startswith("error: ") and f"--demo-video: cannot read a video from {video}" in lines[0]
    assert not any(out.glob("*/steps.jsonl"))


def test_eval_resume_line_types_every_vlm_flag_again():
    from pathlib import Path

    from showharness_drake.commands.eval import resume_command

    args = build_parser().parse_args(["eval", "--policy", "vlm:vllm", "--out", "o", *SHARED])
    again = build_parser().parse_args(resume_command(args, Path("o")))
    assert vlm_settings_from_args(again) == vlm_settings_from_args(args)
    assert vlm_settings_from_args(again).arms == "independent"
