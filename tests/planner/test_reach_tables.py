"""The bulk paths of the reachability search give the answers of the motion rules asked one cell and one link at a time."""

from __future__ import annotations

import itertools
import math
import random
from collections import deque

import numpy as np
import pytest

from catomnav.planner.reachability import ReachMemo, reachable, shortest_path
from catomnav.sim.lattice import Cell, Grid
from catomnav.sim.motion_rules import EMPTY, OCCUPIED, OUTSIDE, RULE_NAMES, MotionRules, motion_rules
from catomnav.sim.world import StateArray


@pytest.mark.parametrize("name", RULE_NAMES)
def test_bulk_rule_evaluation_allows_the_links_the_rule_allows_one_by_one(name: str) -> None:
    rules = motion_rules(name)
    rng = random.Random(7)
    for parity in (0, 1):
        width = len(rules.offsets(parity))
        rows = [
            bytes(rng.choices((EMPTY, OCCUPIED, OUTSIDE), weights=(1 - d, d, 0.05))[0] for _ in range(width))
            for d in (rng.uniform(0.05, 0.8) for _ in range(300))
        ]
        found = rules.feasible_links_many(parity, np.frombuffer(b"".join(rows), dtype=np.uint8).reshape(len(rows), width))
        expected = [tuple(k for k in range(len(rules.links)) if rules.allows(parity, s, k)) for s in rows]
        assert found == expected
        assert sum(map(bool, expected)) > 50  # the sample holds neighbourhoods with motions
        assert [rules.feasible_links(parity, s) for s in rows] == expected


def _one_by_one(
    states: StateArray,
    rules: MotionRules,
    start: Cell,
    region: frozenset[Cell],
    blocked: frozenset[tuple[Cell, Cell]],
    refill: bool,
    no_pivot: frozenset[Cell],
) -> dict[Cell, int]:
    """The search as the rules define it: breadth first, one cell's neighbourhood and one link at a time."""
    work = states.copy()
    work.set(start, EMPTY)
    depth = {start: 0}
    todo = deque([start])
    while todo:
        cell = todo.popleft()
        if refill and cell != start:
            work.set(start, OCCUPIED)
        x, y, z = cell
        p = z & 1
        for k in rules.feasible_links(p, work.neighbourhood(rules, cell)):
            po, to = rules.pivot_offsets[p][k], rules.target_offsets[p][k]
            target = (x + to[0], y + to[1], z + to[2])
            if (x + po[0], y + po[1], z + po[2]) in no_pivot or target not in region or target in depth:
                continue
            if (cell, target) not in blocked:
                depth[target] = depth[cell] + 1
                todo.append(target)
    return depth


@pytest.mark.parametrize("name", ["listing", "gillesaa"])
def test_flat_reachability_reaches_the_cells_in_the_order_and_depth_of_a_cell_by_cell_search(name: str) -> None:
    rules = motion_rules(name)
    rng = random.Random(3)
    checked = 0
    for _ in range(20):
        size = (rng.randint(4, 9), rng.randint(4, 9), rng.randint(4, 9))
        states = StateArray(Grid(size))
        cells = [(x, y, z) for x in range(size[0]) for y in range(size[1]) for z in range(size[2])]
        density = rng.uniform(0.3, 0.6)
        for cell in cells:
            if rng.random() < density:
                states.set(cell, OCCUPIED)
        region = frozenset(c for c in cells if rng.random() < 0.85) | {(-1, 0, 0)}  # a cell off the grid too
        for _ in range(6):
            start = rng.choice(cells)
            no_pivot = frozenset(rng.sample(cells, rng.randint(0, 15)))
            blocked = frozenset((rng.choice(cells), rng.choice(cells)) for _ in range(2))
            refill = rng.random() < 0.5
            before = states.flat.copy()
            found = reachable(states, rules, start, region, blocked, refill, no_pivot)
            assert list(found.items()) == list(_one_by_one(states, rules, start, region, blocked, refill, no_pivot).items())
            assert (states.flat == before).all()
            alone = reachable(states, rules, start, region, blocked, False, no_pivot)
            for goal in rng.sample(sorted(alone), min(2, len(alone))):
                path = shortest_path(states, rules, start, goal, region, blocked, no_pivot=no_pivot)
                assert path is not None and path[0] == start and path[-1] == goal and len(path) == alone[goal] + 1
                moved = states.copy()
                moved.set(start, EMPTY)  # the mover has left its cell
                for a, b in itertools.pairwise(path):
                    assert _one_by_one(moved, rules, a, region, blocked, False, no_pivot).get(b) == 1  # one motion
            checked += len(found) > 1
    assert checked > 30  # most searches went somewhere


def test_memo_distances_by_searches_that_stop_at_the_goal_are_those_of_whole_searches() -> None:
    """``ReachMemo.distance`` and ``stream_distance`` answer as ``reach(...).get(goal)`` and ``reach_stream``, asked
    before or after the whole search is in memory."""
    rules = motion_rules()
    rng = random.Random(5)
    finite = 0
    for _ in range(12):
        size = (rng.randint(5, 8), rng.randint(5, 8), rng.randint(5, 8))
        states = StateArray(Grid(size))
        cells = [(x, y, z) for x in range(size[0]) for y in range(size[1]) for z in range(size[2])]
        for cell in cells:
            if rng.random() < 0.45:
                states.set(cell, OCCUPIED)
        region = frozenset(c for c in cells if rng.random() < 0.8)
        for _ in range(5):
            start = rng.choice(cells)
            no_pivot = frozenset(rng.sample(cells, rng.randint(0, 10)))
            whole = reachable(states, rules, start, region, no_pivot=no_pivot)
            goals = rng.sample(sorted(whole), min(3, len(whole))) + rng.sample(cells, 2)  # some reached, some maybe not
            stream = ReachMemo().reach_stream(states, rules, start, region, no_pivot)
            first, later = ReachMemo(), ReachMemo()
            later.reach(states, rules, start, region, False, no_pivot)  # the whole search in memory first
            for goal in goals + [start]:
                expected = whole.get(goal, math.inf)
                assert first.distance(states, rules, start, goal, region, False, no_pivot) == expected
                assert first.distance(states, rules, start, goal, region, False, no_pivot) == expected  # from memory
                assert later.distance(states, rules, start, goal, region, False, no_pivot) == expected
                assert first.stream_distance(states, rules, start, goal, region, no_pivot) == stream.get(goal, math.inf)
                finite += expected < math.inf and goal != start
    assert finite > 10  # goals were met on the way, not only searches that never met them
