"""Stop signals that come in bursts: a double Ctrl-C, `docker stop` after a
Ctrl-C, a terminal closed while the run stops. Only the first signal stops
the run; the ones after it, of any kind, 0 to 300 ms later, wait for the
cleanup (the episode folder closed as interrupted with a playable video, the
eval's workers stopped and its rows kept) and the exit status is the first
signal's. Each case is a real `showharness` process and real os.kill."""

import os
import signal
import subprocess
import sys
import time

import cv2
import pytest
from process_helpers import children, running

from showharness_drake import interrupts
from showharness_drake.data.episodes import read_metadata

CLI = [sys.executable, "-m", "showharness_drake.cli"]
LONG_SCRIPT = ["MV_UP", "MV_DOWN"] * 20
INT, TERM, HUP = signal.SIGINT, signal.SIGTERM, signal.SIGHUP


def _burst(pid: int, signals, gap_ms: float, group: bool = False) -> None:
    send = os.killpg if group else os.kill
    for i, signum in enumerate(signals):
        if i and gap_ms:
            time.sleep(gap_ms / 1000)
        send(pid, signum)


def _first_of(signals, code, err) -> signal.Signals:
    """The signal the run stopped for, from its exit status: the burst's first,
    or, when several came before Python could look (the main thread in native
    code), the lowest-numbered of those: CPython runs pending handlers in
    signal-number order."""
    assert code - 128 in signals, (code, err)
    return signal.Signals(code - 128)


def _wait_for(predicate, proc, seconds=180, what="the run to get going"):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and proc.poll() is None:
        if predicate():
            return
        time.sleep(0.02)
    proc.kill()
    raise AssertionError(f"timed out waiting for {what} (exit {proc.poll()}): "
                         f"{proc.communicate()[1][-2000:]}")


def _rows(path) -> int:
    try:
        text = path.read_text()
    except OSError:
        return 0
    assert text == "" or text.endswith("\n"), f"{path} ends inside a row"
    return text.count("\n")


def _assert_closed(folder, statuses=("interrupted",)):
    """The episode folder is whole: its status, one count for its rows, a video with an index."""
    meta = read_metadata(folder)
    assert meta["status"] in statuses, meta
    assert meta["steps_recorded"] == _rows(folder / "steps.jsonl"), meta
    assert meta["video"] == "video.mp4", meta
    assert cv2.VideoCapture(str(folder / "video.mp4")).read()[0], "the video is unplayable"
    return meta


