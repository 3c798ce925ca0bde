"""Loading a scenario from YAML text and an embodiment file on its own: the
tests' ways in (the package loads both from a scenario file)."""

from pathlib import Path

from showharness_drake.config_errors import load_typed
from showharness_drake.embodiment import EmbodimentSpec
from showharness_drake.scenario import Scenario


def load_scenario_text(text: str) -> Scenario:
    return load_typed(Scenario, text, root="scenario")


def load_embodiment(path: str | Path) -> EmbodimentSpec:
    return load_typed(EmbodimentSpec, Path(path), root="embodiment")
