"""The Ray engine: each trial one Ray task (num_cpus=1) on a cluster.

The driver (the process running run_suite) submits at most `workers` trials at
a time, collects each row as its task finishes and hands it to on_row: it stays
the only writer of results.jsonl and run.json. A Ray worker process keeps the
scenarios it loaded for the tasks that follow, as a local worker does.

A trial whose worker process or node dies is rerun by Ray (max_retries); a
task yields one result however often it ran, so a row is never written twice.
Past the retries the trial gets an error row (error_kind worker_died), which
--retry-errors runs again.

Ctrl-C (any stop of the driver's loop) sets the run's stop flag (an actor)
instead of ray.cancel (why: docs/scale.md, "The progress line, Ctrl-C, lost
nodes"); each trial's watcher thread sees it within STOP_POLL_S and
interrupts the trial's main thread, the trial closes its episode as
interrupted and its task returns normally. Only a trial still running
STOP_WAIT_S later is force-cancelled.

SIGTERM and SIGHUP take Ctrl-C's path too: ray.init's own SIGTERM handler is
replaced again by the command's (_stop_signals_kept). A Ray this driver
started goes with the driver, even one killed with SIGKILL (ray_keeper.py);
a cluster joined with --address is left alone.

A model endpoint's max_concurrent_calls holds across the whole cluster: the
driver starts a ledger actor for the run (agent/backends/cluster_slots.py)
and every trial takes its endpoint slots from it.

Episode folders travel one of two ways (--episode-transfer):

    archive   the trial records into a temporary folder on its worker and
              returns it as tar bytes with the row; the driver unpacks it under
              --out. Needs no shared filesystem (the default).
    shared    the trial records straight into --out, which must be the same
              path on every node (NFS, a cluster filesystem).

Ray is the optional `scale` extra, imported only when this engine starts.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import shutil
import signal
import socket
import sys
import tarfile
import tempfile
import threading
import time
import uuid
from pathlib import Path

from showharness_drake import interrupts
from showharness_drake.durable import RecordingError
from showharness_drake.extras import install_hint
from showharness_drake.data.recorder import moved_episode
import showharness_drake.eval.ray_keeper as ray_keeper
from showharness_drake.eval.engines import Engine
from showharness_drake.eval.errors import EvalError, EvalRuntimeError
from showharness_drake.eval.trials import Scenarios, died_row, run_trial
from showharness_drake.paths import DIAGRAMS_DIR, resolve_scenario

EPISODE_TRANSFERS = ("archive", "shared")
DEFAULT_TRANSFER = "archive"
# How often Ray reruns a trial whose worker process or node died.
TASK_RETRIES = 3
# How long the driver waits for a result before it redraws the progress line.
POLL_S = 0.5
# Where the driver unpacks archives before moving them into place (under --out).
STAGING = ".incoming"
TASK_NAME = "showharness_trial"
CONNECT_CHECK_S = 5.0
# How often a trial looks at the run's stop flag, and how long the driver waits
# for its stopped trials to close their episodes before it force-cancels them.
STOP_POLL_S = 0.2
STOP_WAIT_S = 30.0
STOP_NOTICE_S = 2.0      # a wait longer than this is said on stderr
INTERRUPTED = "interrupted"      # what a stopped trial's task returns


def _import_ray():
    try:
        import ray
    except ImportError:
        raise EvalError("--engine ray needs Ray, which is not installed: "
                        + install_hint("scale")) from None
    return ray


# -- on the worker -----------------------------------------------------------------------

_SCENARIOS: dict = {}     # scenario -> trials.Scenarios, kept for this process's next tasks


def _scenarios(scenario: str, scenario_text: str = ""):
    """The process's scenarios; `scenario` as _portable_scenario wrote it."""
    if (scenario, scenario_text) not in _SCENARIOS:
        _SCENARIOS[scenario, scenario_text] = Scenarios(resolve_scenario(scenario), scenario_text)
    return _SCENARIOS[scenario, scenario_text]


def _portable_scenario(path) -> str:
    """A packaged scenario by its file name, which each node resolves to its own
    installed copy; any other by its absolute path, which must exist on every node."""
    path = Path(path).resolve()
    return path.name if path.parent == DIAGRAMS_DIR.resolve() else str(path)


