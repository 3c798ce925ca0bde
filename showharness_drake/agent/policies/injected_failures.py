"""Injected grasp failures for recovery demonstrations (`oracle:recover`).

The paper's fine-tuning data carries 19 grasp-recovery episodes: the gripper
closes short of, past or beside the grasp point, comes up empty, lifts and
goes back for the object. The oracle plays them when handed a
FailureSchedule: for each pick-and-place goal it draws, with probability
`rate`, one failure, seeded by the trial seed (and a salt per arm), so a run
is reproducible:

- missed_grasp: the approach ends a few lattice cells to one side of the
  grasp point (across the fingers' closing direction, far enough that they
  close on nothing), the GRASP comes up empty;
- slip: the hand opens (RELEASE) once it has lifted the object SLIP_LIFT_CELLS
  cells off its grasp height, and the object drops back onto the table.

The oracle then notices as a person would, from the finger width (an empty
close) or from where the object is (out of the hand), and recovers with the
normal units: RELEASE, lift, re-approach, GRASP. The units of the injected
failure carry info {"injected": kind} in steps.jsonl and the recovery's
first unit {"recovery": "empty_grasp" | "lost_grasp"}, so an export can keep
only the corrective segment, as the paper's trimmed episodes do; the
episode's policy_stats lists every injection (`injected_failures`).
"""

from __future__ import annotations

import math

import numpy as np

MISSED_GRASP, SLIP = "missed_grasp", "slip"
FAILURE_KINDS = (MISSED_GRASP, SLIP)
SLIP_LIFT_CELLS = 2          # the object a couple of cells up: it drops back where it was
MISS_MARGIN = 0.02           # m beyond the object's footprint, across the fingers


class FailureSchedule:
    """Which goals get a failure, and which kind; one per goal at most."""

    def __init__(self, rate: float, kinds: tuple[str, ...] = FAILURE_KINDS, salt: int = 0):
        if not 0.0 <= rate <= 1.0:
            raise ValueError(f"failure rate {rate} is not between 0 and 1")
        unknown = sorted(set(kinds) - set(FAILURE_KINDS))
        if unknown or not kinds:
            raise ValueError(f"failure kinds {list(kinds)}: choose from {', '.join(FAILURE_KINDS)}")
        self.rate, self.kinds, self._salt = rate, tuple(kinds), salt
        self.reset(0)

    def reset(self, seed: int) -> None:
        self._rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, self._salt, 0x5EC0])
        self.log: list[dict] = []

    def draw(self) -> str | None:
        """The failure for the next goal, or None (both draws are made every
        time, so one goal's outcome does not shift the next one's)."""
        hit, pick = self._rng.random(), int(self._rng.integers(len(self.kinds)))
        return self.kinds[pick] if hit < self.rate else None

    def note(self, step: int, kind: str, goal: int) -> None:
        self.log.append({"step": step, "kind": kind, "goal": goal})


def miss_offset_cells(fingers_xy, footprint: float, cell: float, semantic_xy) -> list[tuple[int, int]]:
    """Lattice offsets (semantic x, y) that put the closing fingers beside the
    object: along the semantic horizontal axis most across the fingers'
    closing direction (world `fingers_xy`; `semantic_xy` the world directions
    of semantic x and y), both ways, far enough to clear the object."""
    n = math.ceil((footprint + MISS_MARGIN) / cell - 1e-9)
    f = np.asarray(fingers_xy, dtype=float)
    axis = int(np.argmin([abs(float(np.dot(f, np.asarray(a, dtype=float)))) for a in semantic_xy]))
    return [tuple(s * n if i == axis else 0 for i in (0, 1)) for s in (1, -1)]
