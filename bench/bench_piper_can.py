"""The Piper driver (station/hardware/piper.py) against the CAN-level Piper
double (showharness_drake/station/hardware/doubles/piper_can.py) on python-can's virtual bus, through the
real piper_sdk. Prints, for diagrams/piper_hardware.yaml's limits:

  - unit accuracy: 2 cm MV units along +-x, +-y, +-z from home, the tool's
    travel, off-axis error and distance from the setpoint, measured with the
    double's own kinematics;
  - settle time: command_pose() to the measured tool within the scenario's
    position tolerance and at rest;
  - the stream thread's period p50/p99/max while the caller blocks for 2 s,
    once sleeping (a policy waiting on HTTP) and once holding the GIL in a
    pure-Python loop (the worst case for a thread of the same process);
  - hold() to the stream holding: the call to the last changed joint target
    the double receives, mid-motion.

Asserts nothing; prints figures.

    python bench/bench_piper_can.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import time

import numpy as np

from pydrake.math import RigidTransform

from showharness_drake.paths import resolve_scenario
from showharness_drake.scenario import load_scenario
from showharness_drake.station.hardware import make_arm_driver
from showharness_drake.station.hardware.doubles.piper_can import PiperCanDouble

TCP_OFFSET = 0.120   # the Piper gripper's TCP out of the flange (models/agilex/README.md)
UNITS = {"+x": (0.02, 0, 0), "-x": (-0.02, 0, 0), "+y": (0, 0.02, 0), "-y": (0, -0.02, 0),
         "+z": (0, 0, 0.02), "-z": (0, 0, -0.02)}


def percentiles(values, *ps):
    return [float(np.percentile(values, p)) for p in ps]


def wait_settled(driver, X_goal, tolerance, speed_tolerance, timeout=5.0) -> float | None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        state = driver.read()
        if (np.linalg.norm(state.X_WT.translation() - X_goal.translation()) < tolerance
                and np.max(np.abs(state.v)) < speed_tolerance):
            return time.monotonic() - t0
        time.sleep(0.002)
    return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="units per direction, holds")
    args = parser.parse_args()

    scenario = load_scenario(resolve_scenario("piper_hardware"))
    arm = scenario.arms[0]
    arm.driver = dataclasses.replace(arm.driver, interface="virtual", channel="bench-piper")
    double = PiperCanDouble("bench-piper", arm.home).start()
    driver = make_arm_driver(scenario, arm)
    driver.connect()
    driver.enable()
    decision = scenario.decision
    print(f"machine: {platform.machine()}, {platform.processor() or '?'}, python {platform.python_version()}")
    print(f"driver: stream {arm.driver.stream_rate:g} Hz, joint speed "
          f"{arm.driver.limits.max_joint_speed_deg:g} deg/s, tool speed "
          f"{arm.driver.limits.max_tool_speed:g} m/s; double feedback 200 Hz")
    print(f"versions: {driver.versions()}")
    try:
        # Unit accuracy and settle time, each unit from home and back.
        home = driver.read().X_WT
        # The arm's base in the world: the double reports in its base frame.
        p_base = home.translation() - double.tool_pose(TCP_OFFSET)[:3, 3]
        travel, off_axis, settle, goal_error = [], [], [], []
        for name, dp in UNITS.items():
            for _ in range(args.repeats):
                before = double.tool_pose(TCP_OFFSET)[:3, 3]
                X_goal = RigidTransform(home.rotation(), home.translation() + dp)
                driver.command_pose(X_goal)
                took = wait_settled(driver, X_goal, decision.position_tolerance,
                                    decision.speed_tolerance)
                time.sleep(0.1)     # what the arm does after the unit counts as settled
                after = double.tool_pose(TCP_OFFSET)[:3, 3]
                goal_error.append(float(np.linalg.norm(after + p_base - X_goal.translation())))
                step = after - before
                axis = np.asarray(dp) / np.linalg.norm(dp)
                travel.append(float(step @ axis))
                off_axis.append(float(np.linalg.norm(step - (step @ axis) * axis)))
                settle.append(took if took is not None else float("nan"))
                driver.command_pose(home)
                wait_settled(driver, home, decision.position_tolerance, decision.speed_tolerance)
        travel_mm = np.array(travel) * 1000
        print(f"unit accuracy ({len(travel)} units of 20 mm, the double's DH kinematics): travel "
              f"{travel_mm.min():.2f}..{travel_mm.max():.2f} mm (mean {travel_mm.mean():.2f}), "
              f"off axis max {max(off_axis) * 1000:.2f} mm; the tool's distance from the "
              f"setpoint p50 {percentiles(goal_error, 50)[0] * 1000:.2f} mm, max "
              f"{max(goal_error) * 1000:.2f} mm (the IK's 0.1 mm box)")
        p50, p99 = percentiles(settle, 50, 99)
        print(f"settle time (within {decision.position_tolerance * 1000:g} mm, "
              f"{decision.speed_tolerance:g} rad/s): p50 {p50:.3f} s, p99 {p99:.3f} s, "
              f"max {max(settle):.3f} s")

        # The stream thread's period while the caller blocks for 2 s.
        for label, block in (("sleep", lambda: time.sleep(2.0)), ("gil-bound", _spin)):
            driver.stream_ticks.clear()
            driver.command_pose(RigidTransform(home.rotation(), home.translation() + (0, 0, 0.02)))
            block()
            periods = np.diff(np.array(driver.stream_ticks)) * 1000
            p50, p99 = percentiles(periods, 50, 99)
            print(f"stream period while the caller blocks 2 s ({label}): p50 {p50:.2f} ms, "
                  f"p99 {p99:.2f} ms, max {periods.max():.2f} ms (target "
                  f"{1000 / arm.driver.stream_rate:.2f} ms, {len(periods)} ticks)")
            driver.command_pose(home)
            wait_settled(driver, home, decision.position_tolerance, decision.speed_tolerance)

        # hold() to the stream holding, mid-motion: the first target the arm
        # receives after the call (every later one the same), and the arm at rest.
        first_held, at_rest = [], []
        for _ in range(args.repeats):
            driver.command_pose(RigidTransform(home.rotation(), home.translation() + (0, 0, 0.03)))
            time.sleep(0.1)
            t_hold = time.monotonic()
            driver.hold()
            rest, q_last = None, double.q
            while time.monotonic() - t_hold < 0.3:
                time.sleep(0.001)
                q = double.q
                if rest is None and np.array_equal(q, q_last):
                    rest = time.monotonic() - t_hold
                elif not np.array_equal(q, q_last):
                    rest = None
                q_last = q
            after = [(t, q) for t, q in list(double.joint_targets) if t > t_hold]
            if any(not np.array_equal(q, after[0][1]) for _, q in after):
                raise SystemExit("the stream did not hold after hold()")
            first_held.append(after[0][0] - t_hold)
            at_rest.append(rest)
            driver.command_pose(home)
            wait_settled(driver, home, decision.position_tolerance, decision.speed_tolerance)
        p50, p99 = percentiles(first_held, 50, 99)
        print(f"hold() mid-motion to the first held target at the arm: p50 {p50 * 1000:.1f} ms, "
              f"max {max(first_held) * 1000:.1f} ms; to the arm at rest: p50 "
              f"{percentiles(at_rest, 50)[0] * 1000:.1f} ms, max {max(at_rest) * 1000:.1f} ms "
              f"({len(first_held)} holds)")
    finally:
        driver.close()
        double.close()


def _spin(seconds: float = 2.0) -> None:
    end = time.monotonic() + seconds
    x = 0
    while time.monotonic() < end:
        x += 1


if __name__ == "__main__":
    main()
