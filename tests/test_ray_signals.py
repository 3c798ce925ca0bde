"""Stop signals to a real `showharness eval --engine ray` driver: SIGTERM and
SIGHUP stop the trials as Ctrl-C does (128 + N, not Ray's abort) and the run
resumes; a driver killed with SIGKILL takes the Ray it started along (every
process of it gone within seconds, found through /proc by the per-test
RAY_TMPDIR in its environment) and leaves a cluster it only joined
(--address) running. One trial at a time: Ray is heavy on 2 cores."""

import glob
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time

import pytest
import ray

from showharness_drake.data.episodes import read_metadata
from showharness_drake.eval import Cell, read_results, run_suite
from showharness_drake.eval.ray_engine import RayEngine
from showharness_drake.eval.ray_keeper import GRACE_S
from showharness_drake.paths import DEFAULT_SCENARIO

# 41 steps, ends with DONE: long enough that a trial seen under way is still
# running when the signal's stop flag reaches it, on an idle machine too.
SCRIPT = "scripted:" + ",".join(["MV_UP", "MV_DOWN"] * 20)
GONE_WITHIN_S = GRACE_S + 12


@pytest.fixture
def ray_tmp():
    """A short folder for a Ray the driver starts (its socket paths must stay short)."""
    path = tempfile.mkdtemp(prefix="shray", dir="/tmp")
    yield path
    shutil.rmtree(path, ignore_errors=True)


def _processes_of(ray_tmp: str) -> list[int]:
    """Live processes of the Ray whose RAY_TMPDIR is ray_tmp: each holds a log
    file of its session open (Ray points every process's output there), or
    has the variable in its environment (which Ray's process titles may
    overwrite, so it is not enough alone)."""
    mark = f"RAY_TMPDIR={ray_tmp}".encode()
    found = []
    for proc in glob.glob("/proc/[0-9]*"):
        pid = int(proc.split("/")[2])
        try:
            with open(f"{proc}/environ", "rb") as f:
                ours = mark in f.read().split(b"\0")
        except OSError:
            continue
        ours = ours or any(link.startswith(ray_tmp + "/") for link in _open_files(proc))
        if ours and _alive(pid):
            found.append(pid)
    return found


def _open_files(proc: str) -> list[str]:
    links = []
    for fd in glob.glob(f"{proc}/fd/*"):
        try:
            links.append(os.readlink(fd))
        except OSError:
            pass
    return links


def _driver(out, address, ray_tmp):
    cmd = [sys.executable, "-m", "showharness_drake.cli", "eval", "--suite", "smoke", "--policy",
           SCRIPT, "--trials", "2", "--workers", "1", "--seed", "3", "--out", str(out),
           "--engine", "ray", "--episode-transfer", "shared"]
    if address:
        cmd += ["--address", address]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, RAY_TMPDIR=ray_tmp), start_new_session=True)
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline and proc.poll() is None:
        steps = list(out.glob("episodes/*/*/*/trial_*/steps.jsonl"))
        if steps and steps[0].read_text().count("\n") >= 2:     # a trial is under way
            return proc
        time.sleep(0.05)
    proc.kill()
    raise AssertionError(f"no trial got going (exit {proc.poll()}): {proc.communicate()[1][-3000:]}")


def _wait_gone(pids, seconds):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        left = [p for p in pids if os.path.exists(f"/proc/{p}") and _alive(p)]
        if not left:
            return []
        time.sleep(0.2)
    return left


def _alive(pid) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rpartition(")")[2].split()[0] not in ("Z", "X")
    except OSError:
        return False


def _title(pid) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().split(b"\0")[0].decode(errors="replace")
    except OSError:
        return "?"


