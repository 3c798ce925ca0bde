"""How the action alphabet is shown to the model (the Sec. 5.4 ablation).

As in the paper, only the six translational units vary; GRASP, RELEASE, DONE
and the rotations keep their names in every setting.

names_conventions   unit names plus the text saying what each direction means (default)
names_only          unit names and nothing that says what a move does (setting B)
symbols_conventions arbitrary symbols A1..A6 plus the conventions text written with them
symbols_only        arbitrary symbols and nothing that says what they do: the agent
                    probes them and records what it learns (setting D)
In the symbol modes every move name in the rendered prompt is replaced by its
symbol (a diagonal MV_FWD+MV_LEFT becomes A1+A3), and answers are mapped back
to units before anything executes. Without conventions (B and D,
`hides_meaning`) every text that would give a move's physical effect is left
out or given in a form that names no direction for a unit: the conventions,
the direction rules, the MV_UP rules and the plugins' `_no_meaning` variants.
So B is D with names: they differ only in the names and D's probing (`probes`).
"""

from __future__ import annotations

import re

MODES = ("names_conventions", "names_only", "symbols_conventions", "symbols_only")
MOVE_UNITS = ("MV_FWD", "MV_BACK", "MV_LEFT", "MV_RIGHT", "MV_UP", "MV_DOWN")
# Setting D shows the model the reference view before its newest move under this suffix.
BEFORE_SUFFIX = "_before"


class Representation:
    def __init__(self, mode: str, units: tuple[str, ...]):
        if mode not in MODES:
            raise ValueError(f"unknown action representation {mode!r}; choose one of {MODES}")
        self.mode = mode
        self.units = tuple(units)
        self.symbolic = mode.startswith("symbols")
        self.hides_meaning = mode.endswith("_only")
        # Setting D: the agent is told to find out what the symbols do.
        self.probes = mode == "symbols_only"
        moves = [u for u in MOVE_UNITS if u in self.units]
        self._symbol = {u: (f"A{i + 1}" if self.symbolic else u) for i, u in enumerate(moves)}
        self._to_shown = {u: "+".join(self._symbol.get(part, part) for part in u.split("+"))
                          for u in self.units}
        self._to_unit = {v: k for k, v in self._to_shown.items()}
        self.shown = tuple(self._to_shown[u] for u in self.units)
        # The symbols of the translational units, in order (empty with names).
        self.move_symbols = tuple(self._symbol[u] for u in moves) if self.symbolic else ()
        self._pattern = re.compile(r"(?<![A-Za-z0-9_])(" + "|".join(map(re.escape, moves))
                                   + r")(?![A-Za-z0-9_])")

    def unit_of(self, shown: str) -> str:
        return self._to_unit[shown]

    def symbol_values(self) -> dict[str, str]:
        """Placeholders {MV_LEFT} ... for the conventions text."""
        return dict(self._symbol)

    def translate(self, text: str) -> str:
        if not self.symbolic:
            return text
        return self._pattern.sub(lambda m: self._symbol[m.group(1)], text)
