"""Reliability (docs/reliability.md): bad numbers are refused before anything
runs, stop signals and write failures leave a consistent episode folder, two
runs never share one folder. Faults are real: signals sent with os.kill to a
real `showharness` process, a real small tmpfs (when this user may mount one)
and a real per-file size limit (RLIMIT_FSIZE) for full disks."""

import json
import math
import os
import resource
import signal
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest
from config_helpers import load_scenario_text
from process_helpers import children, running
from pydrake.math import RigidTransform

from showharness_drake.actions import parse_action
from showharness_drake.cli import main
from showharness_drake.config_errors import ConfigError
from showharness_drake.embodiment import EmbodimentSpec, WorkspaceBox
from showharness_drake.episode import run_episode
from showharness_drake.interpreter import STATUS_BLOCKED, ground
from showharness_drake.paths import DEFAULT_SCENARIO
from showharness_drake.scenario import load_scenario
from showharness_drake.agent.policies import ScriptedPolicy
from showharness_drake.tasks.registry import get_task
from showharness_drake.tasks.trial import prepare_trial
from scenario_texts import inline_presets

CLI = [sys.executable, "-m", "showharness_drake.cli"]
LONG_SCRIPT = ["MV_UP", "MV_DOWN"] * 20


def strict_json(text: str):
    def refuse(constant):
        raise AssertionError(f"bare {constant} in a JSON file")
    return json.loads(text, parse_constant=refuse)


def rows_of(folder) -> list[dict]:
    text = (folder / "steps.jsonl").read_text()
    assert text == "" or text.endswith("\n"), "steps.jsonl ends inside a row"
    return [strict_json(line) for line in text.splitlines()]


def metadata_of(folder) -> dict:
    return strict_json((folder / "metadata.json").read_text())


def scenario_text(old: str, new: str) -> str:
    text = inline_presets(DEFAULT_SCENARIO.read_text())
    assert old in text, old
    return text.replace(old, new, 1)


def one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


# -- 1. numbers: finite, in range, checked before anything runs ---------------------------

BAD_NUMBERS = [
    # Non-finite limits would pass every `<` check and switch the limit off.
    ("    max: [0.80, 0.40, 0.60]", "    max: [0.80, 0.40, .nan]", "scenario.arms[0].embodiment.workspace.max[2]"),
    ("  max_translation_per_step: 0.06", "  max_translation_per_step: .inf",
     "scenario.arms[0].embodiment.max_translation_per_step"),
    ("  fine_step: 0.02", "  fine_step: nan", "scenario.arms[0].embodiment.fine_step"),
    ("  max_tilt_deg: 75.0", "  max_tilt_deg: .nan", "scenario.arms[0].embodiment.max_tilt_deg"),
    ("  table_floor: 0.02", "  table_floor: -.inf", "scenario.arms[0].embodiment.table_floor"),
    ("  damping_ratio: 1.0", "  damping_ratio: .nan", "scenario.arms[0].controller.damping_ratio"),
    ("  check_period: 0.02", "  check_period: .inf", "scenario.decision.check_period"),
    ("  friction: 0.7", "  friction: .inf", "scenario.support_surface.friction"),
    ("    translation: [1.35, 0.0, 0.85]", "    translation: [1.35, .nan, 0.85]",
     "scenario.cameras[0].X_PB.translation[1]"),
    ("  time_step: 0.006666666666666667", "  time_step: .nan", "scenario.plant_config.time_step"),
    ("        translation: [0.55, 0.10, 0.0201]", "        translation: [0.55, .inf, 0.0201]",
     "scenario.directives[4].add_model.default_free_body_pose.block.translation[1]"),
    # Finite but meaningless.
    ("  max_tilt_deg: 75.0", "  max_tilt_deg: -5.0", "scenario.arms[0].embodiment.max_tilt_deg"),
    ("  table_floor: 0.02", "  table_floor: 0.7", "scenario.arms[0].embodiment.table_floor"),   # above the box
    ("  gripper_closed_width: 0.0", "  gripper_closed_width: -0.01", "scenario.arms[0].embodiment.gripper_closed_width"),
    ("  max_rotation_per_step_deg: 30.0", "  max_rotation_per_step_deg: 720.0",
     "scenario.arms[0].embodiment.max_rotation_per_step_deg"),
    ("  translational_frequency: 22.0", "  translational_frequency: -22.0",
     "scenario.arms[0].controller.translational_frequency"),
    ("  nullspace_damping: 2.0", "  nullspace_damping: -2.0", "scenario.arms[0].controller.nullspace_damping"),
    ("    force_limit: 30.0", "    force_limit: 0.0", "scenario.arms[0].gripper.force_limit"),
    ("  position_tolerance: 0.001", "  position_tolerance: 0", "scenario.decision.position_tolerance"),
    ("  max_steps: 50", "  max_steps: 50\n  move_time_budget: 0", "scenario.decision.move_time_budget"),
    ("  max_steps: 50", "  max_steps: 50\n  gripper_min_time: -1", "scenario.decision.gripper_min_time"),
    # What Drake would refuse during (or long after) the build.
    ("  time_step: 0.006666666666666667", "  time_step: 0", "scenario.plant_config.time_step"),
    ("  time_step: 0.006666666666666667", "  time_step: -0.001", "scenario.plant_config.time_step"),
    ("  width: 256", "  width: 0", "scenario.cameras[0].width"),
    ("y: 55.0", "y: -55.0", "scenario.cameras[0].focal.y"),
    ("  clipping_far: 10.0", "  clipping_far: 0.01", "scenario.cameras[0].clipping_far"),
    # The views side by side past libx264's 16384 px a side (4096 x 64 beside 256 x 256).
    ("  width: 256\n  height: 256", "  width: 4096\n  height: 64", "scenario.cameras"),
    ("renderer: auto", "renderer: auto\nrenderer: gl", "scenario.renderer"),  # duplicate key
    ("    fine_step: 0.02", "    fine_step: 0.02\n    fine_step: 0.2", "scenario.arms[0].embodiment.fine_step"),
]