@pytest.mark.parametrize("own, signals", [
    (True, [signal.SIGTERM]),    # the Ray it started: Ray's own SIGTERM handler aborted it
    (False, [signal.SIGTERM]),   # --address: Ray's handler exited 15 before the trials stopped
    # a burst: SIGHUP first (and the lowest number, should they meet), 20 ms apart
    (False, [signal.SIGHUP, signal.SIGTERM, signal.SIGINT]),
], ids=["own-SIGTERM", "address-SIGTERM", "address-SIGHUP-TERM-INT"])
def test_sigterm_or_sighup_stops_a_ray_driver_as_ctrl_c_does(cluster, tmp_path, ray_tmp, own,
                                                            signals):
    out = tmp_path / "run"
    proc = _driver(out, None if own else cluster, ray_tmp)
    started = _processes_of(ray_tmp)
    for i, signum in enumerate(signals):        # the driver alone: `docker stop`, `kill`
        if i:
            time.sleep(0.02)
        os.kill(proc.pid, signum)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signals[0], err
    assert "resume with: showharness eval" in err and "interrupted:" in err, err
    for noise in ("Traceback", "Check failed", "SIGTERM received", "Aborted"):
        assert noise not in err, err
    [meta] = out.glob("episodes/*/*/*/trial_*/metadata.json")
    assert json.loads(meta.read_text())["status"] == "interrupted"     # the trial was stopped
    left = _wait_gone(started, GONE_WITHIN_S)
    assert not left, [(p, _title(p)) for p in left]      # own: ray.shutdown took the cluster
    kept = read_results(out / "results.jsonl") if (out / "results.jsonl").exists() else []
    rows = run_suite([Cell("block_to_plate")], [SCRIPT], trials=2, seed=3, workers=1, out=out,
                     scenario_path=DEFAULT_SCENARIO, progress=False,
                     engine=RayEngine(episode_transfer="shared"))     # on the module's cluster
    assert rows.ran == 2 - len(kept) and rows.reused == len(kept)
    assert sorted(r["trial"] for r in read_results(out / "results.jsonl")) == [0, 1]
    assert all(read_metadata(out / r["episode"])["status"]
               == "finished" for r in rows)


def test_a_killed_driver_takes_the_ray_it_started_and_spares_one_it_joined(cluster, tmp_path,
                                                                           ray_tmp):
    proc = _driver(tmp_path / "own", None, ray_tmp)
    started = _processes_of(ray_tmp)
    titles = {_title(p) for p in started}
    # the driver's Ray: GCS, raylet, the raylet's agents, a worker in a trial
    assert len(started) >= 5 and "ray::showharness_trial" in titles, titles
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=30)
    left = _wait_gone(_processes_of(ray_tmp), GONE_WITHIN_S)
    assert not left, [(p, _title(p)) for p in left]

    joined_tmp = tempfile.mkdtemp(prefix="shray", dir="/tmp")
    try:
        proc = _driver(tmp_path / "joined", cluster, joined_tmp)
        os.kill(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=30)
    finally:
        shutil.rmtree(joined_tmp, ignore_errors=True)
    assert ray.get(ray.remote(lambda: "still here").remote(), timeout=60) == "still here"


