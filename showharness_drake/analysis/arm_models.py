"""The arm's own model, alone, as the scenario places it: for the checks that
need more than the controllers' control plant (the fingers' actuators). The
arm against itself is station/self_collision.py's, shared with the reach
check the interpreter runs."""

from __future__ import annotations

from pydrake.multibody.parsing import ModelDirectives, ProcessModelDirectives

from showharness_drake.scenario import ArmConfig, Scenario
from showharness_drake.station.parsing import make_parser


def add_arm_model(scenario: Scenario, arm: ArmConfig, plant):
    """Add the arm's model instance and its base weld from the scenario's own
    directives (so the instance has the scenario's name); its index."""
    directives = [d for d in scenario.directives
                  if (d.add_model and d.add_model.name == arm.model_instance)
                  or (d.add_weld and d.add_weld.child.startswith(arm.model_instance + "::"))]
    ProcessModelDirectives(ModelDirectives(directives=directives), plant,
                           make_parser(plant))
    return plant.GetModelInstanceByName(arm.model_instance)