TRIAL_TMP_PREFIX = "showharness-trial-"


def _remove_orphaned_trial_folders() -> None:
    """Delete the temporary trial folders of worker processes that no longer
    exist on this node (killed mid-trial, or by a driver that went away)."""
    for folder in Path(tempfile.gettempdir()).glob(f"{TRIAL_TMP_PREFIX}*-*"):
        pid = folder.name[len(TRIAL_TMP_PREFIX):].split("-")[0]
        if not pid.isdigit():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            shutil.rmtree(folder, ignore_errors=True)
        except PermissionError:
            pass                    # alive, another user's


def _pack(folder: Path) -> bytes | None:
    if not folder.is_dir():
        return None
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w") as tar:
        tar.add(folder, arcname=".")
    return buffer.getvalue()


class StopFlag:
    """The run's stop flag (the actor's state): set once by the driver, read by the trials."""

    def __init__(self):
        self._set = False

    def set(self) -> None:
        self._set = True

    def is_set(self) -> bool:
        return self._set


def _start_stop_flag(ray):
    """The driver's side: the run's stop flag, on the driver's node (as the ledger)."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy
    here = NodeAffinitySchedulingStrategy(ray.get_runtime_context().get_node_id(), soft=False)
    return ray.remote(num_cpus=0, max_restarts=0)(StopFlag).options(
        scheduling_strategy=here).remote()


class _StopWatcher:
    """A thread that interrupts this process's main thread (the trial's) once
    the run's stop flag is set, until stop() is called."""

    def __init__(self, flag):
        self.fired = False
        self._flag = flag
        self._lock = threading.Lock()
        self._stopped = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="showharness-stop-watcher",
                                        daemon=True)
        self._thread.start()

    def _watch(self) -> None:
        import _thread

        import ray
        while not self._stopped.wait(STOP_POLL_S):
            try:
                if not ray.get(self._flag.is_set.remote(), timeout=STOP_WAIT_S):
                    continue
            except Exception:     # the flag went with the driver, whose end stops this job
                return
            with self._lock:
                if not self._stopped.is_set():
                    self.fired = True
                    _thread.interrupt_main()     # a KeyboardInterrupt, as Ray's cancel delivers
            return

    def stop(self) -> None:
        """No interrupt after this returns; one already fired lands before it returns."""
        with self._lock:
            self._stopped.set()
        self._thread.join(timeout=STOP_WAIT_S)
        if self.fired:
            for _ in range(20):       # an interrupt is raised at the next bytecodes run here
                time.sleep(0.005)


def run_trial_task(job, scenario: str, vlm_settings, out: str, transfer: str, cwd: str,
                   ledger: str, stop_flag, scenario_text: str = ""):
    """One trial on a Ray worker: ("row", row, archive or None); when a file of
    the record could not be written, ("write_error", path, reason) (a
    RecordingError does not survive pickling, and the run must stop on it);
    (INTERRUPTED,) when the run's `stop_flag` stopped it (its episode closed as
    interrupted). Relative paths of the run (a profile, a cache, a model) mean
    what they mean in the driver's working folder `cwd`, where this node has it.
    `ledger`: the run's endpoint-slot actor, which the model backends take their
    slots from. `scenario_text`: the run's --scenario-text."""
    result = (INTERRUPTED,)
    # The watcher's interrupt waits for a row, a video frame or the folder's
    # close to end (interrupts.held), as a stop signal does in the command.
    with interrupts.keyboard_interrupts_held():
        watcher = _StopWatcher(stop_flag)
        try:
            try:
                result = _run_trial_here(job, scenario, vlm_settings, out, transfer, cwd, ledger,
                                         scenario_text)
            finally:
                watcher.stop()
        except KeyboardInterrupt:
            if not watcher.fired:
                raise
    return result