@pytest.mark.parametrize("old,new,field", BAD_NUMBERS)
def test_bad_numbers_in_a_scenario_name_the_field(old, new, field):
    with pytest.raises(ConfigError) as e:
        load_scenario_text(scenario_text(old, new))
    assert str(e.value).startswith(field), str(e.value)


def test_a_scenario_without_cameras_is_refused():
    text = DEFAULT_SCENARIO.read_text()
    start, end = text.index("cameras:"), text.index("reference_view:")
    with pytest.raises(ConfigError, match="^scenario.cameras: needs at least one camera"):
        load_scenario_text(text[:start] + text[end:])


def test_an_embodiment_made_in_code_refuses_nan_too():
    with pytest.raises(ConfigError, match="max_translation_per_step"):
        EmbodimentSpec(max_translation_per_step=float("nan"))
    with pytest.raises(ConfigError, match=r"embodiment.workspace.max\[2\]"):
        EmbodimentSpec(workspace=WorkspaceBox(max=[0.8, 0.4, math.inf]))


@pytest.mark.parametrize("old,new,field", [
    ("    max: [0.80, 0.40, 0.60]", "    max: [0.80, 0.40, .nan]", "scenario.arms[0].embodiment.workspace.max[2]"),
    ("  width: 256", "  width: 0", "scenario.cameras[0].width"),
    ("  time_step: 0.006666666666666667", "  time_step: 0", "scenario.plant_config.time_step"),
    # Found when the hand's model is parsed, still before any folder exists.
    ("  gripper_open_width: 0.08", "  gripper_open_width: 0.2", "scenario.arms[0].embodiment.gripper_open_width"),
])
def test_cli_refuses_bad_numbers_before_anything_runs(tmp_path, capsys, old, new, field):
    path = tmp_path / "s.yaml"
    path.write_text(scenario_text(old, new))
    assert main(["sim", "--scenario", str(path), "--out", str(tmp_path / "ep")]) == 2
    assert field in one_error_line(capsys.readouterr().err)
    assert not (tmp_path / "ep").exists()


@pytest.mark.parametrize("token", ["MV_FWD@nan", "MV_FWD@inf", "MV_FWD@-0.02", "MV_FWD@0",
                                   "MV_FWD@big"])
