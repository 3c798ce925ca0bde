import itertools
from collections import deque

import pytest

from showharness_drake.agent.policies.lattice import (
    CANDIDATE_MOVES, FINE_MOVES, NoPath, detour_move, guarded_leg_steps, lattice_steps, next_move)


def bfs(start, goal, guard=None, bound=7, composites=True, fine_only=False):
    """Plain breadth-first search over the same unit set, as ground truth."""
    seen = {start: 0}
    queue = deque([start])
    while queue:
        p = queue.popleft()
        if p == goal:
            return seen[p]
        for d, _ in (FINE_MOVES if fine_only else CANDIDATE_MOVES)[composites]:
            q = tuple(a + b for a, b in zip(p, d))
            if any(abs(v) > bound for v in q) or q in seen:
                continue
            if guard is not None and (d[0] or d[1]) and (p[2] < guard or q[2] < guard):
                continue
            seen[q] = seen[p] + 1
            queue.append(q)
    return None


@pytest.mark.parametrize("composites", [True, False])
@pytest.mark.parametrize("goal", list(itertools.product(range(-3, 5), range(-2, 4), range(-3, 3))))
def test_closed_form_matches_search(goal, composites):
    assert lattice_steps(goal, composites) == bfs((0, 0, 0), goal, composites=composites)
    assert (lattice_steps(goal, composites, fine_only=True)
            == bfs((0, 0, 0), goal, composites=composites, fine_only=True))


@pytest.mark.parametrize("start,goal,guard", [
    ((0, 0, 4), (3, 2, -2), 1), ((0, 0, -2), (4, -3, -2), 1), ((2, 1, 5), (-3, 0, 0), 2),
    ((0, 0, 0), (0, 0, -3), 2), ((1, 1, -1), (-2, 3, 3), 0)])
@pytest.mark.parametrize("composites", [True, False])
def test_guarded_legs_match_search(start, goal, guard, composites):
    assert (guarded_leg_steps(start, goal, guard, composites)
            == bfs(start, goal, guard, composites=composites))
    assert (guarded_leg_steps(start, goal, guard, composites, fine_only=True)
            == bfs(start, goal, guard, composites=composites, fine_only=True))


@pytest.mark.parametrize("composites", [True, False])
def test_fine_only_moves_are_one_cell_and_still_shortest(composites):
    p, goal, guard = (-3, -3, 3), (0, 0, 0), 2
    expected = guarded_leg_steps(p, goal, guard, composites, fine_only=True)
    assert expected == bfs(p, goal, guard, composites=composites, fine_only=True)
    count = 0
    while (move := next_move(p, goal, guard, composites=composites, fine_only=True)) is not None:
        assert move[1] == 1 and max(abs(v) for v in move[0]) == 1
        p = tuple(a + b for a, b in zip(p, move[0]))
        count += 1
    assert p == goal and count == expected
    # Round a blocked cell on the way, one cell at a time, never into it.
    blocked = (-1, -1, 3) if composites else (-2, -3, 3)
    allowed = lambda c: all(abs(v) <= 7 for v in c) and c != blocked
    p, count = (-3, -3, 3), 0
    while (move := detour_move(p, goal, guard, allowed, composites, fine_only=True)) is not None:
        assert move[1] == 1
        p = tuple(a + b for a, b in zip(p, move[0]))
        assert allowed(p)
        count += 1
    assert p == goal and count >= expected


def test_diagonals_shorten_sideways_moves():
    assert lattice_steps((4, 4, 0), composites=False) == 4
    assert lattice_steps((4, 4, 0), composites=True) == 2


@pytest.mark.parametrize("composites", [True, False])
def test_following_next_move_reaches_the_goal_in_the_shortest_count(composites):
    p, goal, guard = (0, 0, 6), (5, -3, -2), 1
    expected = guarded_leg_steps(p, goal, guard, composites)
    count = 0
    while (move := next_move(p, goal, guard, composites=composites)) is not None:
        assert composites or sum(1 for v in move[0] if v) == 1
        p = tuple(a + b for a, b in zip(p, move[0]))
        count += 1
    assert p == goal and count == expected


def _follow_detour(p, goal, guard, allowed, composites=True):
    count = 0
    while (move := detour_move(p, goal, guard, allowed, composites)) is not None:
        p = tuple(a + b for a, b in zip(p, move[0]))
        assert allowed(p)
        count += 1
    return p, count


@pytest.mark.parametrize("composites", [True, False])
def test_a_detour_with_nothing_blocked_is_as_short_as_the_closed_form(composites):
    inside = lambda c: all(abs(v) <= 7 for v in c)
    p, goal, guard = (0, 0, 6), (5, -3, -2), 1
    assert _follow_detour(p, goal, guard, inside, composites) == (
        goal, guarded_leg_steps(p, goal, guard, composites))


def test_a_detour_goes_round_a_blocked_wall_and_says_when_there_is_no_way():
    inside = lambda c: all(abs(v) <= 7 for v in c)
    # A wall across the way at x = 2..3 (a coarse unit cannot hop it), every
    # height up to 4.
    wall = lambda c: c[0] in (2, 3) and c[2] <= 4
    p, goal = _follow_detour((0, 0, 1), (5, 0, 1), 1, lambda c: inside(c) and not wall(c))
    assert p == (5, 0, 1)
    # Over the wall (z 5) and back down: longer than the straight leg.
    assert guarded_leg_steps((0, 0, 1), (5, 0, 1), 1) < _follow_detour(
        (0, 0, 1), (5, 0, 1), 1, lambda c: inside(c) and not wall(c))[1]
    sealed = lambda c: inside(c) and c[0] not in (2, 3)
    with pytest.raises(NoPath):
        detour_move((0, 0, 1), (5, 0, 1), 1, sealed)
    with pytest.raises(NoPath):
        detour_move((0, 0, 1), (2, 0, 1), 1, sealed)   # the target itself is blocked