@pytest.mark.parametrize("signals, gap_ms", [
    ((INT, INT), 0),
    ((INT, TERM), 1),
    ((TERM, INT, HUP), 5),
    ((INT, TERM, INT), 20),
    ((HUP, TERM, INT), 50),
    ((INT, INT, TERM), 300),
], ids=lambda v: "-".join(signal.Signals(s).name for s in v) if isinstance(v, tuple) else f"{v}ms")
def test_sim_cleanup_outlives_a_burst_of_stop_signals(tmp_path, signals, gap_ms):
    out = tmp_path / "ep"
    proc = subprocess.Popen(CLI + ["sim", "--policy", "scripted", "--tokens", *LONG_SCRIPT,
                                   "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for(lambda: _rows(out / "steps.jsonl") >= 2, proc)
    _burst(proc.pid, signals, gap_ms)
    _, err = proc.communicate(timeout=90)
    first = _first_of(signals, proc.returncode, err)
    assert "Traceback" not in err and f"interrupted (stopped by {first.name})" in err, err
    meta = _assert_closed(out)
    assert first.name in meta["result"]["detail"]
    assert 2 <= meta["steps_recorded"] < len(LONG_SCRIPT)


def test_sim_stopped_while_it_writes_its_end_keeps_a_whole_folder(tmp_path):
    """The burst lands as the episode finishes (its last video frame, the
    index, metadata.json): the folder is whole, finished or interrupted."""
    out = tmp_path / "ep"
    proc = subprocess.Popen(CLI + ["sim", "--policy", "scripted", "--tokens", "MV_UP", "DONE",
                                   "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for(lambda: any(out.glob("frames/*/final.png")), proc)
    _burst(proc.pid, (INT, TERM), 1)
    _, err = proc.communicate(timeout=90)
    assert proc.returncode in (0, 1, 130), err        # 0/1: it was done before the signal
    assert "Traceback" not in err, err
    _assert_closed(out, ("finished", "interrupted"))


@pytest.mark.parametrize("signals, gap_ms, group", [
    ((INT, TERM), 0, True),             # Ctrl-C, then `docker stop`: the workers get both
    ((TERM, INT, HUP), 20, False),      # to the parent alone, which stops its pool
], ids=["INT-TERM-0ms-group", "TERM-INT-HUP-20ms-parent"])
def test_eval_pool_stops_whole_after_a_burst(tmp_path, signals, gap_ms, group):
    out = tmp_path / "run"
    policy = "scripted:" + ",".join(LONG_SCRIPT)
    proc = subprocess.Popen(CLI + ["eval", "--suite", "smoke", "--policy", policy, "--trials", "2",
                                   "--workers", "2", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    steps = lambda: list(out.glob("episodes/*/*/*/*/steps.jsonl"))
    _wait_for(lambda: len(steps()) == 2 and all(_rows(p) >= 1 for p in steps()), proc)
    workers = children(proc.pid)
    assert len(workers) >= 2, workers
    _burst(proc.pid, signals, gap_ms, group)
    _, err = proc.communicate(timeout=90)
    _first_of(signals, proc.returncode, err)
    assert "resume with: showharness eval" in err and "Traceback" not in err, err
    assert "interrupted: 0 of 2 trials are finished" in err, err
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and any(running(w) for w in workers):
        time.sleep(0.1)
    assert not any(running(w) for w in workers), "a worker outlived the stopped eval"
    assert _rows(out / "results.jsonl") == 0
    for path in steps():                   # each worker closed its trial's folder
        _assert_closed(path.parent)


def test_dataset_collect_exits_with_the_signal_it_got(tmp_path):
    """collect's own message, the status of the first signal of the burst
    (the trial runs in the process itself: --workers 1)."""
    out = tmp_path / "data"
    proc = subprocess.Popen(CLI + ["dataset", "collect", "--policy", "scripted:" + ",".join(
        LONG_SCRIPT), "--episodes", "2", "--keep-failed", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    steps = lambda: list(out.glob("episodes/*/*/*/*/steps.jsonl"))
    _wait_for(lambda: steps() and _rows(steps()[0]) >= 2, proc)
    _burst(proc.pid, (TERM, HUP), 5)
    _, err = proc.communicate(timeout=90)
    _first_of((TERM, HUP), proc.returncode, err)    # not 130 whatever the signal
    assert "collect resumes with the same command" in err and "Traceback" not in err, err
    [path] = steps()
    _assert_closed(path.parent)


@pytest.mark.parametrize("hard_exit", [True, False], ids=["sim-or-eval", "rig-command"])
def test_a_stop_signal_long_after_the_first_ends_a_hung_cleanup(hard_exit):
    """The way out of a cleanup that hangs: a stop signal FORCE_AFTER_S after
    the first exits at once; one inside a held() block still waits for it,
    and a command that drives a rig (gumi, run) has no such way out."""
    script = (
        "import time\n"
        "from showharness_drake import interrupts\n"
        f"with interrupts.stop_signals_interrupt(hard_exit={hard_exit}):\n"
        "    try:\n"
        "        print('ready', flush=True); time.sleep(60)\n"
        "    except KeyboardInterrupt:\n"
        "        with interrupts.held():\n"
        f"            time.sleep({interrupts.FORCE_AFTER_S} + 1.0)\n"
        "        print('held block done', flush=True)\n"
        "        time.sleep(60)                       # the hung part\n")
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline() == "ready\n"
        started = time.monotonic()
        os.kill(proc.pid, signal.SIGINT)
        time.sleep(interrupts.FORCE_AFTER_S + 0.3)
        os.kill(proc.pid, signal.SIGTERM)          # late, but inside the held block: waits
        assert proc.stdout.readline() == "held block done\n"
        os.kill(proc.pid, signal.SIGTERM)          # now it ends at once, if it may
        if not hard_exit:
            with pytest.raises(subprocess.TimeoutExpired):
                proc.wait(timeout=1.5)
            return
        _, err = proc.communicate(timeout=10)
        assert proc.returncode == 128 + signal.SIGTERM, err
        assert "exiting now" in err and time.monotonic() - started < 10
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
