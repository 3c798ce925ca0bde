"""Loading a scenario from YAML text and an embodiment file on its own: the
tests' ways in (the package loads both from a scenario file)."""

from pathlib import Path

from showharness_drake.config_errors import load_tree, load_typed
from showharness_drake.embodiment import EmbodimentSpec
from showharness_drake.scenario import Scenario
from showharness_drake.scenario_layers import layered_tree


def load_scenario_text(text: str, override: str = "") -> Scenario:
    """As load_scenario does it for a file: presets, then `override`."""
    raw, text = layered_tree(text, override)
    return load_tree(Scenario, raw, "scenario", text)


def load_embodiment(path: str | Path) -> EmbodimentSpec:
    return load_typed(EmbodimentSpec, Path(path), root="embodiment")
