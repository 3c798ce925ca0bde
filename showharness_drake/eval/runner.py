"""Run a suite: every (policy, cell, trial) as one recorded episode, resumably.

    <out>/run.json                      the scenario (path and content hash) and each invocation
    <out>/results.jsonl                 one row per finished trial, appended and fsync'ed
    <out>/episodes/<policy>/<task>/<condition>/trial_NN/   the episode folder of each trial

A trial's seed depends on (seed, task, condition, trial index) only, so every
policy meets the same object placements. A finished trial (its row is in
results.jsonl) is never run again; a trial whose folder exists without a row
was interrupted, and its folder is deleted and the trial rerun. Trials run on
an engine (engines.py): by default `workers` spawned processes that each load
the scenario once, or tasks on a Ray cluster; this process alone writes the
out folder's results.jsonl and run.json.
"""

from __future__ import annotations

import collections
import dataclasses
import hashlib
import json
import multiprocessing
import os
import queue
import re
import shutil
import signal
import sys
import time
import traceback
import zlib
from pathlib import Path

from showharness_drake.durable import DurableLog, RecordingError, write_json_atomic
from showharness_drake.eval.lifeline import exit_with_parent
from showharness_drake.eval.suites import Cell, check_condition
from showharness_drake.tasks.variations import SAME_SCENE_CONDITIONS, with_interface

RESULTS = "results.jsonl"
RUN_FILE = "run.json"
LOCK_FILE = ".lock"
# Why an error row (reason "error") holds no score; `error_kind` in the row.
ERROR_INFRASTRUCTURE = "infrastructure"   # the policy's model server failed
ERROR_HARNESS = "harness"                 # the trial itself raised (see error.txt)
ERROR_WORKER_DIED = "worker_died"
# How long stopped workers get to close their episodes before they are killed.
WORKER_STOP_S = 10.0


class EvalError(ValueError):
    """Bad input to an evaluation run (a policy, a cell, the out folder); nothing ran."""


class EvalRuntimeError(RuntimeError):
    """The run could not go on (a worker could not start)."""


# -- policies ---------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class PolicySpec:
    """One policy column: `name[:ARG]` as the user wrote it (the name in rows
    and tables), the registry entry it names and its typed options."""

    text: str
    kind: str                       # the registry name: oracle, scripted, vlm, ...
    options: object = None

    @property
    def slug(self) -> str:
        """A folder name for the policy."""
        slug = re.sub(r"[^A-Za-z0-9_.@+=-]", "_", re.sub(r"[:,]", "-", self.text))
        if len(slug) > 80:
            slug = f"{slug[:70]}-{zlib.crc32(self.text.encode()):08x}"
        return slug


def policy_help() -> str:
    from showharness_drake.policy_registry import POLICIES
    return ", ".join(f"{name}:ARG" if e.from_arg else name for name, e in POLICIES.items())


def parse_policy(text: str) -> PolicySpec:
    from showharness_drake.policy_registry import POLICIES, UnknownPolicyError
    kind, colon, arg = text.partition(":")
    entry = POLICIES.get(kind)
    if entry is None or (colon and entry.from_arg is None):
        raise EvalError(f"unknown policy {text!r}; use {policy_help()} "
                        "(e.g. scripted:MV_UP,DONE, vlm:gemini)")
    try:
        options = entry.from_arg(arg) if entry.from_arg else None
    except UnknownPolicyError as e:
        raise EvalError(f"policy {text!r}: {e}") from None
    return PolicySpec(text, kind, options)


