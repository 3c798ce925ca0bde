"""Trials per minute on the local and the Ray engines, the same cells on this
machine (the Ray overhead per trial), and the wall-time estimate for the
paper's whole grid on N workers with a model endpoint of a given latency.
Prints a report; asserts nothing.

    python bench/bench_engines.py [--suite cross_task] [--trials 2] [--workers 2]
                                  [--policy oracle] [--latency 2.0] [--calls-per-step 1.0]

Every engine runs the same (cell, trial) set into a folder of its own, each
Ray one on a fresh Ray started here with --workers CPUs (its start is timed
apart); the elapsed times include the workers' start (imports, scenario load).
"episode s" is a trial's own wall time (run_episode), "outside s" what a
worker slot spends per trial beyond it (worker start, scenario load,
scheduling, moving the row and the episode folder): the engine's overhead,
less sensitive than the elapsed time to other load on the machine. The
estimate takes the measured seconds per episode and adds one model call of
--latency seconds per --calls-per-step x steps.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import platform
import statistics
import tempfile
import time
from importlib.metadata import version
from pathlib import Path

from showharness_drake.eval import run_suite, suite_cells
from showharness_drake.eval.ray_engine import RayEngine
from showharness_drake.eval.suites import SUITES

# The paper's grid: every suite once (composition is inside capability, smoke
# is a check); each cell with GRID_TRIALS trials for GRID_COLUMNS columns
# (policies and plugin sets: e.g. 3 VLMs x the full harness and 3 ablations
# would be 12; 6 is a modest run).
GRID_SUITES = ("cross_task", "capability", "cross_env", "cross_embodiment", "multi_arm")
GRID_TRIALS = 10
GRID_COLUMNS = 6


def folder_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def run_engine(label, engine, cells, args, root: Path):
    out = root / label
    rows = run_suite(cells, [args.policy], trials=args.trials, seed=0, workers=args.workers,
                     out=out, progress=False, engine=engine)
    rate = rows.ran / rows.elapsed_s * 60
    sizes = [folder_bytes(out / r["episode"]) for r in rows]
    episode_s = statistics.mean(r["wall_time"] for r in rows)
    # What a worker slot spends per trial outside run_episode: its start
    # (imports, scenario load), scheduling, moving the row and the folder.
    rows.outside_s = args.workers * rows.elapsed_s / rows.ran - episode_s
    print(f"{label:16s} {rows.ran:6d} {rows.elapsed_s:9.1f} {rate:11.1f} {episode_s:10.2f} "
          f"{rows.outside_s:10.2f} {statistics.mean(sizes) / 1e6:11.2f}", flush=True)
    return rows


def clock(seconds: float) -> str:
    hours = seconds / 3600
    return f"{hours:.1f} h" if hours >= 1 else f"{seconds / 60:.0f} min"


def estimate(local_rows, args) -> None:
    cells = sum(len(SUITES[name]()) for name in GRID_SUITES)
    trials = cells * GRID_TRIALS * GRID_COLUMNS
    sim_s = statistics.mean(r["wall_time"] for r in local_rows)
    steps = statistics.mean(r["steps"] for r in local_rows)
    model_s = steps * args.calls_per_step * args.latency
    per_trial = sim_s + model_s
    print(f"\n== the paper grid: {cells} cells ({', '.join(GRID_SUITES)}) x {GRID_TRIALS} trials "
          f"x {GRID_COLUMNS} columns = {trials} trials ==")
    print(f"per trial: {sim_s:.1f} s simulation and recording (measured, one core) + "
          f"{steps:.0f} steps x {args.calls_per_step:g} calls x {args.latency:g} s latency = "
          f"{per_trial:.0f} s")
    print(f"{'workers':>8s} {'wall time':>10s} {f'endpoints at {args.cap} calls':>20s}")
    for n in (2, 16, 64, 256):
        # Each worker has at most one call in flight, so the endpoints must
        # serve n at once, or the model part of each trial stretches.
        print(f"{n:8d} {clock(trials * per_trial / n):>10s} {math.ceil(n / args.cap):20d}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--suite", default="cross_task")
    parser.add_argument("--trials", type=int, default=2, help="trials per cell")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--policy", default="oracle")
    parser.add_argument("--latency", type=float, default=2.0,
                        help="seconds per model call in the estimate")
    parser.add_argument("--calls-per-step", type=float, default=1.0,
                        help="model calls per executed unit in the estimate (action chunking "
                             "lowers it)")
    parser.add_argument("--cap", type=int, default=16,
                        help="concurrent calls one endpoint serves at its latency, in the estimate")
    parser.add_argument("--out", help="keep the runs here (default: a temporary folder)")
    args = parser.parse_args()
    cells = suite_cells(args.suite)

    import ray
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores; Python "
          f"{platform.python_version()}, drake {version('drake')}, ray {version('ray')}")
    print(f"{args.suite}: {len(cells)} cells x {args.trials} trials of {args.policy}, "
          f"{args.workers} workers\n")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.out or tmp)
        print(f"{'engine':16s} {'trials':>6s} {'elapsed s':>9s} {'trials/min':>11s} "
              f"{'episode s':>10s} {'outside s':>10s} {'episode MB':>11s}")
        local = run_engine("local", None, cells, args, root)
        remote, starts = {}, []
        for transfer in ("archive", "shared"):
            # A fresh Ray each time: its workers start cold, as the local pool's do.
            start = time.perf_counter()
            ray.init(num_cpus=args.workers, include_dashboard=False, logging_level=logging.WARNING)
            starts.append(time.perf_counter() - start)
            try:
                remote[transfer] = run_engine(f"ray ({transfer})",
                                              RayEngine(episode_transfer=transfer), cells, args, root)
            finally:
                ray.shutdown()
    print(f"\nray.init of a {args.workers}-CPU local Ray: {statistics.mean(starts):.1f} s (not in "
          "the figures above; a cluster is started once)")
    for transfer, rows in remote.items():
        print(f"Ray overhead ({transfer}): {rows.outside_s - local.outside_s:+.2f} worker-seconds "
              f"per trial outside the episode, beyond the local pool's")
        same = [(r["seed"], r["success"], r["steps"]) for r in rows] == \
               [(r["seed"], r["success"], r["steps"]) for r in local]
        print(f"  same seeds, successes and steps as local: {same}")
    estimate(local, args)


if __name__ == "__main__":
    main()
