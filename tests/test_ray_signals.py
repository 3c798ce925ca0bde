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