def _check_policy(spec: PolicySpec, scenario, vlm_settings, rigs=()) -> None:
    """Fail now, with the policy named, rather than in every trial. `rigs`:
    the scenarios of several arms that cells name."""
    try:
        if spec.kind == "scripted":
            from showharness_drake.actions import parse_action
            for token in spec.options.tokens:
                text, _, step = token.partition("@")
                parse_action(text)
                if step:
                    for arm in scenario.arms:
                        arm.embodiment.step_for(step)
        elif _is_vlm(spec):
            from showharness_drake.agent.vlm_settings import make_vlm_policy
            make_vlm_policy(_vlm_settings(spec, vlm_settings), scenario.arms[0].embodiment)
            from showharness_drake.policy_registry import check_vlm_rig
            for rig in rigs:
                check_vlm_rig(spec.kind, _vlm_settings(spec, vlm_settings), rig)
        elif spec.kind == "ft":
            from showharness_drake.train.policy import read_ft_config
            read_ft_config(spec.options.model_path)
    except Exception as e:
        raise EvalError(f"policy {spec.text!r}: {e}") from None


def _is_vlm(spec: PolicySpec) -> bool:
    """A column of the VLM agent (vlm, vlm-independent): it takes the run's VLM options."""
    from showharness_drake.agent.vlm_settings import VlmSettings
    return isinstance(spec.options, VlmSettings)


def _vlm_settings(spec: PolicySpec, base):
    """The run's VLM options (plugins, effort, ...) with this column's backend."""
    from showharness_drake.agent.vlm_settings import VlmSettings
    return dataclasses.replace(base or VlmSettings(), backend=spec.options.backend)


def _make_policy(spec: PolicySpec, scenario, task, seed: int, vlm_settings):
    from showharness_drake.policy_registry import make_policy
    options = _vlm_settings(spec, vlm_settings) if _is_vlm(spec) else spec.options
    return make_policy(spec.kind, scenario, task, seed, options)


# -- trials -----------------------------------------------------------------------------

def trial_seed(seed: int, task: str, condition: str, trial: int) -> int:
    """The episode seed of one trial: the same for every policy, stable across runs.

    A visual-only condition (background, lighting, viewpoint) or an interface
    condition (diagonal_moves) takes the seed of the default condition, so its
    trials play the very same scenes as the default ones and differ only in
    what the cameras see or what the interpreter accepts."""
    if condition in SAME_SCENE_CONDITIONS:
        condition = "default"
    return zlib.crc32(f"{seed}/{task}/{condition}/{trial}".encode()) & 0x7FFFFFFF


@dataclasses.dataclass(frozen=True)
class Job:
    policy: PolicySpec
    cell: Cell
    trial: int
    seed: int                       # the trial's episode seed
    episode: str                    # folder relative to out

    @property
    def key(self) -> tuple:
        return row_key(self.policy.text, self.cell.task, self.cell.condition, self.trial, self.seed,
                       self.cell.scenario)


def row_key(policy, task, condition, trial, seed, scenario="") -> tuple:
    return (policy, task, condition, int(trial), int(seed), scenario or "")


def _is_error(row: dict) -> bool:
    return row.get("reason") == "error"


def _key_of(row: dict) -> tuple:
    return row_key(row["policy"], row["task"], row["condition"], row["trial"], row["seed"],
                   row.get("scenario", ""))


def _row_head(job: Job) -> dict:
    row = {"policy": job.policy.text, "task": job.cell.task, "condition": job.cell.condition,
           "trial": job.trial, "seed": job.seed}
    if job.cell.scenario:
        row["scenario"] = job.cell.scenario
    return row


class _Scenarios:
    """The run's scenario (its --scenario-text laid over it) and those cells
    name, each loaded once per process."""

    def __init__(self, default_path, scenario_text: str = ""):
        from showharness_drake.scenario import load_scenario
        self._load = load_scenario
        self.default_path = str(default_path)
        self._cache = {"": (self._load(default_path, scenario_text), self.default_path)}

    def for_cell(self, cell: Cell):
        """(scenario, its path) of the cell."""
        if cell.scenario not in self._cache:
            from showharness_drake.paths import resolve_scenario
            path = resolve_scenario(cell.scenario)
            self._cache[cell.scenario] = (self._load(path), str(path))
        return self._cache[cell.scenario]


