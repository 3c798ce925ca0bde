"""Run the requested checks on the requested arms of a scenario."""

from __future__ import annotations

import argparse
import dataclasses
from typing import TYPE_CHECKING, Callable

from showharness_drake.analysis.criteria import Criteria

if TYPE_CHECKING:  # the checks import pydrake when they run, not when the CLI parses
    from showharness_drake.scenario import ArmConfig, Scenario


class AnalysisInputError(ValueError):
    pass


@dataclasses.dataclass
class Options:
    """How finely each check looks (CLI flags of the same names)."""

    stability_grid: int = dataclasses.field(default=3, metadata={
        "type": int, "help": "stability: operating points per axis of the workspace box, "
                             "plus home (0: home only)"})
    reach_stride: int = dataclasses.field(default=2, metadata={
        "type": int, "help": "reach: every Nth point of the fine-step lattice (1: all of it; "
                             "a 34k-cell box takes ~3 min)"})

    def __post_init__(self):
        if self.stability_grid < 0:
            raise AnalysisInputError(f"--stability-grid: must be 0 or more, got {self.stability_grid}")
        if self.reach_stride < 1:
            raise AnalysisInputError(f"--reach-stride: must be 1 or more, got {self.reach_stride}")


def _stability(scenario, arm, criteria, options):
    from showharness_drake.analysis.stability import check_stability
    return check_stability(scenario, arm, criteria, grid=options.stability_grid)


def _reach(scenario, arm, criteria, options):
    from showharness_drake.analysis.reachability import check_reach
    return check_reach(scenario, arm, criteria, stride=options.reach_stride)


def _units(scenario, arm, criteria, options):
    from showharness_drake.analysis.unit_response import check_units
    return check_units(scenario, arm, criteria)


def _gripper(scenario, arm, criteria, options):
    from showharness_drake.analysis.gripper import check_gripper
    return check_gripper(scenario, arm, criteria)


# name -> (what it checks, run(scenario, arm, criteria, options) -> result)
CHECKS: dict[str, tuple[str, Callable]] = {
    "stability": ("linearized closed loop at home and a grid of the workspace box", _stability),
    "reach": ("IK at every cell of the workspace box's lattice", _reach),
    "unit_response": ("one MV unit per direction and one ROTATE per axis from home, simulated "
                      "and against the linear model", _units),
    "gripper": ("the finger servo opening, and the force it holds a sphere with", _gripper),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """`analyze`'s flags for the checks, their criteria and their grids."""
    described = "; ".join(f"{name}: {what}" for name, (what, _) in CHECKS.items())
    parser.add_argument("--checks", help=f"comma list (default: all). {described}")
    options = parser.add_argument_group("how finely the checks look")
    for field in dataclasses.fields(Options):
        options.add_argument(f"--{field.name.replace('_', '-')}", type=field.metadata["type"],
                             default=field.default, help=field.metadata["help"])
    criteria = parser.add_argument_group(
        "criteria (default in brackets; a scenario's `analysis:` section sets its own, "
        "a flag overrides both)")
    for field in dataclasses.fields(Criteria):
        criteria.add_argument(f"--{field.name.replace('_', '-')}", type=float,
                              help=f"{field.metadata['help']} [{field.default}]")


def parse_checks(text: str | None) -> list[str]:
    if not text:
        return list(CHECKS)
    names = [n.strip() for n in text.split(",") if n.strip()]
    for name in names:
        if name not in CHECKS:
            raise AnalysisInputError(f"--checks: unknown check {name!r}; available: "
                                     f"{', '.join(CHECKS)}")
    if not names:
        raise AnalysisInputError("--checks: name at least one check")
    return list(dict.fromkeys(names))


def select_arms(scenario: Scenario, name: str | None) -> list[ArmConfig]:
    if name is None:
        return list(scenario.arms)
    try:
        return [scenario.arm(name)]
    except KeyError:
        raise AnalysisInputError(f"--arm: no arm {name!r} in this scenario "
                                 f"(arms: {', '.join(scenario.arm_names)})") from None


def run_checks(scenario: Scenario, arms: list[ArmConfig], checks: list[str], criteria: Criteria,
               options: Options, progress: Callable[[str], None] = lambda line: None,
               starting: Callable[[str], None] = lambda line: None) -> list:
    """Every check on every arm; `starting` hears of each stage before it runs
    (some take minutes), `progress` gets its verdict after."""
    results = []
    stages = [(arm, check) for arm in arms for check in checks]
    for number, (arm, check) in enumerate(stages, 1):
        starting(f"analyze {number}/{len(stages)}: {check} [{arm.name}]: {CHECKS[check][0]} ...")
        result = CHECKS[check][1](scenario, arm, criteria, options)
        progress(result.verdict())
        results.append(result)
    return results
