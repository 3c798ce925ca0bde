"""Trials: the (policy, cell, trial) jobs of a run, their seeds and episode
folders, and running one trial into its result row.

A trial's seed depends on (seed, task, condition, trial index) only, so every
policy meets the same object placements. A row is keyed by (policy, task,
condition, trial, seed, scenario); a trial that raised becomes a row with
reason "error" and an `error_kind`, not scored.
"""

from __future__ import annotations

import dataclasses
import shutil
import time
import traceback
import zlib
from pathlib import Path

from showharness_drake.agent.backends.base import BackendError
from showharness_drake.durable import RecordingError
from showharness_drake.data.episodes import steps_recorded
from showharness_drake.episode import END_INFRASTRUCTURE, run_episode
from showharness_drake.eval.columns import PolicySpec, make_column_policy
from showharness_drake.eval.suites import Cell
from showharness_drake.paths import resolve_scenario
from showharness_drake.protocol import EpisodeProtocol
from showharness_drake.scenario import load_scenario
from showharness_drake.tasks.registry import get_task
from showharness_drake.tasks.trial import prepare_trial
from showharness_drake.tasks.variations import SAME_SCENE_CONDITIONS

# Why an error row (reason "error") holds no score; `error_kind` in the row.
ERROR_INFRASTRUCTURE = "infrastructure"   # the policy's model server failed
ERROR_HARNESS = "harness"                 # the trial itself raised (see error.txt)
ERROR_WORKER_DIED = "worker_died"


def trial_seed(seed: int, task: str, condition: str, trial: int) -> int:
    """The episode seed of one trial: the same for every policy, stable across runs.

    A visual-only condition (background, lighting, viewpoint) or an interface
    condition (diagonal_moves, step_2cm) takes the seed of the default condition, so its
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
    protocol: EpisodeProtocol = EpisodeProtocol.UNTIL_DONE   # the run's, in every row
    record_rate: float | None = None  # Hz of the dense record (data/dense.py); None: none

    @property
    def key(self) -> tuple:
        return row_key(self.policy.text, self.cell.task, self.cell.condition, self.trial, self.seed,
                       self.cell.scenario)


def row_key(policy, task, condition, trial, seed, scenario="") -> tuple:
    return (policy, task, condition, int(trial), int(seed), scenario or "")


def is_error(row: dict) -> bool:
    return row.get("reason") == "error"


def key_of(row: dict) -> tuple:
    return row_key(row["policy"], row["task"], row["condition"], row["trial"], row["seed"],
                   row.get("scenario", ""))


def plan_jobs(cells: list[Cell], policies: list[PolicySpec], trials: int, seed: int,
              first_seed: int,
              protocol: EpisodeProtocol = EpisodeProtocol.UNTIL_DONE,
              record_rate: float | None = None) -> list[Job]:
    jobs = []
    suffix = "" if seed == first_seed else f"_seed{seed}"
    for policy in policies:
        for cell in cells:
            for trial in range(trials):
                rig = (cell.scenario,) if cell.scenario else ()
                episode = Path("episodes", policy.slug, *rig, cell.task, cell.condition,
                               f"trial_{trial:02d}{suffix}")
                jobs.append(Job(policy, cell, trial, trial_seed(seed, cell.task, cell.condition, trial),
                                episode.as_posix(), protocol, record_rate))
    return jobs


class Scenarios:
    """The run's scenario (its --scenario-text laid over it) and those cells
    name, each loaded once per process."""

    def __init__(self, default_path, scenario_text: str = ""):
        self.default_path = str(default_path)
        self._cache = {"": (load_scenario(default_path, scenario_text), self.default_path)}

    def for_cell(self, cell: Cell):
        """(scenario, its path) of the cell."""
        if cell.scenario not in self._cache:
            path = resolve_scenario(cell.scenario)
            self._cache[cell.scenario] = (load_scenario(path), str(path))
        return self._cache[cell.scenario]


def run_trial(scenarios: Scenarios, job: Job, out: Path, vlm_settings=None) -> dict:
    """Run one trial and return its row. An exception, or an episode ended by the
    policy's model server failing, becomes a row with reason 'error' (not scored)."""
    folder = Path(out) / job.episode
    if folder.exists():                     # left by an interrupted run
        shutil.rmtree(folder)
    row = _row_head(job)
    start = time.perf_counter()
    try:
        scenario, scenario_path = scenarios.for_cell(job.cell)
        trial = prepare_trial(scenario, get_task(job.cell.task), job.cell.condition, job.seed)
        policy = make_column_policy(job.policy, trial, vlm_settings)
        result = run_episode(trial, policy, folder, scenario_path=scenario_path,
                             protocol=job.protocol, record_rate=job.record_rate)
    except RecordingError:
        raise  # the disk, not the trial, failed: stop the run; resuming reruns this trial
    except Exception as e:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            (folder / "error.txt").write_text(traceback.format_exc())
        except OSError as write_error:
            raise RecordingError(folder / "error.txt", write_error) from None
        kind = ERROR_INFRASTRUCTURE if isinstance(e, BackendError) else ERROR_HARNESS
        row.update(success=False, steps=steps_recorded(folder), shortest_steps=None,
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


def died_row(job: Job, exitcode) -> dict:
    """The error row of a trial whose worker process died under it."""
    return {**_row_head(job), "success": False, "steps": 0,
            "shortest_steps": None, "reason": "error", "error_kind": ERROR_WORKER_DIED,
            "detail": f"the worker process died during this trial (exit code {exitcode})",
            **_policy_numbers(None), "sim_time": None, "wall_time": None, "episode": job.episode}


def _row_head(job: Job) -> dict:
    row = {"policy": job.policy.text, "task": job.cell.task, "condition": job.cell.condition,
           "trial": job.trial, "seed": job.seed, "protocol": EpisodeProtocol(job.protocol).value}
    if job.cell.scenario:
        row["scenario"] = job.cell.scenario
    return row


def _policy_numbers(stats: dict | None) -> dict:
    stats = stats or {}
    usage = stats.get("usage") or {}
    return {"invalid_answers": int(stats.get("fallback_no_motion") or 0),
            "decisions": int(stats.get("controller_decisions") or 0),
            "model_calls": int(usage.get("calls") or 0),
            "tokens": int(usage.get("total_tokens") or 0),
            "cost_usd": usage.get("cost_usd")}
