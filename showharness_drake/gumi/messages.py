"""What GUMI takes from a page (a WebSocket message) or a script (an HTTP
body): one check per message, the same on both paths, so that a field means
one thing and a bad one is refused before anything changes (the open episode
stays open and recording).

A message is its kind plus a JSON object of fields. The WebSocket names the
kind in `type` ({"type": "new", "seed": 4}); HTTP in the route (/api/step,
/api/arm) or in /api/episode's `action`. Types are JSON's, strictly: the
string "false" is not a boolean, neither true nor 4.0 is a seed."""

from __future__ import annotations

import math

from showharness_drake.gumi.keys import CommandError, parse_command
from showharness_drake.gumi.takeover import DRIVING, PAUSED, TAKEN_OVER

MAX_SEED = 2 ** 32 - 1              # what every seeded generator of the stack accepts
STEP_SIZES = ("fine", "coarse")
STEP_METRES = (0.001, 0.1)
MODES = (DRIVING, PAUSED, TAKEN_OVER)


class MessageError(ValueError):
    """A message GUMI refuses; the text names the field and what it takes."""


def check_message(kind, fields: dict, arms: tuple[str, ...]) -> tuple[str, dict]:
    """The controller command (kind, arguments) a message asks for."""
    if not isinstance(kind, str) or kind not in _CHECKS:
        raise MessageError(f"unknown message {kind!r}; one of {', '.join(_CHECKS)}")
    check, allowed = _CHECKS[kind]
    unknown = sorted(set(fields) - allowed)
    if unknown:
        takes = ", ".join(sorted(allowed)) or "no fields"
        raise MessageError(f"{kind}: unknown field {unknown[0]!r} (it takes {takes})")
    return check(fields, arms)


def _step(fields, arms):
    command = fields.get("command", fields.get("tokens"))
    if not isinstance(command, str):
        raise MessageError(f'step needs "command": a string such as "w*3 a g", got {command!r}')
    try:
        return "step", {"units": parse_command(command, arms)}
    except CommandError as e:
        raise MessageError(str(e)) from None


def _arm(fields, arms):
    arm = fields.get("arm")
    if not isinstance(arm, str) or arm not in arms:
        raise MessageError(f"unknown arm {arm!r}; the arms are {', '.join(arms)}")
    return "arm", {"arm": arm}


def _step_size(fields, arms):
    value = fields.get("value")
    if value in STEP_SIZES:
        return "step_size", {"value": value}
    if not _is_number(value):
        raise MessageError(f"step size must be fine, coarse or metres, got {value!r}")
    low, high = STEP_METRES
    if not low <= value <= high:
        raise MessageError(f"a step of {value} m is outside {low}..{high}")
    return "step_size", {"value": float(value)}


def _mode(fields, arms):
    mode = fields.get("mode")
    if not isinstance(mode, str) or mode not in MODES:
        raise MessageError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    return "mode", {"mode": mode}


def _mark(fields, arms):
    if "success" not in fields or not isinstance(fields["success"], (bool, type(None))):
        raise MessageError('mark needs "success": true, false, or null (save without a mark), '
                           f"got {fields.get('success')!r}")
    return "mark", {"success": fields["success"]}


def _save(fields, arms):
    return "mark", {"success": None}


def _new(fields, arms):
    seed = fields.get("seed")
    if seed is not None and not (isinstance(seed, int) and not isinstance(seed, bool)
                                 and 0 <= seed <= MAX_SEED):
        raise MessageError(f"seed must be an integer 0..{MAX_SEED} (or null: the next one), "
                           f"got {seed!r}")
    return "new", {"seed": seed}


def _discard(fields, arms):
    return "discard", {}


def _is_number(value) -> bool:
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value))


_CHECKS = {
    "step": (_step, {"command", "tokens"}),       # `tokens`: the original tool's name
    "arm": (_arm, {"arm"}),
    "step_size": (_step_size, {"value"}),
    "mode": (_mode, {"mode"}),
    "mark": (_mark, {"success"}),
    "save": (_save, set()),
    "new": (_new, {"seed"}),
    "discard": (_discard, set()),
}
