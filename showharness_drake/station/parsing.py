"""The station's model parser and the scenario's model directives: the one
place package:// URIs resolve (showharness_models), and where a directive's
failure becomes a StationBuildError naming it."""

from __future__ import annotations

from pydrake.multibody.parsing import ModelDirectives, Parser, ProcessModelDirectives
from pydrake.multibody.plant import MultibodyPlant

from showharness_drake.paths import MODELS_DIR
from showharness_drake.scenario import ArmConfig, Scenario


class StationBuildError(RuntimeError):
    pass


def make_parser(plant: MultibodyPlant) -> Parser:
    parser = Parser(plant)
    parser.package_map().AddPackageXml(str(MODELS_DIR / "package.xml"))
    return parser


def add_scenario_models(plant: MultibodyPlant, scenario: Scenario) -> None:
    """Every model and weld of the scenario's directives, into `plant`."""
    try:
        ProcessModelDirectives(ModelDirectives(directives=scenario.directives), plant,
                               make_parser(plant))
    except Exception as e:
        raise StationBuildError(f"scenario.directives: {e}") from None


def arm_model_directive(scenario: Scenario, arm: ArmConfig):
    for d in scenario.directives:
        if d.add_model and d.add_model.name == arm.model_instance:
            return d.add_model
    raise StationBuildError(
        f"arm {arm.name!r}: no add_model directive named {arm.model_instance!r}")


def arm_base_weld(scenario: Scenario, arm: ArmConfig):
    """The directive that welds the arm's base: where the arm stands (a
    hardware driver places its kinematics there too)."""
    for d in scenario.directives:
        if d.add_weld and d.add_weld.child.startswith(arm.model_instance + "::"):
            return d.add_weld
    raise StationBuildError(f"arm {arm.name!r}: no add_weld directive fixes its base")
