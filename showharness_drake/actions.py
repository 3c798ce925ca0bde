"""The semantic action vocabulary shared by every policy, the interpreter and GUMI.

A policy chooses one `Action` per decision. An action is one unit (``MV_FWD``,
``ROTATE_CW`` about an axis, ``GRASP``...) or a composite diagonal: two
orthogonal translation units executed together in one step (``MV_FWD+MV_LEFT``).

Directions are *semantic*: they are read off the reference view (forward =
toward the image bottom, i.e. the viewer; left = image left; up = against
gravity), the convention of the paper's prompts, and only the embodiment's
R_E (see embodiment.py) maps them to robot motion.
"""

from __future__ import annotations

import dataclasses
import enum
import re

import numpy as np


class Unit(str, enum.Enum):
    MV_FWD = "MV_FWD"
    MV_BACK = "MV_BACK"
    MV_LEFT = "MV_LEFT"
    MV_RIGHT = "MV_RIGHT"
    MV_UP = "MV_UP"
    MV_DOWN = "MV_DOWN"
    ROTATE_CW = "ROTATE_CW"
    ROTATE_CCW = "ROTATE_CCW"
    GRASP = "GRASP"
    RELEASE = "RELEASE"
    DONE = "DONE"
    STILL = "STILL"


# Semantic frame: +x forward, +y left, +z up (mirror-imaged when read off a view).
MOVE_DIRECTIONS: dict[Unit, tuple[int, int, int]] = {
    Unit.MV_FWD: (1, 0, 0),
    Unit.MV_BACK: (-1, 0, 0),
    Unit.MV_LEFT: (0, 1, 0),
    Unit.MV_RIGHT: (0, -1, 0),
    Unit.MV_UP: (0, 0, 1),
    Unit.MV_DOWN: (0, 0, -1),
}
ROTATION_UNITS = (Unit.ROTATE_CW, Unit.ROTATE_CCW)
GRIPPER_UNITS = (Unit.GRASP, Unit.RELEASE)
ROTATION_AXES = ("x", "y", "z")
DEFAULT_ROTATION_AXIS = "z"

# Unit kinds as written into step logs (and the original rollout layout's `kind`).
KIND_MOVE = "move"
KIND_ROTATE = "rotate"
KIND_GRIPPER = "gripper"
KIND_DONE = "done"
KIND_STILL = "still"


class ActionParseError(ValueError):
    """A token is not part of the vocabulary (the message lists what is)."""


