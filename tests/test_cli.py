import json
import subprocess
import sys

import pytest

from showharness_drake.cli import main


def test_cli_runs_an_episode_and_prints_a_final_line(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["sim", "--policy", "scripted", "--tokens", "MV_UP", "DONE", "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 1  # the task was not done
    assert "step  1/50  MV_UP" in text
    assert text.strip().splitlines()[-1].startswith("success=False steps=2 ")
    assert json.loads((out / "metadata.json").read_text())["policy"] == "scripted"
    # A folder that already holds an episode is never overwritten.
    assert main(["sim", "--policy", "random", "--out", str(out)]) == 2
    assert "already holds an episode" in capsys.readouterr().err


@pytest.mark.parametrize("args,message", [
    (["--task", "juggle"], "unknown task 'juggle'"),
    (["--policy", "telepathy"], "unknown policy 'telepathy'"),
    (["--policy", "scripted", "--tokens", "MV_FWD", "JUMP"], "unknown action 'JUMP'"),
    (["--scenario", "nope.yaml"], "scenario: file not found"),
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