def _stop_at_every_line_of_the_record():
    """A Ray task (nested, so that Ray sends it by value to a worker, which
    cannot import the tests)."""
    def task(out: str, poll_s: float) -> dict:
        """On a Ray worker: run_trial_task (its real stop watcher and the run's
        stop-flag actor) around a recorder episode, once for each line of the
        held parts of the record (a row, a video frame's encode and mux, the
        folder's close), the flag set from that line. A line tracer sets it and
        waits until the watcher has interrupted the main thread, so the stop
        lands exactly there. Each case's folder: its status, rows, count, video."""
        import inspect
        import signal as signals
        import threading as threads

        import ray as ray_here
        import numpy as np

        from showharness_drake import durable, video
        from showharness_drake.data import recorder as rec
        from showharness_drake.eval import ray_engine
        from showharness_drake.records import EpisodeOutcome, StepRecord

        class Flag(ray_engine.StopFlag):
            def clear(self) -> None:
                self._set = False

        flag = ray_here.remote(num_cpus=0)(Flag).remote()

        def stop_here():
            ray_here.get(flag.set.remote())
            for thread in threads.enumerate():
                if thread.name == "showharness-stop-watcher":
                    thread.join(10)
            for _ in range(10):          # the interrupt is raised at the next bytecodes
                time.sleep(0.005)

        def tracer_for(filename, line, nth):
            seen = [0]

            def local(frame, event, arg):
                if event == "line" and frame.f_lineno == line:
                    seen[0] += 1
                    if seen[0] == nth:
                        sys.settrace(None)
                        stopped.append(True)
                        stop_here()
                return local
            return lambda frame, event, arg: local if frame.f_code.co_filename == filename else None

        def episode(folder, filename, line, nth):
            recorder = rec.EpisodeRecorder(folder, {"task": "t"}, views=["a", "b"])
            try:
                sys.settrace(tracer_for(filename, line, nth))
                for step in range(4):
                    frames = {v: np.full((48, 64, 3), 20 + 25 * step, np.uint8) for v in "ab"}
                    record = StepRecord(step, "MV_UP", "move", 0.02, "policy", 0.0, (0,) * 6, 0.08, 0.0)
                    recorder.on_decision(record, frames)
                    recorder.on_step_end(record)
                recorder.on_episode_end(EpisodeOutcome("done", False, 4, 1.0), frames)
                recorder.close({"success": False})
                return "row", None, None
            except KeyboardInterrupt as stop:      # as EpisodeSession closes a stopped episode
                try:
                    recorder.close({"success": False, "detail": str(stop)}, status="interrupted")
                except durable.RecordingError as e:
                    return "write_error", e.path, e.reason    # as _run_trial_here returns it
                raise
            except durable.RecordingError as e:
                return "write_error", e.path, e.reason
            finally:
                sys.settrace(None)

        targets = []
        for function, nths in ((video.VideoEncoder.add, (1, 3)), (durable.DurableLog.append, (1, 3)),
                               (rec.EpisodeRecorder.close, (1,))):
            lines, start = inspect.getsourcelines(function)
            targets += [(function.__code__.co_filename, start + i, nth)
                        for i in range(1, len(lines)) for nth in nths]
        run_trial, poll = ray_engine._run_trial_here, ray_engine.STOP_POLL_S
        ray_engine.STOP_POLL_S = poll_s
        cases = []
        try:
            for index, (filename, line, nth) in enumerate(targets):
                folder = f"{out}/{index}"
                ray_engine._run_trial_here = lambda *args: episode(folder, filename, line, nth)
                stopped = []
                returned = ray_engine.run_trial_task(None, "", None, out, "shared", out, "", flag)
                ray_here.get(flag.clear.remote())
                meta = json.loads(open(f"{folder}/metadata.json").read())
                with open(f"{folder}/steps.jsonl") as f:
                    rows = len(f.read().splitlines())
                if not stopped:
                    continue              # a line this episode never runs (a failure's)
                cases.append({"where": f"{os.path.basename(filename)}:{line}", "nth": nth,
                              "returned": list(returned), "status": meta["status"], "rows": rows,
                              "steps_recorded": meta.get("steps_recorded"), "video": meta.get("video"),
                              "errors": meta.get("recording_errors")})
        finally:
            ray_engine._run_trial_here, ray_engine.STOP_POLL_S = run_trial, poll
            ray_here.kill(flag)
        return {"default_handler": signals.getsignal(signals.SIGINT) is signals.default_int_handler,
                "cases": cases}

    return task


def test_a_stop_landing_inside_a_row_a_video_frame_or_the_close_leaves_the_folder_whole(
        cluster, tmp_path):
    """The Ray engine stops a trial with _thread.interrupt_main() (its watcher
    thread), which Python's default SIGINT handler on a Ray worker raised at
    once: inside the video's mux the muxer then refused the next frame
    (`write_error`), inside close() the folder stayed `running`, inside a row
    `steps_recorded` missed it. The interrupt must wait for those blocks."""
    report = ray.get(ray.remote(num_cpus=1)(_stop_at_every_line_of_the_record()).remote(
        str(tmp_path), 0.01), timeout=600)
    assert report["default_handler"]         # what a Ray worker's trial runs under
    cases = report["cases"]
    assert len(cases) > 40
    for case in cases:
        assert case["returned"] == ["interrupted"], case      # the watcher's stop, not an error
        assert case["status"] in ("interrupted", "finished") and case["errors"] is None, case
        assert case["steps_recorded"] == case["rows"], case
        assert case["video"] == "video.mp4", case
    assert sum(c["status"] == "interrupted" for c in cases) > 20
