"""Shortest unit sequences on the step lattice.

With a fine step f and a coarse step 2f, every translation unit moves the
setpoint by 1 or 2 lattice cells along one semantic axis, or (a composite
diagonal) by the same 1 or 2 cells along two axes at once. So the setpoint
lives on a lattice and the fewest units between two cells has a closed form:
`lattice_steps`. A "guarded leg" adds the one rule pick-and-place needs: the
hand may only move sideways while at or above a safe height, so it descends
onto and rises from its targets vertically. The oracle plays these shortest
sequences; the benchmark compares its step count against them.
`detour_move` is the same question when some cells are known to be blocked
(the arm's reach check refused a unit into them): a breadth-first search.
Every function takes `fine_only`: the same questions when every unit moves
by one cell (the fine step alone).
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from functools import lru_cache


def _pairs(counts) -> int:
    """Most disjoint pairs of items taken from different axes."""
    total = sum(counts)
    return min(total // 2, total - max(counts))


@lru_cache(maxsize=None)
def _lattice_steps_sorted(a: int, b: int, c: int) -> int:
    best = math.inf
    # Split each axis into q one-cell moves and p two-cell moves (q has the
    # axis's parity); moves of equal size on different axes pair up into
    # composites. Pairing within the ones and within the twos is independent.
    for q in itertools.product(range(a % 2, a + 1, 2), range(b % 2, b + 1, 2),
                               range(c % 2, c + 1, 2)):
        p = [(n - qi) // 2 for n, qi in zip((a, b, c), q)]
        best = min(best, sum(p) - _pairs(p) + sum(q) - _pairs(q))
    return int(best)


def lattice_steps(d, composites: bool = True, fine_only: bool = False) -> int:
    """Fewest units to move by the integer cell displacement `d` (3 axes),
    with or without composite diagonals."""
    if not composites:
        return sum(vertical_steps(v, fine_only) for v in d)
    counts = sorted(abs(int(v)) for v in d)
    if fine_only:        # a diagonal moves one cell on each of two axes
        return sum(counts) - _pairs(counts)
    return _lattice_steps_sorted(*counts)


def vertical_steps(dz: int, fine_only: bool = False) -> int:
    return abs(int(dz)) if fine_only else (abs(int(dz)) + 1) // 2


def guarded_leg_steps(p, target, guard: int, composites: bool = True,
                      fine_only: bool = False) -> int:
    """Fewest units from cell `p` to `target` when sideways motion is allowed
    only at heights >= `guard` (both ends of the unit)."""
    dx, dy = target[0] - p[0], target[1] - p[1]
    if dx == 0 and dy == 0:
        return vertical_steps(target[2] - p[2], fine_only)
    best = math.inf
    starts = [p[2]] if p[2] >= guard else [guard, guard + 1]
    for z_a in starts:
        rise = vertical_steps(z_a - p[2], fine_only)
        top = max(z_a, target[2], guard) + 2
        for z_w in range(guard, top + 1):
            cost = (rise + lattice_steps((dx, dy, z_w - z_a), composites, fine_only)
                    + vertical_steps(z_w - target[2], fine_only))
            best = min(best, cost)
    return int(best)


def candidate_moves(composites: bool = True, fine_only: bool = False):
    """Every translation unit as (cell displacement, size): singles, then
    (if allowed) composites, coarse before fine within each."""
    moves = []
    sizes = (1,) if fine_only else (2, 1)
    for k in sizes:
        for axis in range(3):
            for sign in (1, -1):
                d = [0, 0, 0]
                d[axis] = sign * k
                moves.append((tuple(d), k))
    if not composites:
        return moves
    for k in sizes:
        for a, b in ((0, 1), (0, 2), (1, 2)):
            for sa in (1, -1):
                for sb in (1, -1):
                    d = [0, 0, 0]
                    d[a], d[b] = sa * k, sb * k
                    moves.append((tuple(d), k))
    return moves


CANDIDATE_MOVES = {c: candidate_moves(c) for c in (True, False)}
FINE_MOVES = {c: candidate_moves(c, fine_only=True) for c in (True, False)}


def _moves(composites: bool, fine_only: bool):
    return (FINE_MOVES if fine_only else CANDIDATE_MOVES)[composites]


def next_move(p, target, guard: int, allowed=lambda cell: True, composites: bool = True,
              fine_only: bool = False):
    """A first unit of some shortest guarded sequence from `p`, as
    (displacement, size), or None when already there (or nothing helps)."""
    p = tuple(p)
    remaining = guarded_leg_steps(p, target, guard, composites, fine_only)
    if remaining == 0:
        return None
    for d, k in _moves(composites, fine_only):
        q = (p[0] + d[0], p[1] + d[1], p[2] + d[2])
        sideways = d[0] != 0 or d[1] != 0
        if sideways and (p[2] < guard or q[2] < guard):
            continue
        if not allowed(q):
            continue
        if guarded_leg_steps(q, target, guard, composites, fine_only) == remaining - 1:
            return d, k
    return None


class NoPath(Exception):
    """No sequence of units reaches the target through the allowed cells."""


def detour_move(p, target, guard: int, allowed, composites: bool = True,
                max_cells: int = 50_000, fine_only: bool = False):
    """A first unit of a fewest-units guarded sequence from `p` to `target`
    through cells `allowed` says yes to (it must bound the lattice: the
    workspace box), as (displacement, size); None when already there.
    Raises NoPath when the allowed cells do not connect them."""
    p, target = tuple(p), tuple(target)
    if p == target:
        return None
    if not allowed(target):
        raise NoPath(f"the target cell {target} is not allowed")
    first = {p: None}        # cell -> the first unit of the path that found it
    queue = deque([p])
    while queue:
        c = queue.popleft()
        for d, k in _moves(composites, fine_only):
            q = (c[0] + d[0], c[1] + d[1], c[2] + d[2])
            if q in first:
                continue
            if (d[0] != 0 or d[1] != 0) and (c[2] < guard or q[2] < guard):
                continue
            if not allowed(q):
                continue
            first[q] = (d, k) if c == p else first[c]
            if q == target:
                return first[q]
            if len(first) > max_cells:
                raise NoPath(f"more than {max_cells} cells searched")
            queue.append(q)
    raise NoPath(f"no path from {p} to {target} around the blocked cells")
