"""Run a suite: every (policy, cell, trial) as one recorded episode, resumably.

    <out>/run.json                      the scenario (path and content hash) and each invocation
    <out>/results.jsonl                 one row per finished trial, appended and fsync'ed
    <out>/episodes/<policy>/<task>/<condition>/trial_NN/   the episode folder of each trial

A finished trial (its row is in results.jsonl) is never run again; a trial
whose folder exists without a row was interrupted, and its folder is deleted
and the trial rerun. Trials run on an engine (engines.py): by default
`workers` spawned processes that each load the scenario once (pool.py), or
tasks on a Ray cluster; this process alone writes the out folder's
results.jsonl and run.json (results.py).

    columns.py   policy columns: parsed, checked once, made per trial
    trials.py    jobs, seeds, rows and running one trial
    results.py   the out folder: results.jsonl, run.json, the lock
    progress.py  the progress line
"""

from __future__ import annotations

import collections
import dataclasses
import sys
import time
from pathlib import Path

from showharness_drake.durable import DurableLog, write_json_atomic
from showharness_drake.eval.columns import check_policy, parse_policy, policy_help
from showharness_drake.eval.engines import Engine, LocalEngine
from showharness_drake.eval.errors import EvalError
from showharness_drake.eval.progress import Progress
from showharness_drake.eval.results import (RESULTS, RUN_FILE, OutLock, check_protocol,
                                            prepare_out, read_results)
from showharness_drake.eval.suites import Cell, check_condition
from showharness_drake.eval.trials import is_error, key_of, plan_jobs
from showharness_drake.paths import DEFAULT_SCENARIO, resolve_scenario
from showharness_drake.protocol import UNRECORDED, EpisodeProtocol
from showharness_drake.scenario import load_scenario
from showharness_drake.tasks.registry import TASKS

ENGINES = ("local", "ray")


def make_engine(name: str = "local", address: str | None = None,
                episode_transfer: str | None = None) -> Engine:
    """The engine a command line names; EvalError for a bad combination."""
    if name not in ENGINES:
        raise EvalError(f"--engine {name!r} is not one of {', '.join(ENGINES)}")
    if name == "local":
        if address is not None:
            raise EvalError("--address names a Ray cluster: it needs --engine ray")
        if episode_transfer is not None:
            raise EvalError("--episode-transfer applies to --engine ray only")
        return LocalEngine()
    from showharness_drake.eval.ray_engine import DEFAULT_TRANSFER, RayEngine   # Ray: optional
    return RayEngine(address=address, episode_transfer=episode_transfer or DEFAULT_TRANSFER)


class SuiteRows(list):
    """The rows of a run (a list of dicts, in policy, cell, trial order), with what
    this invocation did: `ran` trials in `elapsed_s` seconds, `reused` from before."""

    ran: int = 0
    reused: int = 0
    elapsed_s: float = 0.0
    workers: int = 1
    out: Path | None = None


def run_suite(cells: list[Cell], policies: list[str], trials: int, seed: int, workers: int | None,
              out: Path, scenario_path=None, progress: bool = True, vlm_settings=None,
              retry_errors: bool = False, engine=None,
              progress_words: tuple[str, str] = ("eval", "trials"),
              scenario_text: str = "",
              protocol: EpisodeProtocol = EpisodeProtocol.UNTIL_DONE,
              record_rate: float | None = None) -> SuiteRows:
    """Run every (policy, cell, trial) not already in `out`/results.jsonl; return all
    the rows of this request. A trial that raised counts as finished (an error
    row) unless `retry_errors`, which runs it again; its new row supersedes the
    error row. Raises EvalError on bad input before anything runs; on
    KeyboardInterrupt it stops the workers, keeps every finished row and re-raises.
    `engine` (engines.py) runs the trials, LocalEngine by default; `workers`
    None is the engine's default (1 here, the cluster's CPUs on Ray).
    `progress_words`: the progress lines' command and noun ("collect", "episodes").
    `scenario_text` (--scenario-text) is laid over the run's scenario, not over
    those cells name. `protocol` (protocol.py) ends and judges every episode;
    a folder started under the other one is refused. `record_rate` (Hz) adds
    the dense record (data/dense.py) to every episode run now."""
    out = Path(out)
    try:
        protocol = EpisodeProtocol(protocol)
    except ValueError:
        raise EvalError(f"unknown episode protocol {protocol!r}; use "
                        f"{', '.join(p.value for p in EpisodeProtocol)}") from None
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
        check_policy(spec, scenario, vlm_settings, tuple(rigs.values()))
    if out.exists() and not out.is_dir():
        raise EvalError(f"--out {out} is a file, not a folder")
    out.mkdir(parents=True, exist_ok=True)
    if engine is None:
        engine = LocalEngine()
    with OutLock(out):
        try:
            rows = _run_locked(cells, specs, trials, seed, workers, out, scenario_path,
                               progress, vlm_settings, retry_errors, engine, progress_words,
                               scenario_text, protocol, record_rate)
        finally:
            engine.stop()
    return rows


def _run_locked(cells, specs, trials, seed, workers, out, scenario_path, progress, vlm_settings,
                retry_errors, engine, progress_words, scenario_text="",
                protocol=EpisodeProtocol.UNTIL_DONE, record_rate=None) -> SuiteRows:
    """run_suite's part under the out folder's lock; it starts the engine (run_suite stops it)."""
    # run.json is read and written under the lock: two runs never interleave.
    run = prepare_out(out, scenario_path, seed, scenario_text, protocol)
    earlier = {parse_policy(text).slug: text
               for inv in run["invocations"] for text in inv["policies"]}
    for spec in specs:
        if earlier.get(spec.slug, spec.text) != spec.text:
            raise EvalError(f"policy {spec.text!r} would share episode folders with "
                            f"{earlier[spec.slug]!r} from an earlier run in {out}; name them apart")
    finished = {}
    for row in read_results(out / RESULTS, repair=True):
        check_protocol(out / RESULTS, row.get("protocol", UNRECORDED.value), protocol)
        key = key_of(row)
        if key not in finished or is_error(finished[key]):
            finished[key] = row
    if retry_errors:
        finished = {k: row for k, row in finished.items() if not is_error(row)}
    jobs = plan_jobs(cells, specs, trials, seed, run["seed"], protocol, record_rate)
    todo = [job for job in jobs if job.key not in finished]
    if todo:                     # a finished run starts no cluster
        engine.start()
    if workers is None:
        workers = engine.default_workers() if todo else 1
    run["invocations"].append({
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "cells": [dataclasses.asdict(c) for c in cells],
        "policies": [s.text for s in specs], "trials": trials, "seed": seed, "workers": workers,
        "protocol": protocol.value, **({"record_rate": record_rate} if record_rate else {}),
        **engine.describe(), "argv": sys.argv})
    write_json_atomic(out / RUN_FILE, run)

    reused = [finished[job.key] for job in jobs if job.key in finished]
    label, noun = progress_words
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
        new_rows[key_of(row)] = row
        bar.add(row)

    bar = Progress(len(jobs), len(reused), sum(bool(r.get("success")) for r in reused), progress,
                   label=label, noun=noun)
    try:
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