def run_trial(scenarios: "_Scenarios", job: Job, out: Path, vlm_settings=None) -> dict:
    """Run one trial and return its row. An exception, or an episode ended by the
    policy's model server failing, becomes a row with reason 'error' (not scored)."""
    from showharness_drake.agent.backends.base import BackendError
    from showharness_drake.episode import END_INFRASTRUCTURE, run_episode
    from showharness_drake.tasks.registry import get_task

    folder = Path(out) / job.episode
    if folder.exists():                     # left by an interrupted run
        shutil.rmtree(folder)
    row = _row_head(job)
    start = time.perf_counter()
    try:
        scenario, scenario_path = scenarios.for_cell(job.cell)
        task = get_task(job.cell.task)
        policy = _make_policy(job.policy, with_interface(scenario, job.cell.condition), task,
                              job.seed, vlm_settings)
        result = run_episode(scenario, task, policy, job.seed, folder,
                             scenario_path=scenario_path, condition=job.cell.condition)
    except RecordingError:
        raise  # the disk, not the trial, failed: stop the run; resuming reruns this trial
    except Exception as e:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            (folder / "error.txt").write_text(traceback.format_exc())
        except OSError as write_error:
            raise RecordingError(folder / "error.txt", write_error) from None
        kind = ERROR_INFRASTRUCTURE if isinstance(e, BackendError) else ERROR_HARNESS
        row.update(success=False, steps=_steps_recorded(folder), shortest_steps=None,
                   reason="error", error_kind=kind, detail=f"{type(e).__name__}: {e}",
                   **_policy_numbers(None), sim_time=None,
                   wall_time=round(time.perf_counter() - start, 3), episode=job.episode)
        return row
    outage = result.reason == END_INFRASTRUCTURE
    row.update(success=bool(result.success), steps=int(result.steps),
               shortest_steps=result.shortest_steps, reason="error" if outage else result.reason,
               **({"error_kind": ERROR_INFRASTRUCTURE} if outage else {}), detail=result.detail,
               **_policy_numbers(result.policy_stats), sim_time=round(float(result.sim_time), 4),
               wall_time=round(float(result.wall_time), 3), episode=job.episode)
    if result.collisions is not None:
        row["collisions"] = int(result.collisions)
    return row


def _policy_numbers(stats: dict | None) -> dict:
    stats = stats or {}
    usage = stats.get("usage") or {}
    return {"invalid_answers": int(stats.get("fallback_no_motion") or 0),
            "decisions": int(stats.get("controller_decisions") or 0),
            "model_calls": int(usage.get("calls") or 0),
            "tokens": int(usage.get("total_tokens") or 0),
            "cost_usd": usage.get("cost_usd")}


def _steps_recorded(folder: Path) -> int:
    try:
        return sum(1 for line in (folder / "steps.jsonl").read_text().splitlines() if line.strip())
    except OSError:
        return 0


# -- the out folder ---------------------------------------------------------------------