@dataclasses.dataclass(frozen=True)
class Action:
    """One semantic decision: a unit, a rotation about an axis, or a diagonal."""

    units: tuple[Unit, ...]
    axis: str | None = None  # only for ROTATE_CW / ROTATE_CCW

    def __post_init__(self):
        if not 1 <= len(self.units) <= 2:
            raise ActionParseError(f"an action has one or two units, got {len(self.units)}")
        if len(self.units) == 2:
            a, b = self.units
            if a not in MOVE_DIRECTIONS or b not in MOVE_DIRECTIONS:
                raise ActionParseError(
                    f"a composite action joins two MV_* units, got {a.value}+{b.value}")
            da, db = np.array(MOVE_DIRECTIONS[a]), np.array(MOVE_DIRECTIONS[b])
            if np.abs(da).argmax() == np.abs(db).argmax():
                raise ActionParseError(
                    f"a composite action needs two orthogonal directions, "
                    f"{a.value} and {b.value} share an axis")
        if self.units[0] in ROTATION_UNITS:
            if self.axis not in ROTATION_AXES:
                raise ActionParseError(
                    f"rotation axis must be one of {ROTATION_AXES}, got {self.axis!r}")
        elif self.axis is not None:
            raise ActionParseError(f"{self.units[0].value} takes no axis")

    @property
    def unit(self) -> Unit:
        return self.units[0]

    @property
    def token(self) -> str:
        """The canonical text form; `parse_action(a.token) == a`."""
        if self.is_rotation:
            return self.unit.value if self.axis == DEFAULT_ROTATION_AXIS else (
                f"{self.unit.value}:{self.axis}")
        return "+".join(u.value for u in self.units)

    @property
    def kind(self) -> str:
        if self.is_move:
            return KIND_MOVE
        if self.is_rotation:
            return KIND_ROTATE
        if self.is_gripper:
            return KIND_GRIPPER
        return KIND_DONE if self.unit is Unit.DONE else KIND_STILL

    @property
    def is_move(self) -> bool:
        return self.unit in MOVE_DIRECTIONS

    @property
    def is_composite(self) -> bool:
        return len(self.units) == 2

    @property
    def is_rotation(self) -> bool:
        return self.unit in ROTATION_UNITS

    @property
    def is_gripper(self) -> bool:
        return self.unit in GRIPPER_UNITS

    def translation_direction(self) -> np.ndarray:
        """d_a in the semantic frame: one step along each axis the action names."""
        d = np.zeros(3)
        for u in self.units:
            d += MOVE_DIRECTIONS.get(u, (0, 0, 0))
        return d

    def rotation_vector(self) -> np.ndarray:
        """r_a in the semantic frame.

        Clockwise is as seen looking from the positive end of the axis back at
        the origin (e.g. from above for z), i.e. a negative right-hand turn.
        """
        r = np.zeros(3)
        if self.is_rotation:
            r[ROTATION_AXES.index(self.axis)] = -1.0 if self.unit is Unit.ROTATE_CW else 1.0
        return r

    def __str__(self) -> str:
        return self.token


def _canonical_name(word: str) -> str:
    return word.strip().upper().replace("-", "_").replace(" ", "_")


_ROTATION_RE = re.compile(
    r"^(ROTATE_CCW|ROTATE_CW)(?:[:_(\s]+([XYZ])\)?)?$")


def vocabulary() -> list[str]:
    """Every token the parser accepts (composites are any two orthogonal MV_*)."""
    words = [u.value for u in Unit if u not in ROTATION_UNITS]
    for u in ROTATION_UNITS:
        words += [u.value] + [f"{u.value}:{a}" for a in ROTATION_AXES]
    return words


def parse_action(text: str) -> Action:
    """Parse one token: ``MV_FWD``, ``ROTATE_CW:x``, ``MV_FWD+MV_LEFT``, ``GRASP``...

    Case and surrounding whitespace are forgiven; everything else that is not
    in the vocabulary raises ActionParseError.
    """
    if not isinstance(text, str) or not text.strip():
        raise ActionParseError("empty action; expected one of " + ", ".join(vocabulary()))
    raw = text.strip()
    parts = [p for p in re.split(r"\s*\+\s*", raw)]
    if len(parts) == 2:
        return Action(tuple(_parse_single_unit(p, raw) for p in parts))
    if len(parts) > 2:
        raise ActionParseError(f"{raw!r}: a composite joins at most two MV_* units")
    name = raw.upper().replace("-", "_")
    m = _ROTATION_RE.match(name)
    if m:
        axis = (m.group(2) or DEFAULT_ROTATION_AXIS).lower()
        return Action((Unit(m.group(1)),), axis=axis)
    return Action((_parse_single_unit(raw, raw),))


def _parse_single_unit(word: str, whole: str) -> Unit:
    name = _canonical_name(word)
    try:
        unit = Unit(name)
    except ValueError:
        raise ActionParseError(
            f"unknown action {whole!r}; expected one of {', '.join(vocabulary())} "
            f"or two orthogonal MV_* joined by '+'") from None
    if unit in ROTATION_UNITS and word is not whole:
        raise ActionParseError(f"{whole!r}: rotations cannot be part of a composite")
    return unit


def single(unit: Unit, axis: str | None = None) -> Action:
    if unit in ROTATION_UNITS and axis is None:
        axis = DEFAULT_ROTATION_AXIS
    return Action((unit,), axis=axis)
