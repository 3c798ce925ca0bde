"""Closed-loop figures: unit accuracy, oracle success and step count against
the shortest sequence, and speed on one core, for any scenario (the Franka,
the single Piper, the two-Piper rig). Prints a report; asserts nothing.

    python bench/bench_closed_loop.py [--seeds 20] [--out runs/bench] [--all-cores]
                                      [--scenario diagrams/franka_sim.yaml] [--renderer gl]
                                      [--task block_to_plate]

On a two-arm rig the unit figures are skipped (each arm is the single-arm
embodiment) and the oracle plays the rig's task (default tidy_the_table).

The GL renderer needs an X display: $DISPLAY, or Xvfb installed (the
renderer then starts one for the process); the report says which drew.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import statistics
import tempfile
import time
from importlib.metadata import version
from pathlib import Path

import numpy as np

from showharness_drake.agent.policies import ScriptedPolicy
from showharness_drake.data.episodes import read_episode
from showharness_drake.episode import run_episode
from showharness_drake.paths import DEFAULT_SCENARIO
from showharness_drake.policy_registry import make_policy
from showharness_drake.scenario import RENDERERS, controller_name, load_scenario
from showharness_drake.tasks import get_task
from showharness_drake.tasks.trial import prepare_trial


def rows_of(folder: Path):
    return read_episode(folder).steps


def unit_accuracy(scenario, out: Path) -> None:
    moves = ["MV_FWD", "MV_BACK", "MV_LEFT", "MV_RIGHT", "MV_UP", "MV_DOWN"]
    rotations = ["ROTATE_CW", "ROTATE_CCW", "ROTATE_CW:x", "ROTATE_CCW:y"]
    print(f"\n== one unit (fine step 2 cm, rotation 15 deg), "
          f"{controller_name(scenario.arms[0].controller)} ==")
    print(f"{'unit':12s} {'along (cm)':>10s} {'off-axis (mm)':>13s} {'settle (s)':>10s}")
    run_episode(prepare_trial(scenario, get_task("block_to_plate")),
                ScriptedPolicy(moves + rotations), out / "units")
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


def oracle_suite(scenario, task_name: str, seeds: int, out: Path) -> None:
    task = get_task(task_name)
    views = len(scenario.cameras)
    print(f"\n== oracle on {task_name}, {seeds} seeds ==")
    print("'all': everything run_episode costs (building the diagram, the renderer's first")
    print("frame, the loop, writing the PNGs and video); 'loop': the closed loop alone")
    print("(AdvanceTo less the recorder's share): policy, interpreter, control, physics,")
    print(f"all {views} 256x256 views rendered at every decision.")
    print("'cpu': the process's CPU seconds for the whole episode (all threads): on a shared")
    print("machine it is what an idle core would take, where wall time counts the neighbours.")
    print(f"{'seed':>4s} {'ok':>3s} {'steps':>5s} {'shortest':>8s} {'ratio':>5s} {'sim s':>6s} "
          f"{'all s':>6s} {'loop s':>6s} {'x real':>6s} {'(loop)':>6s} {'dec/s':>6s} {'(loop)':>6s} "
          f"{'cpu s':>6s} {'x real':>6s}")
    results, totals, cpus = [], [], []
    for seed in range(seeds):
        start, cpu_start = time.perf_counter(), time.process_time()
        trial = prepare_trial(scenario, task, seed=seed)
        r = run_episode(trial, make_policy("oracle", trial), out / f"oracle_{seed:02d}")
        total = time.perf_counter() - start  # with closing the video
        cpu = time.process_time() - cpu_start
        cpus.append(cpu)
        loop = r.timing["loop"] - r.timing["recording"]
        results.append(r)
        totals.append(total)
        shortest = r.shortest_steps or 0   # none for the two-arm oracle
        ratio = r.steps / shortest if shortest else float("nan")
        print(f"{seed:4d} {'yes' if r.success else 'NO':>3s} {r.steps:5d} {shortest:8d} "
              f"{ratio:5.2f} {r.sim_time:6.1f} {total:6.2f} {loop:6.2f} "
              f"{r.sim_time / total:6.2f} {r.sim_time / loop:6.2f} {r.steps / total:6.1f} "
              f"{r.steps / loop:6.1f} {cpu:6.2f} {r.sim_time / cpu:6.2f}"
              + ("" if r.success else f"  {r.reason}: {r.detail}"), flush=True)
    ok = sum(r.success for r in results)
    ratios = [r.steps / r.shortest_steps for r in results if r.success and r.shortest_steps] or [
        float("nan")]
    sim = sum(r.sim_time for r in results)
    steps = sum(r.steps for r in results)
    loop = sum(r.timing["loop"] - r.timing["recording"] for r in results)
    mean = lambda key: statistics.mean(r.timing[key] for r in results)
    print(f"renderer: {results[0].renderer}")
    print(f"success {ok}/{seeds}; steps/shortest max {max(ratios):.2f} mean "
          f"{statistics.mean(ratios):.2f}; wall per episode mean {statistics.mean(totals):.2f}s "
          f"max {max(totals):.2f}s")
    print(f"real-time factor per CPU second (all in): {sim / sum(cpus):.2f}")
    print(f"real-time factor: {sim / sum(totals):.2f} all in, {sim / loop:.2f} closed loop alone; "
          f"decisions per wall second: {steps / sum(totals):.1f} all in, {steps / loop:.1f} loop")
    print(f"one-off per episode (mean): build {mean('build'):.2f}s, renderer's first frame "
          f"{mean('first_frame'):.2f}s, recording {mean('recording'):.2f}s in the loop + "
          f"{statistics.mean(t - r.wall_time for t, r in zip(totals, results)):.2f}s closing")


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--out", help="keep the episode folders here")
    parser.add_argument("--scenario", default=str(DEFAULT_SCENARIO),
                        help="scenario YAML or name (franka_sim, piper_sim, agilex_dual_sim)")
    parser.add_argument("--task", help="the oracle's task (default: block_to_plate, "
                                       "tidy_the_table on a two-arm rig)")
    parser.add_argument("--renderer", choices=RENDERERS,
                        help="override the scenario's renderer (auto | vtk | gl)")
    parser.add_argument("--all-cores", action="store_true",
                        help="do not pin the process (and the renderer's threads) to one core")
    args = parser.parse_args()
    cores = "all cores"
    if not args.all_cores:
        core = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {core})
        cores = f"pinned to core {core}"
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores "
          f"({cores}), Python {platform.python_version()}, Drake {version('drake')}")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.out) if args.out else Path(tmp)
        start = time.perf_counter()
        scenario = load_scenario(args.scenario)
        if args.renderer:
            scenario = dataclasses.replace(scenario, renderer=args.renderer)
        print(f"scenario: {args.scenario}, renderer choice: {scenario.renderer}")
        if len(scenario.arms) == 1:
            unit_accuracy(scenario, out)
        task = args.task or ("block_to_plate" if len(scenario.arms) == 1 else "tidy_the_table")
        oracle_suite(scenario, task, args.seeds, out)
        print(f"\nbenchmark wall time {time.perf_counter() - start:.0f}s")


if __name__ == "__main__":
    main()
