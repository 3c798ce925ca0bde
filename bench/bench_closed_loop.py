"""Closed-loop figures for issue 2: unit accuracy, oracle success and step
count against the shortest sequence, and speed. Prints a report; asserts nothing.

    python bench/bench_closed_loop.py [--seeds 20] [--out runs/bench]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from showharness_drake.agent.policies import OraclePolicy, ScriptedPolicy
from showharness_drake.episode import run_episode
from showharness_drake.paths import DEFAULT_SCENARIO
from showharness_drake.scenario import load_scenario
from showharness_drake.tasks import get_task


def rows_of(folder: Path):
    return [json.loads(line) for line in (folder / "steps.jsonl").read_text().splitlines()]


def unit_accuracy(out: Path) -> None:
    scenario = load_scenario(DEFAULT_SCENARIO)
    moves = ["MV_FWD", "MV_BACK", "MV_LEFT", "MV_RIGHT", "MV_UP", "MV_DOWN"]
    rotations = ["ROTATE_CW", "ROTATE_CCW", "ROTATE_CW:x", "ROTATE_CCW:y"]
    print("\n== one unit (fine step 2 cm, rotation 15 deg), Cartesian impedance ==")
    print(f"{'unit':12s} {'along (cm)':>10s} {'off-axis (mm)':>13s} {'settle (s)':>10s}")
    run_episode(scenario, get_task("block_to_plate"), ScriptedPolicy(moves + rotations), 0,
                out / "units")
    rows = rows_of(out / "units")
    from pydrake.math import RollPitchYaw
    for r in rows[:len(moves)]:
        d = np.subtract(r["ee_pose_after"][:3], r["ee_pose"][:3])
        axis = np.array(r["result"]["commanded_translation"]) / 0.02  # motion frame
        along = d @ axis
        off = np.linalg.norm(d - along * axis)
        print(f"{r['token']:12s} {along * 100:10.2f} {off * 1000:13.2f} {r['settle_time']:10.2f}")
    for r in rows[len(moves):len(moves) + len(rotations)]:
        R0 = RollPitchYaw(r["ee_pose"][3:]).ToRotationMatrix()
        R1 = RollPitchYaw(r["ee_pose_after"][3:]).ToRotationMatrix()
        angle = np.degrees(R0.InvertAndCompose(R1).ToAngleAxis().angle())
        shift = np.linalg.norm(np.subtract(r["ee_pose_after"][:3], r["ee_pose"][:3]))
        print(f"{r['token']:12s} {angle:8.2f} deg {shift * 1000:11.2f} {r['settle_time']:10.2f}")


def oracle_suite(seeds: int, out: Path) -> None:
    scenario = load_scenario(DEFAULT_SCENARIO)
    task = get_task("block_to_plate")
    print(f"\n== oracle on block_to_plate, {seeds} seeds ==")
    print(f"{'seed':>4s} {'ok':>3s} {'steps':>5s} {'shortest':>8s} {'ratio':>5s} "
          f"{'sim s':>6s} {'wall s':>6s} {'x real':>6s} {'dec/s':>6s}")
    results = []
    for seed in range(seeds):
        r = run_episode(scenario, task, OraclePolicy(scenario.embodiment, task.goal), seed,
                        out / f"oracle_{seed:02d}")
        results.append(r)
        print(f"{seed:4d} {'yes' if r.success else 'NO':>3s} {r.steps:5d} {r.shortest_steps:8d} "
              f"{r.steps / r.shortest_steps:5.2f} {r.sim_time:6.1f} {r.wall_time:6.1f} "
              f"{r.sim_time / r.wall_time:6.2f} {r.steps / r.wall_time:6.1f}"
              + ("" if r.success else f"  {r.reason}: {r.detail}"), flush=True)
    ok = sum(r.success for r in results)
    ratios = [r.steps / r.shortest_steps for r in results if r.success]
    wall = [r.wall_time for r in results]
    print(f"success {ok}/{seeds}; steps/shortest max {max(ratios):.2f} mean "
          f"{statistics.mean(ratios):.2f}; wall per episode mean {statistics.mean(wall):.1f}s "
          f"max {max(wall):.1f}s; real-time factor {sum(r.sim_time for r in results) / sum(wall):.2f}; "
          f"decisions per wall second {sum(r.steps for r in results) / sum(wall):.1f}")


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--out", help="keep the episode folders here")
    args = parser.parse_args()
    print(f"machine: {platform.processor() or platform.machine()}, "
          f"{__import__('os').cpu_count()} cores, Python {platform.python_version()}")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.out) if args.out else Path(tmp)
        start = time.perf_counter()
        unit_accuracy(out)
        oracle_suite(args.seeds, out)
        print(f"\nbenchmark wall time {time.perf_counter() - start:.0f}s")


if __name__ == "__main__":
    main()
