import subprocess
import sys

import pytest

from showharness_drake.cli import main
from showharness_drake.data.episodes import read_metadata


def test_cli_runs_an_episode_and_prints_a_final_line(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["sim", "--policy", "scripted", "--tokens", "MV_UP", "DONE", "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 1  # the task was not done
    assert "step  1/50  MV_UP" in text
    assert text.strip().splitlines()[-1].startswith("success=False steps=2 ")
    assert read_metadata(out)["policy"] == "scripted"
    # A folder that already holds an episode is never overwritten.
    assert main(["sim", "--policy", "random", "--out", str(out)]) == 2
    assert "already holds an episode" in capsys.readouterr().err


@pytest.mark.parametrize("args,message", [
    (["--task", "juggle"], "unknown task 'juggle'"),
    (["--policy", "telepathy"], "unknown policy 'telepathy'"),
    (["--policy", "scripted", "--tokens", "MV_FWD", "JUMP"], "unknown action 'JUMP'"),
    (["--scenario", "nope.yaml"], "scenario: file not found"),
    (["--condition", "fog"], "unknown condition 'fog'"),
    (["--task", "hidden_block", "--condition", "shift_s2"], "fixed layout"),
    (["--task", "mug_by_handle", "--condition", "shift_s1"], "fixed layout"),
    (["--task", "block_to_plate", "--condition", "target_bbox"], "no bounding-box cue"),
])
def test_cli_bad_input_gets_one_clear_line(args, message, capsys, tmp_path):
    assert main(["sim", "--out", str(tmp_path / "x"), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (tmp_path / "x").exists()


def test_console_script_is_installed():
    result = subprocess.run([sys.executable, "-m", "showharness_drake.cli", "--help"],
                            capture_output=True, text=True)
    assert result.returncode == 0 and "sim" in result.stdout


def test_version_names_the_installed_release():
    from importlib.metadata import version
    result = subprocess.run([sys.executable, "-m", "showharness_drake.cli", "--version"],
                            capture_output=True, text=True)
    assert result.returncode == 0
    assert result.stdout.strip() == f"showharness {version('showharness-drake')}"


def test_cli_vlm_policy_over_a_loopback_server(tmp_path, capsys):
    from fake_providers import FakeOpenAIServer
    answers = iter(['{"decision":"MV_UP","reasoning":"up"}', '{"decision":"DONE","reasoning":"done"}'])
    with FakeOpenAIServer(lambda request: next(answers)) as server:
        profile = tmp_path / "local.yaml"
        profile.write_text(f"provider: openai\nbase_url: {server.base_url}\nmodel: local-test\n"
                           "api_key_env: null\nprice_input_per_mtok: 1.0\nprice_output_per_mtok: 1.0\n")
        code = main(["sim", "--policy", "vlm", "--backend", str(profile), "--plugins", "none",
                     "--out", str(tmp_path / "run")])
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert code == 1 and "steps=2" in last and "valid_answers=100%" in last and "model_calls=2" in last
    assert (tmp_path / "run" / "calls.jsonl").read_text().count("\n") == 2


def test_cli_vlm_errors_are_one_clear_line(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    assert main(["sim", "--policy", "vlm", "--backend", "openai", "--out", str(tmp_path / "a")]) == 2
    assert "OPENAI_API_KEY" in capsys.readouterr().err
    assert main(["sim", "--policy", "vlm", "--backend", "nosuch", "--out", str(tmp_path / "b")]) == 2
    assert "nosuch" in capsys.readouterr().err
    assert main(["sim", "--policy", "vlm", "--plugins=-telepathy", "--out", str(tmp_path / "c")]) == 2
    assert "unknown plugin 'telepathy'" in capsys.readouterr().err


def test_cli_lists_plugins(capsys):
    assert main(["sim", "--list-plugins", "--plugins=-action_chunking"]) == 0
    out = capsys.readouterr().out
    assert "[ ] action_chunking" in out and "[x] multi_view" in out and "[ ] visual_prompt" in out