def test_bad_token_steps_are_refused_in_sim_and_eval(tmp_path, capsys, token):
    assert main(["sim", "--policy", "scripted", "--tokens", "MV_UP", token,
                 "--out", str(tmp_path / "ep")]) == 2
    assert token in one_error_line(capsys.readouterr().err)
    assert not (tmp_path / "ep").exists()
    assert main(["eval", "--suite", "smoke", "--policy", f"scripted:{token}", "--trials", "1",
                 "--out", str(tmp_path / "ev")]) == 2
    assert token in one_error_line(capsys.readouterr().err)


@pytest.mark.parametrize("step", [math.nan, math.inf, -0.02])
def test_the_interpreter_blocks_a_non_finite_step(step):
    spec = EmbodimentSpec()
    X = RigidTransform([0.5, 0.0, 0.3])
    new, result = ground(spec, X, parse_action("MV_FWD"), step, np.array([0.0, 0.0, -1.0]))
    assert result.status == STATUS_BLOCKED and "finite" in result.reason
    assert np.array_equal(new.translation(), X.translation())


# -- 2. two runs, one episode folder ------------------------------------------------------

def test_two_runs_on_one_folder_one_gets_a_clear_error(tmp_path):
    out = tmp_path / "ep"
    cmd = CLI + ["sim", "--policy", "scripted", "--tokens", "MV_UP", "MV_DOWN", "--out", str(out)]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    outputs = [p.communicate(timeout=180) for p in procs]
    codes = [p.returncode for p in procs]
    assert sorted(codes) == [1, 2], outputs           # 1: played to the end, task not done
    loser = outputs[codes.index(2)][1]
    assert "already holds an episode" in one_error_line(loser)
    rows = rows_of(out)
    assert [r["step"] for r in rows] == [0, 1, 2]     # one run's rows, once each
    meta = metadata_of(out)
    assert meta["status"] == "finished" and meta["steps_recorded"] == 3


def test_recorders_started_at_one_instant_claim_the_folder_once(tmp_path):
    """Four processes open a recorder on one folder at the same wall-clock
    instant: exactly one gets it, the others get EpisodeFolderTaken."""
    out = tmp_path / "ep"
    start = time.time() + 4.0                         # after every child has imported
    code = (
        "import time\n"
        "from showharness_drake.data.recorder import EpisodeRecorder\n"
        f"while time.time() < {start}: pass\n"
        "try:\n"
        f"    EpisodeRecorder({str(out)!r}, {{'task': 't'}}, views=['a'])\n"
        "    print('claimed')\n"
        "except FileExistsError as e:\n"
        "    print('refused', type(e).__name__)\n")
    procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
             for _ in range(4)]
    answers = sorted(p.communicate(timeout=120)[0].strip() for p in procs)
    assert answers == ["claimed"] + ["refused EpisodeFolderTaken"] * 3, answers


# -- 3. stop signals: the Ctrl-C path for SIGTERM and SIGHUP ------------------------------

