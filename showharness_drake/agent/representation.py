"""How the action alphabet is shown to the model (the Sec. 5.4 ablation).

names_conventions  unit names plus the text saying what each direction means (default)
names_only         unit names, no conventions text
symbols_conventions arbitrary symbols A1, A2, ... plus the conventions text written with them
symbols_only       arbitrary symbols and nothing else: the model has to probe what they do
In the symbol modes every unit name in the rendered prompt is replaced by its
symbol, and answers are mapped back to units before anything executes.
"""

from __future__ import annotations

import re

MODES = ("names_conventions", "names_only", "symbols_conventions", "symbols_only")


class Representation:
    def __init__(self, mode: str, units: tuple[str, ...]):
        if mode not in MODES:
            raise ValueError(f"unknown action representation {mode!r}; choose one of {MODES}")
        self.mode = mode
        self.units = tuple(units)
        self.symbolic = mode.startswith("symbols")
        self._to_shown = {u: (f"A{i + 1}" if self.symbolic else u) for i, u in enumerate(self.units)}
        self._to_unit = {v: k for k, v in self._to_shown.items()}
        self.shown = tuple(self._to_shown[u] for u in self.units)
        names = sorted(self.units, key=len, reverse=True)
        self._pattern = re.compile(r"(?<![A-Za-z0-9_])(" + "|".join(map(re.escape, names))
                                   + r")(?![A-Za-z0-9_])")

    def unit_of(self, shown: str) -> str:
        return self._to_unit[shown]

    def symbol_values(self) -> dict[str, str]:
        """Placeholders {MV_LEFT} ... for the conventions text."""
        return dict(self._to_shown)

    def translate(self, text: str) -> str:
        if not self.symbolic:
            return text
        return self._pattern.sub(lambda m: self._to_shown[m.group(1)], text)
