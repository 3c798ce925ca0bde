"""The Ray engine on a real local Ray cluster (2 CPUs): the same rows as the
local engine in both episode-transfer modes, a killed worker's trial rerun
once, Ctrl-C then resume, and the command line's engine options."""

import glob
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
import ray

from showharness_drake.cli import main
from showharness_drake.data.episodes import read_metadata
from showharness_drake.eval import Cell, read_results, run_suite
from showharness_drake.eval.ray_engine import STAGING, TASK_NAME, TRIAL_TMP_PREFIX, RayEngine
from showharness_drake.paths import DEFAULT_SCENARIO

CELLS = [Cell("block_to_plate")]
LONG_SCRIPT = "scripted:" + ",".join(["MV_UP", "MV_DOWN"] * 5)   # 11 steps, ends with DONE


def _trial_processes() -> list[int]:
    """The workers of this test's Ray (started under this process) running a
    trial now: Ray titles a busy worker ray::<task>."""
    pids = []
    for path in glob.glob("/proc/[0-9]*/cmdline"):
        try:
            with open(path, "rb") as f:
                title = f.read().split(b"\0")[0].decode(errors="replace").strip()
            if title == f"ray::{TASK_NAME}":
                pid = int(path.split("/")[2])
                if _descends_from_us(pid):
                    pids.append(pid)
        except (OSError, ValueError):
            continue
    return pids


def _descends_from_us(pid: int) -> bool:
    while pid > 1:
        with open(f"/proc/{pid}/stat") as f:
            pid = int(f.read().rpartition(")")[2].split()[1])    # the parent's pid
        if pid == os.getpid():
            return True
    return False


def _same(row):
    return {k: v for k, v in row.items() if k != "wall_time"}


def _run(out, policy, trials, engine=None, workers=None):
    return run_suite(CELLS, [policy], trials=trials, seed=3, workers=workers, out=out,
                     scenario_path=DEFAULT_SCENARIO, progress=False, engine=engine)


def test_ray_gives_the_local_rows_in_both_episode_modes(cluster, tmp_path):
    local = _run(tmp_path / "local", "oracle", 2, workers=1)
    assert all(r["success"] for r in local)
    for transfer in ("archive", "shared"):
        out = tmp_path / transfer
        rows = _run(out, "oracle", 2, engine=RayEngine(episode_transfer=transfer))
        assert rows.workers == 2                          # the cluster's CPUs
        assert [_same(r) for r in rows] == [_same(r) for r in local]
        # results.jsonl holds the rows in the order they finished.
        written = sorted(read_results(out / "results.jsonl"), key=lambda r: r["trial"])
        assert [_same(r) for r in written] == [_same(r) for r in local]
        for row, local_row in zip(rows, local):
            folder, local_folder = out / row["episode"], tmp_path / "local" / row["episode"]
            files = sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*"))
            assert files == sorted(p.relative_to(local_folder).as_posix()
                                   for p in local_folder.rglob("*"))
            meta = read_metadata(folder)
            assert meta["status"] == "finished" and meta["seed"] == row["seed"]
            # In archive mode too it names where the folder lives, not the worker's temp folder.
            assert meta["result"]["out_dir"] == str(folder.resolve())
        assert not (out / STAGING).exists()
        invocation = json.loads((out / "run.json").read_text())["invocations"][-1]
        assert (invocation["engine"], invocation["episode_transfer"]) == ("ray", transfer)


def test_ray_trials_run_with_the_scenario_text(cluster, tmp_path):
    """--scenario-text reaches the Ray workers as it reaches local ones."""
    rows = run_suite(CELLS, ["scripted:MV_UP,MV_UP,MV_UP"], trials=2, seed=3, workers=None,
                     out=tmp_path / "ray", scenario_path=DEFAULT_SCENARIO, progress=False,
                     engine=RayEngine(), scenario_text="{decision: {max_steps: 1}}")
    assert len(rows) == 2 and all(r["steps"] == 1 and r["reason"] == "step_cap" for r in rows)