def _wait_for_rows(path, count, proc, seconds=120):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            if path.read_text().count("\n") >= count:
                return
        except OSError:
            pass
        time.sleep(0.05)
    raise AssertionError(f"{path} never reached {count} rows (exit {proc.poll()})")


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
def test_sim_stop_signal_closes_the_episode(tmp_path, signum):
    out = tmp_path / "ep"
    proc = subprocess.Popen(CLI + ["sim", "--policy", "scripted", "--tokens", *LONG_SCRIPT,
                                   "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for_rows(out / "steps.jsonl", 2, proc)
    os.kill(proc.pid, signum)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signum, err
    assert "interrupted" in err and "Traceback" not in err
    meta = metadata_of(out)
    assert meta["status"] == "interrupted" and signal.Signals(signum).name in meta["result"]["detail"]
    rows = rows_of(out)
    assert 2 <= len(rows) < len(LONG_SCRIPT) and meta["steps_recorded"] == len(rows)
    video = cv2.VideoCapture(str(out / meta["video"]))
    assert video.read()[0], "the video was not finalized"


def test_eval_sigterm_stops_workers_and_says_how_to_resume(tmp_path):
    out = tmp_path / "run"
    policy = "scripted:" + ",".join(LONG_SCRIPT)
    proc = subprocess.Popen(CLI + ["eval", "--suite", "smoke", "--policy", policy, "--trials", "6",
                                   "--workers", "2", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # A worker is busy once its first trial has rows.
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if any(p.read_text().count("\n") >= 2 for p in out.glob("episodes/*/*/*/*/steps.jsonl")):
            break
        time.sleep(0.05)
    workers = children(proc.pid)
    assert workers, "no worker processes"
    os.kill(proc.pid, signal.SIGTERM)                    # `docker stop`: the parent alone
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "resume with: showharness eval" in err and "Traceback" not in err
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and any(running(w) for w in workers):
        time.sleep(0.1)
    assert not any(running(w) for w in workers), "a worker outlived the stopped eval"


# -- 5. write failures: whole rows, checked frames, one clear error -----------------------

def _limit_file_size(limit: int):
    def apply():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of death
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))
    return apply


def _assert_stopped_cleanly(out, code, err):
    assert code == 2, err
    line = one_error_line(err)
    assert "could not write" in line and str(out) in line
    rows = rows_of(out)                                     # whole rows only
    meta = metadata_of(out)
    assert meta["status"] == "write_error" and meta["steps_recorded"] == len(rows)
    for row in rows:                                        # no row points at a missing frame
        for frame in row["frames"].values():
            assert cv2.imread(str(out / frame)) is not None, frame
    return rows, meta


def test_a_row_that_cannot_be_written_is_cut_back_off(tmp_path):
    """A real EFBIG in the middle of a row (RLIMIT_FSIZE), in a child process."""
    path = tmp_path / "log.jsonl"
    code = (
        "import sys\n"
        "from showharness_drake.durable import DurableLog, RecordingError\n"
        f"log = DurableLog({str(path)!r})\n"
        "try:\n"
        "    for i in range(100):\n"
        "        log.append({'i': i, 'pad': 'x' * 300})\n"
        "except RecordingError as e:\n"
        "    print(log.rows, e)\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            preexec_fn=_limit_file_size(4000), timeout=60)
    rows_written, message = result.stdout.split(" ", 1)
    assert "File too large" in message, result
    lines = path.read_text()
    assert lines.endswith("\n") and len(lines.splitlines()) == int(rows_written) > 5
    assert [strict_json(line)["i"] for line in lines.splitlines()] == list(range(int(rows_written)))


def test_sim_under_a_file_size_limit_stops_with_one_error(tmp_path):
    out = tmp_path / "ep"
    proc = subprocess.run(CLI + ["sim", "--policy", "scripted", "--tokens", *LONG_SCRIPT,
                                 "--out", str(out)], capture_output=True, text=True,
                          preexec_fn=_limit_file_size(40_000), timeout=300)
    rows, meta = _assert_stopped_cleanly(out, proc.returncode, proc.stderr)
    assert "File too large" in proc.stderr and 0 < len(rows) < len(LONG_SCRIPT)
    assert meta["video"] is None and "video.mp4" in meta["recording_errors"][0]


@pytest.fixture
def small_disk(tmp_path):
    mount = tmp_path / "disk"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=240k", "tmpfs", str(mount)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({done.stderr.strip()}); "
                    "test_sim_under_a_file_size_limit_stops_with_one_error covers write failures")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=True)


def test_sim_on_a_full_disk_stops_with_one_error(small_disk):
    out = small_disk / "ep"
    proc = subprocess.run(CLI + ["sim", "--policy", "scripted", "--tokens", *LONG_SCRIPT,
                                 "--out", str(out)], capture_output=True, text=True, timeout=300)
    rows, _ = _assert_stopped_cleanly(out, proc.returncode, proc.stderr)
    assert "No space left on device" in proc.stderr
    assert 0 < len(rows) < len(LONG_SCRIPT)


@pytest.mark.parametrize("workers", ["1", "2"])
def test_eval_on_a_full_disk_stops_with_one_error(small_disk, workers):
    out = small_disk / "run"
    proc = subprocess.run(CLI + ["eval", "--suite", "smoke", "--policy",
                                 "scripted:" + ",".join(LONG_SCRIPT), "--trials", "3",
                                 "--workers", workers, "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert line.startswith("error: could not write") and "No space left on device" in line
    assert "Traceback" not in proc.stderr
    results = (out / "results.jsonl").read_text() if (out / "results.jsonl").exists() else ""
    assert results == "" or results.endswith("\n")
    # The failed trial is no error row: resuming (with room) runs it again.
    assert all(strict_json(r)["reason"] != "error" for r in results.splitlines())


# -- also: file-system errors, options, strict JSON -------------------------------------

@pytest.fixture
def read_only_dir(tmp_path):
    """A folder writes to which fail: a read-only tmpfs (root ignores mode bits)."""
    folder = tmp_path / "ro"
    folder.mkdir()
    if os.geteuid() != 0:
        folder.chmod(0o555)
        yield folder
        folder.chmod(0o755)
        return
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(folder)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"root, and cannot mount a read-only tmpfs: {done.stderr.strip()}")
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], check=True)


