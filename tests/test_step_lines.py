"""What `sim` says of its steps and its folder (docs/reliability.md, "The
command line a script and a newcomer can trust"): a rig's step lines name the
arm, an --out that cannot be written is refused before the run, a write
failure never claims steps that were not saved, and the LeRobot export names
the recorded robot."""

import json
import os
import resource
import signal
import subprocess
import sys

import pytest

from showharness_drake.data.episodes import read_metadata
from showharness_drake.cli import main

CLI = [sys.executable, "-m", "showharness_drake.cli"]
SCRIPT = ["--policy", "scripted", "--tokens", "MV_UP", "DONE"]


@pytest.mark.slow
def test_the_step_lines_of_a_rig_name_the_arm_and_of_one_arm_do_not(tmp_path, capsys):
    assert main(["sim", "--scenario", "agilex_dual_sim", "--task", "pass_the_banana", *SCRIPT,
                 "--out", str(tmp_path / "rig")]) == 1
    steps = [l for l in capsys.readouterr().out.splitlines() if l.startswith("step ")]
    assert [l.split()[2:4] for l in steps] == [["left", "MV_UP"], ["right", "MV_UP"],
                                              ["left", "DONE"], ["right", "DONE"]]
    assert main(["sim", *SCRIPT, "--out", str(tmp_path / "one")]) == 1
    steps = [l for l in capsys.readouterr().out.splitlines() if l.startswith("step ")]
    assert [l.split()[2] for l in steps] == ["MV_UP", "DONE"]


@pytest.mark.parametrize("command", [["sim", *SCRIPT], ["eval", "--suite", "smoke"],
                                     ["analyze"]])
@pytest.mark.parametrize("where", ["/proc/showharness-{pid}", "/sys/showharness-{pid}/ep"])
def test_an_out_that_cannot_be_written_is_refused_before_anything_runs(capsys, command, where):
    # os.access says yes to root on /proc and /sys; only a write can tell.
    out = where.format(pid=os.getpid())
    assert main([*command, "--out", out]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.splitlines() == [captured.err.strip()]
    assert captured.err.startswith(f"error: --out {out}: cannot write there (")


def _limit_file_size(limit: int):
    def apply():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of death
        resource.setrlimit(resource.RLIMIT_FSIZE,
                           (limit, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))
    return apply


def test_a_write_failure_before_any_step_does_not_claim_saved_steps(tmp_path):
    out = tmp_path / "ep"
    proc = subprocess.run(CLI + ["sim", *SCRIPT, "--out", str(out)], capture_output=True,
                          text=True, preexec_fn=_limit_file_size(100), timeout=300)
    assert proc.returncode == 2
    [line] = proc.stderr.strip().splitlines()
    assert "File too large" in line and line.endswith(f"no step was saved in {out}")


@pytest.mark.slow
def test_the_lerobot_export_names_the_recorded_robot(tmp_path, capsys):
    pytest.importorskip("pyarrow")
    for scenario, task, robot in [("franka_sim", "block_to_plate", "franka"),
                                  ("piper_sim", "block_to_plate", "piper"),
                                  ("agilex_dual_sim", "pass_the_banana", "left:piper+right:piper")]:
        source = tmp_path / scenario
        for seed in (0, 1):
            main(["sim", "--scenario", scenario, "--task", task, *SCRIPT, "--seed", str(seed),
                  "--out", str(source / f"seed{seed}")])
        out = tmp_path / f"{scenario}_lerobot"
        assert main(["dataset", "export", str(source), "--format", "lerobot",
                     "--out", str(out)]) == 0
        assert json.loads((out / "meta" / "info.json").read_text())["robot_type"] == robot
    # Episodes of two robots are not one dataset.
    meta = tmp_path / "franka_sim" / "seed1" / "metadata.json"
    recorded = read_metadata(meta.parent)
    recorded["arms"]["franka"]["embodiment"] = "franka_fr3"
    meta.write_text(json.dumps(recorded))
    capsys.readouterr()
    assert main(["dataset", "export", str(tmp_path / "franka_sim"), "--format", "lerobot",
                 "--out", str(tmp_path / "mixed")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "arms franka_fr3 differ from franka" in err
    assert not (tmp_path / "mixed").exists()
