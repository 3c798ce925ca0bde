"""The Franka hardware station against franky-sim: figures for docs/hardware.md.

    .venv/bin/python bench/bench_hardware.py [--rounds 2]

Starts franky-sim (a simulated FR3 speaking libfranka's protocol) on a
loopback address of its own, then runs through the real franky client and
the unchanged harness diagram:

1. unit accuracy and settle time: `rounds` x (MV_UP, MV_DOWN, MV_FWD, MV_BACK,
   MV_LEFT, MV_RIGHT) at the fine step (2 cm): |measured move - commanded|
   per unit, and the time each unit took to settle (wall seconds; the harness
   is paced at real time);
2. the driver's arm-loop period (p50/p99/max) while a policy call blocks the
   harness for 2 s (the arm holds meanwhile), against the same loop while the
   harness runs;
3. the time from Ctrl-C (SIGINT) during a 4 cm unit to the arm holding (the
   driver's stop motion finished), and the tool speed limit: the fastest tool
   speed the robot reported during the units.

franky-sim runs at 0.4-0.8x real time on a 2-core machine, which slows every
motion here by that factor; a real FR3 runs at 1x.
"""

from __future__ import annotations

import argparse
import os
import platform
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from franky_sim_helpers import franky_sim, franky_sim_scenario  # noqa: E402

from showharness_drake import interrupts  # noqa: E402
from showharness_drake.hardware_episode import HardwareEpisode  # noqa: E402
from showharness_drake.policy_registry import make_policy  # noqa: E402
from showharness_drake.tasks.registry import get_task  # noqa: E402
from showharness_drake.tasks.trial import prepare_trial  # noqa: E402

MOVES = ["MV_UP", "MV_DOWN", "MV_FWD", "MV_BACK", "MV_LEFT", "MV_RIGHT"]
BLOCK_S = 2.0


def _episode(scenario, tokens, progress=None, slow_step=None):
    task = get_task("block_to_plate")
    policy = make_policy("scripted", prepare_trial(scenario, task), tokens=tokens)
    if slow_step is not None:   # one policy call that thinks for BLOCK_S
        decide = policy.decide

        def slow(observation):
            if observation.step == slow_step:
                slow.window = [time.perf_counter()]
                time.sleep(BLOCK_S)
                slow.window.append(time.perf_counter())
            return decide(observation)
        slow.window = []
        policy.decide = slow
    return HardwareEpisode(scenario, task, policy, None, progress=progress), policy


def _percentiles(periods) -> str:
    ms = np.asarray(periods) * 1e3
    return (f"p50 {np.percentile(ms, 50):.2f} ms  p99 {np.percentile(ms, 99):.2f} ms  "
            f"max {ms.max():.2f} ms  ({len(ms)} loops)")


def accuracy(scenario, rounds: int) -> None:
    rows = []
    episode, _ = _episode(scenario, MOVES * rounds + ["DONE"], progress=rows.append)
    episode.run()
    errors, misses, settle = [], [], []
    for row in rows:
        if row.token == "DONE":
            continue
        moved = np.subtract(row.ee_pose_after[:3], row.ee_pose[:3])
        errors.append(np.linalg.norm(moved - np.asarray(row.result.applied_translation)))
        misses.append(np.linalg.norm(np.subtract(row.ee_pose_after[:3], row.ee_target[:3])))
        settle.append(row.settle_time)
    errors_mm, misses_mm = np.asarray(errors) * 1e3, np.asarray(misses) * 1e3
    print(f"unit accuracy ({len(errors)} units of 2 cm): |measured move - commanded move| mean "
          f"{errors_mm.mean():.2f} mm, max {errors_mm.max():.2f} mm; tool to setpoint when the "
          f"unit counted as settled (tolerance 1 mm): mean {misses_mm.mean():.2f} mm, max "
          f"{misses_mm.max():.2f} mm; timed out: {sum(r.timed_out for r in rows)}")
    print(f"settle time: mean {np.mean(settle):.2f} s, max {np.max(settle):.2f} s (wall, "
          "franky-sim's pace)")


def blocked_policy(scenario) -> None:
    episode, policy = _episode(scenario, ["MV_UP", "MV_DOWN", "MV_UP", "DONE"], slow_step=1)
    episode.run()
    driver = episode.station.arm_drivers["franka"]
    starts = np.asarray(driver.loop_starts)
    periods = np.diff(starts)
    begin, end = policy.decide.window
    inside = (starts[1:] >= begin) & (starts[1:] <= end)
    print(f"arm loop period while a policy call blocks {BLOCK_S:g} s: {_percentiles(periods[inside])}")
    print(f"arm loop period over the rest of the episode:        {_percentiles(periods[~inside])}"
          f"  (target {driver.io_period * 1e3:g} ms)")


def ctrl_c_to_hold(scenario) -> None:
    sent = []

    def interrupt_mid_unit(record):
        if record.step == 0:   # the next unit (a coarse 4 cm move) has just started
            sent.append(time.perf_counter() + 0.3)
            threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT)).start()
    episode, _ = _episode(scenario, ["MV_UP", "MV_DOWN@coarse", "DONE"], progress=interrupt_mid_unit)
    with interrupts.stop_signals_interrupt():
        try:
            episode.run()
            print("Ctrl-C to hold: the episode ended before the signal")
            return
        except KeyboardInterrupt:
            pass
    driver = episode.station.arm_drivers["franka"]
    stopped = [done for asked, done in driver.holds if done >= sent[0]]
    print(f"Ctrl-C to hold (stop motion finished, arm still): {stopped[0] - sent[0]:.3f} s")


def top_speed(scenario) -> None:
    """The tool's fastest speed in robot time: J(q) v from the joint velocities
    the robot reports, on the arm model."""
    from pydrake.multibody.tree import JacobianWrtVariable

    episode, _ = _episode(scenario, ["MV_UP@coarse", "MV_DOWN@coarse", "DONE"])
    driver = episode.station.arm_drivers["franka"]
    plant, tool = driver._plant, driver._tool
    context = plant.CreateDefaultContext()
    states, stop = [], threading.Event()

    def watch():
        while not stop.is_set():
            try:
                states.append(driver.read())
            except Exception:
                pass
            time.sleep(0.005)
    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    episode.run()
    stop.set()
    watcher.join()
    speeds = []
    for state in states:
        plant.SetPositions(context, state.q)
        J = plant.CalcJacobianTranslationalVelocity(
            context, JacobianWrtVariable.kV, tool, np.zeros(3), plant.world_frame(), plant.world_frame())
        speeds.append(np.linalg.norm(J @ state.v))
    print(f"fastest tool speed over two 4 cm units: {max(speeds):.3f} m/s (robot time; the "
          f"driver's limit {scenario.arms[0].driver.limits.max_tool_speed:g} m/s)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=2, help="rounds of the six 2 cm moves")
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores; franky-sim (MuJoCo FR3)")
    with tempfile.TemporaryDirectory() as tmp, franky_sim(Path(tmp)) as server:
        scenario = franky_sim_scenario(server.host, Path(tmp) / "frames")
        accuracy(scenario, args.rounds)
        blocked_policy(scenario)
        top_speed(scenario)
        ctrl_c_to_hold(scenario)


if __name__ == "__main__":
    main()