def read_results(path: Path, repair: bool = False) -> list[dict]:
    """The rows of results.jsonl. A last line cut short by a crash (no newline: each
    row is written whole, newline last) is dropped; with `repair` (only the run
    holding the out folder's lock) it is also cut from the file, so the next row
    starts on a line of its own."""
    if not path.exists():
        return []
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    if repair and end < len(data):
        with open(path, "r+b") as f:
            f.truncate(end)
    rows = []
    for number, line in enumerate(data[:end].decode().splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
            _key_of(row)
        except (json.JSONDecodeError, KeyError, TypeError):
            raise EvalError(f"{path}:{number} is not a result row; repair or remove that line") from None
        rows.append(row)
    return rows


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _prepare_out(out: Path, scenario_path: Path, seed: int, scenario_text: str = "") -> dict:
    """Check that `out` is empty or an eval folder of the same scenario (and
    --scenario-text); return run.json."""
    resolved = str(scenario_path.resolve())
    digest = _sha256(scenario_path)
    run_file = out / RUN_FILE
    if run_file.exists():
        try:
            run = json.loads(run_file.read_text())
        except json.JSONDecodeError as e:
            raise EvalError(f"{run_file} is not valid JSON ({e}); choose another --out") from None
        if run.get("scenario_resolved") != resolved:
            raise EvalError(f"{out} holds a run on scenario {run.get('scenario_resolved')}, not "
                            f"{resolved}; results of two scenarios are never mixed: choose another --out")
        if run.get("scenario_sha256") != digest:
            raise EvalError(f"the scenario {resolved} changed since {out} was started; restore it "
                            "or choose another --out")
        if run.get("scenario_text", "") != scenario_text:
            raise EvalError(f"{out} holds a run with --scenario-text "
                            f"{run.get('scenario_text', '')!r}, not {scenario_text!r}; results of "
                            "two scenarios are never mixed: give the same text or choose another "
                            "--out")
        return run
    if out.exists() and any(p.name != LOCK_FILE for p in out.iterdir()):
        raise EvalError(f"--out {out} is not empty and holds no {RUN_FILE}; choose another --out")
    return {"scenario": str(scenario_path), "scenario_resolved": resolved,
            "scenario_sha256": digest, "seed": seed,
            **({"scenario_text": scenario_text} if scenario_text else {}),
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "invocations": []}


class _Lock:
    """One run per out folder at a time."""

    def __init__(self, out: Path):
        self.path = out / LOCK_FILE
        self.file = None

    def __enter__(self):
        import fcntl
        self.file = open(self.path, "w")
        try:
            fcntl.flock(self.file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.file.close()
            raise EvalError(f"another eval is running in {self.path.parent}") from None
        return self

    def __exit__(self, *exc):
        self.file.close()


# -- progress ---------------------------------------------------------------------------

def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:d}:{s:02d}"


class _Progress:
    def __init__(self, total: int, done: int, successes: int, enabled: bool, stream=None,
                 label: str = "eval", noun: str = "trials"):
        self.total, self.done, self.successes = total, done, successes
        self.label, self.noun = label, noun
        self.ran = 0
        self.errors = 0
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.start = time.perf_counter()
        self._width = 0
        self._last = 0.0

    def add(self, row: dict) -> None:
        self.done += 1
        self.ran += 1
        self.successes += bool(row.get("success"))
        self.errors += row.get("reason") == "error"
        self.show(force=True)

    def elapsed(self) -> float:
        return time.perf_counter() - self.start

    def show(self, force=False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self._last < 1.0:
            return
        self._last = now
        elapsed = self.elapsed()
        left = self.total - self.done
        eta = _clock(elapsed / self.ran * left) if self.ran else "--"
        errors = f"  {self.errors} errors" if self.errors else ""
        line = (f"{self.label} {self.done}/{self.total} {self.noun}  {self.successes} successes{errors}  "
                f"elapsed {_clock(elapsed)}  ETA {eta}")
        self.stream.write("\r" + line.ljust(self._width))
        self.stream.flush()
        self._width = len(line)

    def finish(self) -> None:
        if self.enabled:
            self.show(force=True)
            self.stream.write("\n")
            self.stream.flush()


# -- execution --------------------------------------------------------------------------

def _worker_main(worker_id, parent_pid, scenario_path, vlm_settings, out, inbox, outbox,
                 scenario_text=""):
    exit_with_parent(parent_pid, grace_s=WORKER_STOP_S)
    # The parent decides when to stop: Ctrl-C and a closed terminal reach the
    # whole process group, and the parent stops its workers itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    # Unblock it again (it was blocked around the spawn) so that processes a
    # policy starts, e.g. a local model server, still receive Ctrl-C.
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    try:
        _serve(worker_id, scenario_path, vlm_settings, out, inbox, outbox, scenario_text)
    except SystemExit:
        # Stopped by the parent, or its death: exit without waiting for
        # messages that nobody may read any more.
        outbox.cancel_join_thread()
        raise


def _serve(worker_id, scenario_path, vlm_settings, out, inbox, outbox, scenario_text=""):
    try:
        scenarios = _Scenarios(scenario_path, scenario_text)
    except Exception as e:
        outbox.put(("fatal", worker_id, f"worker {worker_id} could not load {scenario_path}: {e}"))
        return
    outbox.put(("ready", worker_id, None))
    while True:
        job = inbox.get()
        if job is None:
            return
        try:
            row = run_trial(scenarios, job, out, vlm_settings)
        except RecordingError as e:  # the parent stops the run with the same error
            outbox.put(("write_error", worker_id, (e.path, e.reason)))
            return
        outbox.put(("row", worker_id, row))


def _run_in_process(jobs, scenario_path, vlm_settings, out, on_row, scenario_text=""):
    scenarios = _Scenarios(scenario_path, scenario_text)
    for job in jobs:
        on_row(run_trial(scenarios, job, out, vlm_settings))


def _run_in_workers(jobs, workers, scenario_path, vlm_settings, out, on_row, tick,
                    scenario_text=""):
    ctx = multiprocessing.get_context("spawn")
    outbox = ctx.Queue()
    pending = collections.deque(jobs)
    inflight: dict[int, Job] = {}
    procs: dict[int, tuple] = {}
    ready: set[int] = set()
    remaining = len(jobs)

    def feed(wid):
        inbox = procs[wid][1]
        if pending:
            inflight[wid] = pending.popleft()
            inbox.put(inflight[wid])
        else:
            inbox.put(None)

    def start(wid):
        inbox = ctx.Queue()
        proc = ctx.Process(target=_worker_main, name=f"showharness-eval-{wid}", daemon=True,
                           args=(wid, os.getpid(), str(scenario_path), vlm_settings, str(out),
                                 inbox, outbox, scenario_text))
        # The workers never see Ctrl-C (they inherit the blocked SIGINT); the parent
        # stops them, so no worker dies halfway with a traceback of its own.
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            proc.start()
        finally:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
        procs[wid] = (proc, inbox)
        feed(wid)

    try:
        for wid in range(min(workers, len(jobs))):
            start(wid)
        next_id = len(procs)
        while remaining:
            messages = []
            try:
                messages.append(outbox.get(timeout=0.5))
                while True:
                    messages.append(outbox.get_nowait())
            except queue.Empty:
                pass
            for kind, wid, payload in messages:
                if kind == "ready":
                    ready.add(wid)
                elif kind == "row":
                    if wid not in procs or wid not in inflight:
                        continue            # already written as a died-mid-trial row
                    inflight.pop(wid)
                    on_row(payload)
                    remaining -= 1
                    feed(wid)
                elif kind == "fatal":
                    raise EvalRuntimeError(payload)
                elif kind == "write_error":
                    raise RecordingError(*payload)
            # A dead worker is judged only once all it sent has been read, so a
            # row or a fatal error it sent just before exiting is never lost.
            for wid, (proc, inbox) in list(procs.items()) if not messages else ():
                if proc.is_alive() or wid not in inflight:
                    continue
                if wid not in ready:
                    raise EvalRuntimeError(
                        f"worker process {wid} exited with code {proc.exitcode} before it could run "
                        "a trial (its traceback is above). A script that calls run_suite with "
                        "workers > 1 must guard its top level with `if __name__ == \"__main__\":` "
                        "(spawned workers import it); workers=1 runs in this process")
                job = inflight.pop(wid)     # the worker died in the middle of a trial
                on_row(_died_row(job, proc.exitcode))
                remaining -= 1
                del procs[wid]
                if pending:
                    start(next_id)
                    next_id += 1
            tick()
    finally:
        # SIGTERM: each worker closes its episode as interrupted, then exits;
        # one that has not within WORKER_STOP_S is killed.
        for proc, inbox in procs.values():
            inbox.cancel_join_thread()
            if proc.is_alive():
                proc.terminate()
        stop_by = time.monotonic() + WORKER_STOP_S
        for proc, inbox in procs.values():
            proc.join(timeout=max(0.0, stop_by - time.monotonic()))
            if proc.is_alive():
                proc.kill()
                proc.join(timeout=WORKER_STOP_S)
            inbox.close()
        outbox.cancel_join_thread()
        outbox.close()


def _died_row(job: Job, exitcode) -> dict:
    return {**_row_head(job), "success": False, "steps": 0,
            "shortest_steps": None, "reason": "error", "error_kind": ERROR_WORKER_DIED,
            "detail": f"the worker process died during this trial (exit code {exitcode})",
            **_policy_numbers(None), "sim_time": None, "wall_time": None, "episode": job.episode}


class SuiteRows(list):
    """The rows of a run (a list of dicts, in policy, cell, trial order), with what
    this invocation did: `ran` trials in `elapsed_s` seconds, `reused` from before."""

    ran: int = 0
    reused: int = 0
    elapsed_s: float = 0.0
    workers: int = 1
    out: Path | None = None


def plan_jobs(cells: list[Cell], policies: list[PolicySpec], trials: int, seed: int,
              first_seed: int) -> list[Job]:
    jobs = []
    suffix = "" if seed == first_seed else f"_seed{seed}"
    for policy in policies:
        for cell in cells:
            for trial in range(trials):
                rig = (cell.scenario,) if cell.scenario else ()
                episode = Path("episodes", policy.slug, *rig, cell.task, cell.condition,
                               f"trial_{trial:02d}{suffix}")
                jobs.append(Job(policy, cell, trial, trial_seed(seed, cell.task, cell.condition, trial),
                                episode.as_posix()))
    return jobs


def run_suite(cells: list[Cell], policies: list[str], trials: int, seed: int, workers: int | None,
              out: Path, scenario_path=None, progress: bool = True, vlm_settings=None,
              retry_errors: bool = False, engine=None,
              progress_words: tuple[str, str] = ("eval", "trials"),
              scenario_text: str = "") -> SuiteRows:
    """Run every (policy, cell, trial) not already in `out`/results.jsonl; return all
    the rows of this request. A trial that raised counts as finished (an error
    row) unless `retry_errors`, which runs it again; its new row supersedes the
    error row. Raises EvalError on bad input before anything runs; on
    KeyboardInterrupt it stops the workers, keeps every finished row and re-raises.
    `engine` (engines.py) runs the trials, LocalEngine by default; `workers`
    None is the engine's default (1 here, the cluster's CPUs on Ray).
    `progress_words`: the progress lines' command and noun ("collect", "episodes").
    `scenario_text` (--scenario-text) is laid over the run's scenario, not over
    those cells name."""
    from showharness_drake.paths import DEFAULT_SCENARIO, resolve_scenario
    from showharness_drake.scenario import load_scenario
    from showharness_drake.tasks.registry import TASKS

    out = Path(out)
    if trials < 1:
        raise EvalError(f"--trials must be at least 1, got {trials}")
    if workers is not None and workers < 1:
        raise EvalError(f"--workers must be at least 1, got {workers}")
    if not cells:
        raise EvalError("the suite has no cells")
    if isinstance(policies, str):
        policies = [policies]
    specs = []
    for text in dict.fromkeys(policies):          # in order, without repeats
        specs.append(parse_policy(text))
    if not specs:
        raise EvalError(f"name at least one policy: {policy_help()}")
    slugs = collections.Counter(s.slug for s in specs)
    if clash := [s.text for s in specs if slugs[s.slug] > 1]:
        raise EvalError(f"policies {clash} would share one episode folder; name them apart")
    for cell in cells:
        if cell.task not in TASKS:
            raise EvalError(f"unknown task {cell.task!r}; known tasks: {', '.join(sorted(TASKS))}")
    try:
        scenario_path = resolve_scenario(scenario_path or DEFAULT_SCENARIO)
        scenario = load_scenario(scenario_path, scenario_text)
    except ValueError as e:
        raise EvalError(str(e)) from None
    rigs = {}
    for cell in dict.fromkeys(cells):
        try:
            check_condition(cell.condition, cell.task)
            if cell.scenario:
                cell_scenario = load_scenario(cell.scenario)
                if len(cell_scenario.arms) > 1:
                    rigs[cell.scenario] = cell_scenario
        except ValueError as e:
            raise EvalError(f"cell {cell.task} on {cell.scenario or scenario_path}: {e}") from None
    if len(scenario.arms) > 1:
        rigs[""] = scenario
    for spec in specs:
        _check_policy(spec, scenario, vlm_settings, tuple(rigs.values()))
    if out.exists() and not out.is_dir():
        raise EvalError(f"--out {out} is a file, not a folder")
    out.mkdir(parents=True, exist_ok=True)
    if engine is None:
        from showharness_drake.eval.engines import LocalEngine
        engine = LocalEngine()
    with _Lock(out):
        try:
            rows = _run_locked(cells, specs, trials, seed, workers, out, scenario_path,
                               progress, vlm_settings, retry_errors, engine, progress_words,
                               scenario_text)
        finally:
            engine.stop()
    return rows


def _run_locked(cells, specs, trials, seed, workers, out, scenario_path, progress, vlm_settings,
                retry_errors, engine, progress_words, scenario_text="") -> SuiteRows:
    """run_suite's part under the out folder's lock; it starts the engine (run_suite stops it)."""
    # run.json is read and written under the lock: two runs never interleave.
    run = _prepare_out(out, scenario_path, seed, scenario_text)
    earlier = {parse_policy(text).slug: text
               for inv in run["invocations"] for text in inv["policies"]}
    for spec in specs:
        if earlier.get(spec.slug, spec.text) != spec.text:
            raise EvalError(f"policy {spec.text!r} would share episode folders with "
                            f"{earlier[spec.slug]!r} from an earlier run in {out}; name them apart")
    finished = {}
    for row in read_results(out / RESULTS, repair=True):
        key = _key_of(row)
        if key not in finished or _is_error(finished[key]):
            finished[key] = row
    if retry_errors:
        finished = {k: row for k, row in finished.items() if not _is_error(row)}
    jobs = plan_jobs(cells, specs, trials, seed, run["seed"])
    todo = [job for job in jobs if job.key not in finished]
    if todo:                     # a finished run starts no cluster
        engine.start()
    if workers is None:
        workers = engine.default_workers() if todo else 1
    run["invocations"].append({
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "cells": [dataclasses.asdict(c) for c in cells],
        "policies": [s.text for s in specs], "trials": trials, "seed": seed, "workers": workers,
        **engine.describe(), "argv": sys.argv})
    write_json_atomic(out / RUN_FILE, run)

    reused = [finished[job.key] for job in jobs if job.key in finished]
    label, noun = progress_words
    bar = _Progress(len(jobs), len(reused), sum(bool(r.get("success")) for r in reused), progress,
                    label=label, noun=noun)
    if progress:
        again = f", {len(reused)} already done" if reused else ""
        print(f"{label}: {len(specs)} policies x {len(cells)} cells x {trials} {noun} = {len(jobs)} "
              f"{noun}{again}; {min(workers, max(len(todo), 1))} worker(s) on the "
              f"{engine.name} engine -> {out}",
              file=sys.stderr, flush=True)
    results = DurableLog(out / RESULTS)
    new_rows = {}

    def on_row(row):
        results.append(row)
        new_rows[_key_of(row)] = row
        bar.add(row)

    try:
        bar.show(force=True)
        if todo:
            engine.run(todo, workers, scenario_path, vlm_settings, out, on_row, bar.show,
                       scenario_text=scenario_text)
    except BaseException as e:
        bar.finish()  # the error line below starts a line of its own
        # Ctrl-C, or a signal turned into an exit
        if progress and isinstance(e, (KeyboardInterrupt, SystemExit)):
            print(f"interrupted: {bar.done} of {bar.total} trials are finished and kept in "
                  f"{out / RESULTS}; run the same command again (same --out) to resume",
                  file=sys.stderr, flush=True)
        raise
    finally:
        results.close()
    bar.finish()

    rows = SuiteRows(finished.get(job.key) or new_rows[job.key] for job in jobs)
    rows.ran, rows.reused, rows.elapsed_s = bar.ran, len(reused), bar.elapsed()
    rows.workers, rows.out = workers, out
    return rows
