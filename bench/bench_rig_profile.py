"""Where the two-arm rig's closed loop spends its time, and an A/B of the
plant's contact settings, on one pinned core. Prints a report; asserts nothing.

    python bench/bench_rig_profile.py [--scenario agilex_dual_sim] [--task tidy_the_table]
                                      [--seed 0] [--variants base,approx=sap,...]

Split (cProfile with CPU time, one oracle episode): the C++ inside the
Simulator (the plant's discrete step, SceneGraph, the C++ controllers),
the cameras (their image ports evaluated when the DecisionSystem reads the
views: the render), and the Python systems (policy, interpreter, reach check,
per-unit IK, monitors, recorder). Variants change one plant setting (or,
`catalogue_bowl`, put the catalogue's 24-box bowl with compliant feet in place
of the rig's bowl) and replay the same trial; the physics differs, so each row says whether the
trial still succeeded and the figure is CPU seconds per simulated second.
`stiction=<m/s>` and `time_step=<s>` set those plant settings.
`point` (every contact as point contact) is for scale only: the objects'
compliant hydroelastic contact is what holds the grasps.
"""

from __future__ import annotations

import argparse
import copy
import cProfile
import dataclasses
import os
import platform
import pstats
import tempfile
import time
from importlib.metadata import version
from pathlib import Path

from showharness_drake.episode import run_episode
from showharness_drake.policy_registry import make_policy
from showharness_drake.scenario import load_scenario
from showharness_drake.tasks import get_task
from showharness_drake.tasks.catalogue import RECEPTACLES
from showharness_drake.tasks.dual import tidy_the_table_task
from showharness_drake.tasks.trial import prepare_trial

DEFAULT_VARIANTS = "base,catalogue_bowl,approx=sap,approx=similar,surface=triangle,point"


def variant_of(scenario, task, variant: str):
    """(scenario, task) with one setting changed."""
    config = copy.deepcopy(scenario.plant_config)
    if variant == "base":
        pass
    elif variant == "catalogue_bowl":
        if task.name != "tidy_the_table":
            raise SystemExit("error: --variants: catalogue_bowl is a variant of tidy_the_table")
        return scenario, tidy_the_table_task(RECEPTACLES["bowl"])
    elif variant.startswith("approx="):
        config.discrete_contact_approximation = variant.split("=", 1)[1]
    elif variant.startswith("surface="):
        config.contact_surface_representation = variant.split("=", 1)[1]
    elif variant == "point":
        config.contact_model = "point"
    elif variant.startswith(("stiction=", "time_step=")):
        name, value = variant.split("=", 1)
        setattr(config, "stiction_tolerance" if name == "stiction" else name, float(value))
    else:
        raise SystemExit(f"error: --variants: unknown variant {variant!r}")
    return dataclasses.replace(scenario, plant_config=config), task


def episode(scenario, task, seed, out: Path, profile: bool = False):
    profiler = cProfile.Profile(time.process_time) if profile else None
    cpu = time.process_time()
    if profiler:
        profiler.enable()
    trial = prepare_trial(scenario, task, seed=seed)
    result = run_episode(trial, make_policy("oracle", trial), out)
    if profiler:
        profiler.disable()
    return result, time.process_time() - cpu, profiler


def split(profiler, total: float) -> None:
    stats = pstats.Stats(profiler).stats
    advance = sum(v[2] for k, v in stats.items() if k[2].endswith("AdvanceTo}") or "AdvanceTo" in k[2])
    render = 0.0
    for (file, _, name), value in stats.items():
        if name == "<dictcomp>" and file.endswith("decision.py"):
            render += value[3]   # the views' Eval: the render engine drawing them
    build = sum(v[3] for k, v in stats.items() if k[2] == "build_harness")
    python = total - advance - render - build
    print(f"  C++ inside the simulator (plant step, SceneGraph, C++ systems): {advance:6.2f} s")
    print(f"  rendering the views:                                          {render:6.2f} s")
    print(f"  Python systems and the rest of the loop:                      {python:6.2f} s")
    print(f"  building the diagram:                                         {build:6.2f} s")


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--scenario", default="agilex_dual_sim")
    parser.add_argument("--task", default="tidy_the_table")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--variants", default=DEFAULT_VARIANTS)
    args = parser.parse_args()
    core = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {core})
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores "
          f"(pinned to core {core}), load average {os.getloadavg()[0]:.1f}, "
          f"Python {platform.python_version()}, Drake {version('drake')}")
    scenario, task = load_scenario(args.scenario), get_task(args.task)
    with tempfile.TemporaryDirectory() as tmp:
        result, cpu, profiler = episode(scenario, task, args.seed, Path(tmp) / "profile", True)
        print(f"\n== {args.scenario} / {args.task} seed {args.seed}: {result.steps} steps, "
              f"{result.sim_time:.1f} s simulated, {cpu:.2f} CPU s under cProfile ==")
        split(profiler, cpu)
        print(f"\n== plant settings, same trial (CPU s per simulated s; lower is faster) ==")
        for variant in args.variants.split(","):
            result, cpu, _ = episode(*variant_of(scenario, task, variant), args.seed,
                                     Path(tmp) / variant.replace("=", "_"))
            print(f"{variant:18s} {'ok' if result.success else 'FAILED':6s} {result.steps:4d} steps "
                  f"{result.sim_time:6.1f} sim s {cpu:7.2f} CPU s  {cpu / result.sim_time:.3f} "
                  f"({result.sim_time / cpu:.2f}x real time per CPU s)", flush=True)


if __name__ == "__main__":
    main()
