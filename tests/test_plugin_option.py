"""`--plugins` mistakes (docs/reliability.md, "Inputs refused before anything
runs"): an unknown or empty plugin name is one `error:` line that names it and
the valid names, exit 2, in every command that takes the flag and whatever
the policy; `sim --list-plugins` lists whatever else is on the line."""

import subprocess
import sys

import pytest

from showharness_drake.agent.plugins import PLUGIN_NAMES
from showharness_drake.cli import main

CLI = [sys.executable, "-m", "showharness_drake.cli"]


def one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


def names_the_plugins(line: str, wrong: str) -> None:
    assert f"unknown plugin {wrong!r}" in line or f"{wrong!r} names no plugin" in line, line
    assert all(name in line for name in PLUGIN_NAMES), line


@pytest.mark.parametrize("selection,wrong", [("bogus", "bogus"), ("-telepathy", "telepathy"),
                                             ("none,+bogus", "bogus"), ("all,-", "-"),
                                             ("+", "+")])
@pytest.mark.parametrize("others", [[], ["--policy", "vlm", "--backend", "nosuch"],
                                    ["--seed", "-1", "--scenario", "nosuch", "--out", "/proc/x"]])
def test_list_plugins_with_an_unknown_plugin_is_one_error_line(capsys, selection, wrong, others):
    assert main(["sim", "--list-plugins", f"--plugins={selection}", *others]) == 2
    captured = capsys.readouterr()
    names_the_plugins(one_error_line(captured.err), wrong)
    assert captured.out == ""


@pytest.mark.parametrize("others", [[], ["--policy", "vlm", "--backend", "nosuch"],
                                    ["--seed", "-1", "--scenario", "nosuch", "--task", "nosuch"],
                                    ["--policy", "scripted", "--tokens", "MV_UP"]])
@pytest.mark.parametrize("selection,shown", [(None, "[x] multi_view"), ("none", "[ ] multi_view"),
                                             (",,", "[x] multi_view"),
                                             ("all", "[x] visual_prompt")])
def test_list_plugins_lists_whatever_else_is_on_the_line(capsys, others, selection, shown):
    plugins = [] if selection is None else [f"--plugins={selection}"]
    assert main(["sim", "--list-plugins", *plugins, *others]) == 0
    captured = capsys.readouterr()
    assert shown in captured.out and captured.err == ""


@pytest.mark.parametrize("argv", [
    ["sim", "--policy", "oracle"],
    ["sim", "--policy", "vlm", "--backend", "vllm"],
    ["eval", "--suite", "smoke", "--trials", "1"],                   # oracle: no plugins to take
    ["eval", "--suite", "smoke", "--trials", "1", "--policy", "vlm:vllm"],
    ["gumi", "--port", "0"],                                          # a person drives
    ["gumi", "--port", "0", "--policy", "vlm", "--backend", "vllm"],
    ["run", "--scenario", "piper_hardware", "--dry-run"],
    ["dataset", "collect", "--policy", "oracle", "--episodes", "1"],
])
def test_every_command_refuses_an_unknown_plugin_before_anything_runs(tmp_path, argv):
    out = tmp_path / "out"
    done = subprocess.run(CLI + argv + ["--plugins=-bogus", "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stdout + done.stderr
    names_the_plugins(one_error_line(done.stderr), "bogus")
    assert not out.exists()
