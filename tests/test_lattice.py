import itertools
from collections import deque

import pytest

from showharness_drake.agent.policies.lattice import (
    CANDIDATE_MOVES, guarded_leg_steps, lattice_steps, next_move)


def bfs(start, goal, guard=None, bound=7, composites=True):
    """Plain breadth-first search over the same unit set, as ground truth."""
    seen = {start: 0}
    queue = deque([start])
    while queue:
        p = queue.popleft()
        if p == goal:
            return seen[p]
        for d, _ in CANDIDATE_MOVES[composites]:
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


@pytest.mark.parametrize("start,goal,guard", [
    ((0, 0, 4), (3, 2, -2), 1), ((0, 0, -2), (4, -3, -2), 1), ((2, 1, 5), (-3, 0, 0), 2),
    ((0, 0, 0), (0, 0, -3), 2), ((1, 1, -1), (-2, 3, 3), 0)])
@pytest.mark.parametrize("composites", [True, False])
def test_guarded_legs_match_search(start, goal, guard, composites):
    assert (guarded_leg_steps(start, goal, guard, composites)
            == bfs(start, goal, guard, composites=composites))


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
