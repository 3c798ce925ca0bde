"""The local engine's worker pool: `workers` spawned processes that each load
the scenario once and run the trials they are fed, or (workers=1) the trials
in this process. Each finished row goes to `on_row` in this process, which
alone writes the out folder; a worker that dies mid-trial gets an error row."""

from __future__ import annotations

import collections
import multiprocessing
import os
import queue
import signal
import time

from showharness_drake.durable import RecordingError
from showharness_drake.eval.errors import EvalRuntimeError
from showharness_drake.eval.lifeline import exit_with_parent
from showharness_drake.eval.trials import Job, Scenarios, died_row, run_trial

# How long stopped workers get to close their episodes before they are killed.
WORKER_STOP_S = 10.0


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
        scenarios = Scenarios(scenario_path, scenario_text)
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


def run_in_process(jobs, scenario_path, vlm_settings, out, on_row, scenario_text=""):
    scenarios = Scenarios(scenario_path, scenario_text)
    for job in jobs:
        on_row(run_trial(scenarios, job, out, vlm_settings))


def run_in_workers(jobs, workers, scenario_path, vlm_settings, out, on_row, tick,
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
                on_row(died_row(job, proc.exitcode))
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
