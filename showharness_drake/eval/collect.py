"""`dataset collect`: many recorded episodes of one policy over tasks and
conditions, run by the eval runner (its engines, progress, resume and
per-trial seeds), keeping only the successful episodes unless asked.

Collection stops each episode at the first success by default (protocol.py):
a demonstration is the trajectory that completes the task, and what a
policy does past that point (a late DONE, dithering, a placement knocked
over) is not something to imitate; the exports add the terminal DONE sample
at that final frame. `until_done` records the episodes as eval judges them,
the demonstrator's own DONE included."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

from showharness_drake.eval.runner import SuiteRows, run_suite
from showharness_drake.eval.suites import Cell
from showharness_drake.protocol import EpisodeProtocol


@dataclasses.dataclass
class Collection:
    rows: SuiteRows
    kept: int                 # episode folders in the dataset
    removed: int              # failed episodes deleted this time


def collect(tasks: list[str], conditions: list[str], policy: str, episodes: int, seed: int,
            workers: int | None, out: Path, scenario_path=None, keep_failed: bool = False,
            vlm_settings=None, progress: bool = True, engine=None,
            scenario_text: str = "",
            protocol: EpisodeProtocol = EpisodeProtocol.STOP_ON_SUCCESS,
            record_rate: float | None = None) -> Collection:
    """Run `episodes` episodes of `policy` for each (task, condition); rerunning
    with the same `out` resumes. `engine` and `workers` as in run_suite (the
    failed episodes are deleted here, on the driver, after they arrived).
    `record_rate` (Hz) adds the dense record to every episode run now.
    Raises EvalError on bad input."""
    cells = [Cell(task, condition) for task in dict.fromkeys(tasks)
             for condition in dict.fromkeys(conditions)]
    rows = run_suite(cells, [policy], trials=episodes, seed=seed, workers=workers, out=Path(out),
                     scenario_path=scenario_path, progress=progress, vlm_settings=vlm_settings,
                     engine=engine, progress_words=("collect", "episodes"),
                     scenario_text=scenario_text, protocol=protocol, record_rate=record_rate)
    removed = 0
    kept = 0
    for row in rows:
        folder = Path(out) / row["episode"]
        if row.get("success") or keep_failed:
            kept += folder.is_dir()
        elif folder.is_dir():
            # Its row stays in results.jsonl: a resumed collection does not run it again.
            shutil.rmtree(folder)
            removed += 1
    return Collection(rows, kept, removed)