@pytest.mark.parametrize("transfer", ["shared", "archive"])
def test_a_trial_on_a_killed_worker_is_rerun_never_duplicated(cluster, tmp_path, transfer):
    out = tmp_path / "run"
    # Where a trial records while it runs: --out itself, or the worker's temporary folder.
    recording = out if transfer == "shared" else Path(tempfile.gettempdir()) / f"{TRIAL_TMP_PREFIX}*"
    killed = []

    def kill_one_mid_trial():
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            # A trial is under way once its episode folder exists.
            started = glob.glob(str(recording / "episodes/*/*/*/trial_*/steps.jsonl"))
            pids = _trial_processes()
            if started and pids:
                os.kill(pids[0], signal.SIGKILL)
                killed.append(pids[0])
                return
            time.sleep(0.02)

    killer = threading.Thread(target=kill_one_mid_trial)
    killer.start()
    rows = _run(out, LONG_SCRIPT, 4, engine=RayEngine(episode_transfer=transfer))
    killer.join()
    assert killed, "no trial process was found to kill"
    written = read_results(out / "results.jsonl")
    assert len(written) == 4
    assert sorted(r["trial"] for r in written) == [0, 1, 2, 3]
    assert all(r["reason"] == "done" and r["steps"] == 11 for r in rows), rows
    for r in rows:   # the killed attempt's partial folder was replaced by the rerun's
        assert read_metadata(out / r["episode"])["status"] == "finished"
    # The killed worker's temporary folder went with the next trial on the node.
    assert not glob.glob(str(Path(tempfile.gettempdir()) / f"{TRIAL_TMP_PREFIX}{killed[0]}-*"))


def _a_trial_has_just_begun(recording: list[Path]) -> bool:
    for folder in recording:
        for steps in folder.glob("episodes/*/*/*/trial_*/steps.jsonl"):
            try:
                if 1 <= steps.read_text().count("\n") <= 3:
                    return True
            except OSError:
                continue
    return False


def _recording_folders(out: Path, transfer: str) -> list[Path]:
    """Where this test's trials record while they run: --out itself, or the
    temporary folders of this test's trial processes."""
    if transfer == "shared":
        return [out]
    return [Path(p) for pid in _trial_processes()
            for p in glob.glob(str(Path(tempfile.gettempdir()) / f"{TRIAL_TMP_PREFIX}{pid}-*"))]


@contextmanager
def _frozen(pids):
    """The processes stopped (SIGSTOP) until the block ends."""
    for pid in pids:
        os.kill(pid, signal.SIGSTOP)
    try:
        yield
    finally:
        for pid in pids:
            try:
                os.kill(pid, signal.SIGCONT)
            except ProcessLookupError:
                pass


@pytest.mark.parametrize("transfer", ["archive", "shared"])
def test_ctrl_c_stops_the_trials_and_the_run_resumes(cluster, tmp_path, transfer):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "showharness_drake.cli", "eval", "--suite", "smoke", "--policy",
           LONG_SCRIPT, "--trials", "4", "--seed", "3", "--out", str(out), "--engine", "ray",
           "--address", cluster, "--episode-transfer", transfer]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    err_lines, stop_set = [], threading.Event()

    def read_err():
        for line in proc.stderr:
            err_lines.append(line)
            if "trial(s) to close their episodes" in line:     # the stop flag is set
                stop_set.set()
    reader = threading.Thread(target=read_err, daemon=True)
    reader.start()
    results = out / "results.jsonl"
    deadline = time.monotonic() + 180      # a loaded machine starts Ray's workers slowly
    while time.monotonic() < deadline and proc.poll() is None:
        # A row is written and a trial is early in its 11 steps: the stop must cut that one short.
        if (results.exists() and results.read_text().count("\n") >= 1
                and _a_trial_has_just_begun(_recording_folders(out, transfer))):
            break
        time.sleep(0.05)
    # The trials stand still until the driver has set the stop flag, however
    # long a loaded machine makes it take: the stop lands in a running trial.
    with _frozen(_trial_processes()):
        os.killpg(proc.pid, signal.SIGINT)       # what a terminal's Ctrl-C does
        stop_set.wait(60)
    proc.wait(timeout=60)
    reader.join(timeout=10)
    err = "".join(err_lines)
    assert proc.returncode == 130, err
    assert "interrupted:" in err and "--engine ray --address" in err and "Traceback" not in err
    kept = read_results(results)
    assert 1 <= len(kept) < 4
    deadline = time.monotonic() + 30         # the outstanding trials were stopped
    while _trial_processes() and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _trial_processes()
    if transfer == "shared":   # recorded under --out: a trial cut short closed its folder so
        statuses = [json.loads(m.read_text())["status"]
                    for m in out.glob("episodes/*/*/*/trial_*/metadata.json")]
        assert "interrupted" in statuses, statuses
    rows = _run(out, LONG_SCRIPT, 4, engine=RayEngine())
    assert rows.ran == 4 - len(kept) and rows.reused == len(kept)
    written = read_results(results)
    assert sorted(r["trial"] for r in written) == [0, 1, 2, 3]
    for r in rows:
        assert read_metadata(out / r["episode"])["status"] == "finished"


