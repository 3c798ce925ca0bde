"""Who runs an evaluation's trials: the engine interface and its two kinds.

    local   this machine's process pool (pool.py): the default
    ray     each trial a Ray task on a cluster (ray_engine.py, the `scale` extra)

runner.make_engine picks one by its command-line name.

Whatever the engine, run_suite's driver process stays the only writer of
results.jsonl and run.json: an engine runs jobs and hands each finished row
to `on_row`, once, so resume, --retry-errors and the reports do not depend on
where the trials ran.
"""

from __future__ import annotations

import abc
from pathlib import Path
from typing import Callable, Sequence

from showharness_drake.eval.pool import run_in_process, run_in_workers

class Engine(abc.ABC):
    """start(), then run() any number of times, then stop() (run_suite does this)."""

    name: str = ""

    def start(self) -> None:
        """Connect to what runs the trials; raise EvalError when that is impossible."""

    def default_workers(self) -> int:
        """Trials at once when the user names no --workers."""
        return 1

    @abc.abstractmethod
    def run(self, jobs: Sequence, workers: int, scenario_path: Path, vlm_settings, out: Path,
            on_row: Callable[[dict], None], tick: Callable[[], None],
            scenario_text: str = "") -> None:
        """Run every job, calling on_row(row) once per job, in the order they finish;
        `scenario_text` is laid over the run's scenario (--scenario-text).
        A KeyboardInterrupt stops the outstanding trials and propagates."""

    def stop(self) -> None:
        """Let go of what start() took."""

    def describe(self) -> dict:
        """How this invocation ran, for run.json."""
        return {"engine": self.name}


class LocalEngine(Engine):
    """Spawned worker processes on this machine, each loading the scenario once;
    workers=1 runs the trials in this process."""

    name = "local"

    def run(self, jobs, workers, scenario_path, vlm_settings, out, on_row, tick, scenario_text=""):
        if workers == 1 or len(jobs) == 1:
            run_in_process(jobs, scenario_path, vlm_settings, out, on_row, scenario_text)
        else:
            run_in_workers(jobs, workers, scenario_path, vlm_settings, out, on_row, tick,
                           scenario_text)