def _run_trial_here(job, scenario, vlm_settings, out, transfer, cwd, ledger, scenario_text):
    from showharness_drake.agent.backends.cluster_slots import LEDGER_ENV
    if os.path.isdir(cwd):
        os.chdir(cwd)
    os.environ[LEDGER_ENV] = ledger
    try:
        scenarios = _scenarios(scenario, scenario_text)
        if transfer == "shared":
            return "row", run_trial(scenarios, job, Path(out), vlm_settings), None
        _remove_orphaned_trial_folders()
        with tempfile.TemporaryDirectory(prefix=f"{TRIAL_TMP_PREFIX}{os.getpid()}-") as tmp:
            row = run_trial(scenarios, job, Path(tmp), vlm_settings)
            return "row", row, _pack(Path(tmp) / job.episode)
    except RecordingError as e:
        return "write_error", e.path, e.reason


# -- on the driver -----------------------------------------------------------------------

def _unpack(archive: bytes, out: Path, episode: str) -> None:
    """Put the episode folder sent by a worker at out/episode, replacing a folder
    an interrupted run left there, and point its metadata at where it now lives."""
    target = out / episode
    staging = out / STAGING / uuid.uuid4().hex
    try:
        staging.mkdir(parents=True)
        with tarfile.open(fileobj=io.BytesIO(archive), mode="r:") as tar:
            tar.extractall(staging, filter="data")
        moved_episode(staging, target)      # not the worker's temporary folder
        if target.exists():
            shutil.rmtree(target)
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(staging, target)
    except OSError as e:
        raise RecordingError(target, e) from None


def _check_reachable(address: str | None) -> None:
    """A host:port address must accept a connection: ray.init would otherwise
    retry for minutes before it fails (auto and ray:// fail fast on their own)."""
    if address is None or address == "auto" or "://" in address:
        return
    host, colon, port = address.rpartition(":")
    if not colon or not port.isdigit():
        raise EvalError(f"--address {address!r}: expected auto, ray://host:port or host:port")
    try:
        socket.create_connection((host, int(port)), timeout=CONNECT_CHECK_S).close()
    except OSError as e:
        raise EvalError(f"--address {address}: nothing answers there ({e.strerror or e}); is the "
                        "Ray head node up (ray start --head) and is this its GCS port?") from None