def test_ctrl_c_during_a_model_call_stops_the_trial_when_the_call_returns(cluster, tmp_path):
    """A trial waiting on its model is stopped once the answer is in: the
    driver says it waits, the folder closes as interrupted, no row is kept."""
    from fake_providers import FakeOpenAIServer
    asked, slow_s = threading.Event(), 4.0

    def answer(request):
        if asked.is_set() or len(calls) == 2:     # the third call answers late
            asked.set()
            time.sleep(slow_s)
        calls.append(1)
        return '{"decision":"MV_UP","reasoning":"up"}'

    calls: list = []
    out = tmp_path / "run"
    with FakeOpenAIServer(answer) as server:
        profile = tmp_path / "local.yaml"
        profile.write_text(f"provider: openai\nbase_url: {server.base_url}\nmodel: local-test\n"
                           "api_key_env: null\n")
        proc = subprocess.Popen(
            [sys.executable, "-m", "showharness_drake.cli", "eval", "--suite", "smoke", "--policy",
             f"vlm:{profile}", "--plugins", "none", "--trials", "1", "--out", str(out),
             "--engine", "ray", "--address", cluster, "--episode-transfer", "shared"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
        assert asked.wait(180), proc.communicate(timeout=30)     # a loaded machine starts slowly
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "waiting for 1 trial(s) to close their episodes" in err and "Traceback" not in err
    assert not (out / "results.jsonl").exists() or not read_results(out / "results.jsonl")
    [meta] = out.glob("episodes/*/*/*/trial_*/metadata.json")
    assert json.loads(meta.read_text())["status"] == "interrupted"


@pytest.mark.parametrize("args,message", [
    (["--address", "auto"], "--address names a Ray cluster: it needs --engine ray"),
    (["--episode-transfer", "shared"], "--episode-transfer applies to --engine ray only"),
    (["--engine", "ray", "--address", "127.0.0.1:1"], "--address 127.0.0.1:1: nothing answers"),
])
def test_cli_engine_options_are_checked(args, message, tmp_path, capsys):
    assert main(["eval", "--suite", "smoke", "--trials", "1", "--out", str(tmp_path / "r"),
                 *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err
    assert not (tmp_path / "r" / "results.jsonl").exists()


def test_dataset_collect_on_ray(cluster, tmp_path, capsys):
    out = tmp_path / "data"
    assert main(["dataset", "collect", "--policy", "oracle", "--episodes", "2", "--seed", "3",
                 "--out", str(out), "--engine", "ray"]) == 0
    assert "2 successful; 2 episode folders" in capsys.readouterr().out
    assert len(list((out / "episodes").glob("oracle/block_to_plate/default/trial_*"))) == 2
    invocation = json.loads((out / "run.json").read_text())["invocations"][-1]
    assert (invocation["engine"], invocation["episode_transfer"]) == ("ray", "archive")


def test_the_endpoint_cap_holds_across_the_machines_of_a_ray_cluster(cluster, tmp_path):
    """Two Ray tasks stand for two machines: each its own flock folder, so only
    the run's ledger can hold them to one call at a time per endpoint."""
    from fake_providers import FakeOpenAIServer
    from test_endpoints import Gauge

    from showharness_drake.agent.backends.cluster_slots import start_ledger

    def a_machine(urls, slots, ledger, tag):
        import threading
        from showharness_drake.agent.backends import BackendProfile, ModelRequest, make_backend
        from showharness_drake.agent.backends.cluster_slots import LEDGER_ENV
        from showharness_drake.agent.backends.endpoints import SLOT_DIR_ENV
        before = {k: os.environ.get(k) for k in (SLOT_DIR_ENV, LEDGER_ENV)}
        os.environ[SLOT_DIR_ENV], os.environ[LEDGER_ENV] = slots, ledger
        try:
            profile = BackendProfile(provider="vllm", model="m", base_url=urls,
                                     max_concurrent_calls=1, effort=None)

            def work(i):
                with make_backend(profile) as backend:
                    for k in range(3):
                        backend.complete(ModelRequest(role="controller", prompt=f"{tag}{i}.{k}"))
            threads = [threading.Thread(target=work, args=(i,)) for i in range(3)]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
        finally:                         # the worker process serves later tests
            for k, v in before.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        return tag

    gauges = Gauge(), Gauge()
    servers = [FakeOpenAIServer(g) for g in gauges]
    name, ledger = start_ledger(ray)
    try:
        urls = ",".join(s.base_url for s in servers)
        machine = ray.remote(num_cpus=1, max_retries=0)(a_machine)
        refs = [machine.remote(urls, str(tmp_path / f"slots{n}"), name, f"m{n}-") for n in range(2)]
        assert sorted(ray.get(refs, timeout=120)) == ["m0-", "m1-"]
        assert sum(s.request_count for s in servers) == 18
        assert [g.most for g in gauges] == [1, 1]      # six threads on two machines, one call each
        assert all(ray.get(ledger.in_use.remote(s.base_url)) == 0 for s in servers)
    finally:
        ray.kill(ledger)
        for s in servers:
            s.close()


def test_a_worker_killed_in_a_call_gives_its_slot_back_after_one_lease(cluster):
    from showharness_drake.agent.backends.cluster_slots import start_ledger

    lease = 4.0

    def hold_then_die(ledger):
        from showharness_drake.agent.backends.cluster_slots import LEASE_ENV, LEDGER_ENV, cluster_slots
        os.environ[LEDGER_ENV], os.environ[LEASE_ENV] = ledger, str(lease)
        slot = cluster_slots().try_slot("http://gpu1:8000/v1", 1)
        assert slot is not None
        time.sleep(lease + 1.0)          # renewed past its first lease
        os._exit(1)                      # killed in the middle of the call

    name, ledger = start_ledger(ray)
    try:
        with pytest.raises(ray.exceptions.RayError):
            ray.get(ray.remote(num_cpus=1, max_retries=0)(hold_then_die).remote(name), timeout=60)
        died = time.monotonic()
        assert ray.get(ledger.in_use.remote("http://gpu1:8000/v1")) == 1     # still leased
        while ray.get(ledger.in_use.remote("http://gpu1:8000/v1")) and time.monotonic() < died + lease + 2:
            time.sleep(0.1)
        assert ray.get(ledger.acquire.remote("http://gpu1:8000/v1", 1, "driver", 10.0)) == 0
    finally:
        ray.kill(ledger)


def test_ray_is_imported_only_for_the_ray_engine():
    code = """
import sys
from showharness_drake.cli import build_parser
from showharness_drake.eval.runner import make_engine
make_engine("local")
assert "ray" not in sys.modules, "the local engine imported ray"
sys.modules["ray"] = None                     # as if the scale extra were not installed
from showharness_drake.eval import EvalError
try:
    make_engine("ray").start()
except EvalError as e:
    print(e)
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "pip install 'showharness-drake[scale]'" in done.stdout
