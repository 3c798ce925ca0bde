"""Packaged scenario texts with their arms' presets written in, for tests
that edit an arm's field in the text (a single-arm sim scenario, whose arm
item holds only its name, model instance and preset)."""

import re

from showharness_drake.paths import resolve_scenario
from showharness_drake.scenario_layers import preset_path


def inline_presets(text: str) -> str:
    """`text` with each `  preset: NAME` line that ends its arm item replaced
    by the preset file's lines (an item that overrides fields keeps its preset)."""
    def body(match):
        lines = preset_path(match.group(1), None, "preset").read_text().splitlines(keepends=True)
        return "".join("  " + line if line.strip() else line for line in lines)
    return re.sub(r"(?m)^  preset: (\S+)\n(?!  [\w#])", body, text)


def packaged_text(name: str) -> str:
    return inline_presets(resolve_scenario(name).read_text())