@contextlib.contextmanager
def _stop_signals_kept():
    """ray.init replaces the SIGTERM handler (the driver's with sys.exit; a
    started node's with one that kills the node's processes under the running
    driver, which then aborts in Ray's core). Put the command's handlers back,
    so SIGTERM and SIGHUP stop the run as Ctrl-C does (interrupts.py)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    handlers = {s: signal.getsignal(s) for s in interrupts.STOP_SIGNALS}
    try:
        yield
    finally:
        for s, handler in handlers.items():
            if handler is not None:
                signal.signal(s, handler)


class RayEngine(Engine):
    name = "ray"

    def __init__(self, address: str | None = None, episode_transfer: str = DEFAULT_TRANSFER):
        if episode_transfer not in EPISODE_TRANSFERS:
            raise EvalError(f"--episode-transfer {episode_transfer!r} is not one of "
                            f"{', '.join(EPISODE_TRANSFERS)}")
        self.address = address
        self.transfer = episode_transfer
        self._ray = None
        self._started_ray = False
        self._keeper = None                # ray_keeper's process, for a Ray started here

    def start(self) -> None:
        ray = _import_ray()
        self._ray = ray
        _check_reachable(self.address)
        if ray.is_initialized():           # a script or a test connected already
            return
        if self.address is None:           # a Ray of this machine, for this run only
            self._keeper = ray_keeper.start()
        try:
            with _stop_signals_kept():
                if self.address is None:
                    ray.init(include_dashboard=False, logging_level=logging.WARNING)
                else:
                    ray.init(address=self.address, logging_level=logging.WARNING)
        except BaseException as e:
            ray_keeper.stop(self._keeper)
            if isinstance(e, (ConnectionError, ValueError, RuntimeError)):
                raise EvalError(f"--address {self.address}: cannot connect to a Ray cluster: "
                                f"{e}") from None
            raise
        self._started_ray = True

    def default_workers(self) -> int:
        return max(1, int(self._ray.cluster_resources().get("CPU", 1)))

    def stop(self) -> None:
        if self._started_ray:
            self._ray.shutdown()
            self._started_ray = False
        ray_keeper.stop(self._keeper)
        self._keeper = None

    def describe(self) -> dict:
        return {"engine": self.name, "address": self.address or "local",
                "episode_transfer": self.transfer}

    def run(self, jobs, workers, scenario_path, vlm_settings, out, on_row, tick, scenario_text=""):
        from showharness_drake.agent.backends.cluster_slots import start_ledger
        ray = self._ray
        out = Path(out).resolve()          # the workers' working folder may be another
        shutil.rmtree(out / STAGING, ignore_errors=True)   # left by a run that was killed
        task = ray.remote(num_cpus=1, max_retries=TASK_RETRIES)(run_trial_task).options(
            name=TASK_NAME)
        scenario = _portable_scenario(scenario_path)
        pending = list(reversed(jobs))
        inflight: dict = {}                # ObjectRef -> Job
        ledger_name, ledger = start_ledger(ray)
        stop_flag = _start_stop_flag(ray)
        interrupted = False
        try:
            while pending or inflight:
                while pending and len(inflight) < workers:
                    job = pending.pop()
                    inflight[task.remote(job, scenario, vlm_settings, str(out), self.transfer,
                                         os.getcwd(), ledger_name, stop_flag, scenario_text)] = job
                ready, _ = ray.wait(list(inflight), num_returns=1, timeout=POLL_S)
                if ready:   # and any others done by now
                    ready, _ = ray.wait(list(inflight), num_returns=len(inflight), timeout=0)
                for ref in ready:
                    row = self._row(ref, inflight.pop(ref), out)
                    if row is not None:
                        on_row(row)
                tick()
        except KeyboardInterrupt:
            interrupted = True
            raise
        finally:
            try:
                if inflight:
                    self._stop_trials(inflight, stop_flag, out, on_row if interrupted else None)
            finally:
                ray.kill(ledger)
                ray.kill(stop_flag)
        shutil.rmtree(out / STAGING, ignore_errors=True)

    def _stop_trials(self, inflight: dict, stop_flag, out: Path, keep) -> None:
        """Stop the outstanding trials through the run's stop flag and wait for
        them; a trial that finished meanwhile is handed to `keep` (after Ctrl-C:
        its row is kept) or dropped (the run failed: a resume reruns it)."""
        ray = self._ray
        try:
            ray.get(stop_flag.set.remote(), timeout=STOP_WAIT_S)
        except ray.exceptions.RayError:      # the flag's actor is gone: no one would see it
            for ref in inflight:
                ray.cancel(ref, force=True)
            return
        started = time.monotonic()
        told = False
        while inflight and time.monotonic() < started + STOP_WAIT_S:
            if not told and time.monotonic() > started + STOP_NOTICE_S:
                # A trial waiting on a model call stops when the call returns.
                print(f"\nwaiting for {len(inflight)} trial(s) to close their episodes (at most "
                      f"{STOP_WAIT_S:.0f} s; Ctrl-C again ends the driver at once)",
                      file=sys.stderr, flush=True)
                told = True
            ready, _ = ray.wait(list(inflight), num_returns=len(inflight), timeout=POLL_S)
            for ref in ready:
                job = inflight.pop(ref)
                try:
                    row = self._row(ref, job, out)
                except Exception:
                    continue               # the run is stopping anyway
                if row is not None and keep is not None:
                    keep(row)
        for ref in inflight:   # stuck past STOP_WAIT_S (in native code, say)
            ray.cancel(ref, force=True)

    def _row(self, ref, job, out: Path) -> dict | None:
        """The trial's row (its folder unpacked under `out`); None for a stopped trial."""
        ray = self._ray
        try:
            kind, *payload = ray.get(ref)
        except ray.exceptions.RayTaskError as e:
            # run_trial turns a failing trial into an error row, so this is the
            # engine's own failure (e.g. the package missing on a node): stop.
            raise EvalRuntimeError(f"a Ray task failed outside its trial "
                                   f"({job.cell.task}, trial {job.trial}): {e}") from None
        except ray.exceptions.RayError as e:     # the worker or node died, past the retries
            return {**died_row(job, None),
                    "detail": f"Ray lost this trial {TASK_RETRIES + 1} times: "
                              f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"}
        if kind == INTERRUPTED:
            return None
        if kind == "write_error":
            raise RecordingError(*payload)
        row, archive = payload
        if archive is not None:
            _unpack(archive, out, job.episode)
        return row