@pytest.mark.parametrize("command", ["sim", "eval"])
def test_unwritable_out_and_cache_are_one_error_line(tmp_path, capsys, read_only_dir, command):
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    cases = [
        (["--out", str(a_file)], "--out"),
        (["--out", str(a_file / "below")], "--out"),
        (["--out", str(read_only_dir / "ep")], "read-only"),
        (["--out", str(tmp_path / ("n" * 300))], "File name too long"),
        (["--out", str(tmp_path / "ok"), "--cache", str(read_only_dir / "cache")], "--cache"),
    ]
    base = (["sim", "--policy", "scripted", "--tokens", "MV_UP"] if command == "sim"
            else ["eval", "--suite", "smoke", "--policy", "scripted:MV_UP", "--trials", "1"])
    for args, words in cases:
        assert main(base + args) == 2, args
        assert words in one_error_line(capsys.readouterr().err), args
    assert not (tmp_path / "ok").exists()


@pytest.mark.parametrize("args,words", [
    (["--policy", "oracle", "--tokens", "MV_UP"], "--tokens plays only with --policy scripted"),
    (["--seed", "-1"], "--seed"),
    (["--policy", "vlm", "--replay", "/nonexistent/cache"], "--replay"),
])
def test_sim_option_mistakes_are_one_error_line(tmp_path, capsys, args, words):
    assert main(["sim", "--out", str(tmp_path / "ep"), *args]) == 2
    assert words in one_error_line(capsys.readouterr().err)
    assert not (tmp_path / "ep").exists()


def test_eval_negative_seed_names_seed(tmp_path, capsys):
    assert main(["eval", "--suite", "smoke", "--seed", "-3", "--out", str(tmp_path / "ev")]) == 2
    assert "--seed" in one_error_line(capsys.readouterr().err)


@pytest.mark.parametrize("content,words", [(b"", "is empty"), (b"   \n", "is empty"),
                                           (bytes(range(256)), "not a YAML text file"),
                                           (b"a: 1\x00\n", "not a YAML text file")])
def test_empty_or_binary_scenario_files_are_named(tmp_path, content, words):
    path = tmp_path / "scenario.yaml"
    path.write_bytes(content)
    with pytest.raises(ConfigError) as e:
        load_scenario(path)
    assert str(path) in str(e.value) and words in str(e.value)


class _NaNReporter(ScriptedPolicy):
    """A policy whose notes hold a NaN and an infinity, as a model's answer may."""

    def decide(self, observation):
        decision = super().decide(observation)
        return type(decision)(decision.actions, decision.step, decision.reasoning,
                              info={"confidence": math.nan, "cost": math.inf})


def test_recorded_json_stays_strict(scenario, tmp_path):
    out = tmp_path / "ep"
    run_episode(prepare_trial(scenario, get_task("block_to_plate")), _NaNReporter(["MV_UP"]), out)
    rows = rows_of(out)                                 # strict: no bare NaN / Infinity
    assert rows[0]["info"] == {"confidence": None, "cost": None}
    metadata_of(out)
