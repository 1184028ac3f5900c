"""A state array over a box of the grid reads, and lets the planners search, as one over the whole grid."""

from __future__ import annotations

import random

import pytest

from catomnav.planner.reachability import ReachMemo, reachable, shortest_path
from catomnav.sim.lattice import Grid
from catomnav.sim.motion_rules import DEFAULT_RULE, OCCUPIED, motion_rules
from catomnav.sim.world import StateArray

GRID = Grid((14, 12, 16))
BOX = ((3, 2, 5), (9, 8, 11))  # the box's lowest and highest cells


def _pair(seed: int) -> tuple[StateArray, StateArray]:
    """The same random occupancy of the box in a whole-grid array and a boxed one."""
    rng = random.Random(seed)
    whole, boxed = StateArray(GRID), StateArray(GRID, BOX)
    (x0, y0, z0), (x1, y1, z1) = BOX
    for cell in ((x, y, z) for x in range(x0, x1 + 1) for y in range(y0, y1 + 1) for z in range(z0, z1 + 1)):
        if rng.random() < 0.45:
            whole.set(cell, OCCUPIED)
            boxed.set(cell, OCCUPIED)
    return whole, boxed


def test_a_boxed_array_is_smaller_and_reads_every_cell_of_the_grid_and_beyond_as_the_whole_one():
    whole, boxed = _pair(1)
    assert boxed.flat.size < whole.flat.size / 3
    around = [(x, y, z) for x in range(-4, 18) for y in range(-4, 16) for z in range(-4, 20)]
    assert [boxed.get(c) for c in around] == [whole.get(c) for c in around]


def test_a_boxed_array_at_the_grid_border_reads_outside_beyond_it():
    whole, boxed = StateArray(GRID), StateArray(GRID, ((0, 0, 0), (4, 4, 4)))
    border = [(x, y, z) for x in range(-3, 8) for y in range(-3, 8) for z in range(-3, 8)]
    assert [boxed.get(c) for c in border] == [whole.get(c) for c in border]


@pytest.mark.parametrize("seed", [2, 3, 4])
def test_searches_over_a_boxed_array_find_what_they_find_over_the_whole_grid(seed: int):
    whole, boxed = _pair(seed)
    rules = motion_rules(DEFAULT_RULE)
    (x0, y0, z0), (x1, y1, z1) = BOX
    region = frozenset((x, y, z) for x in range(x0, x1 + 1) for y in range(y0, y1 + 1) for z in range(z0, z1 + 1))
    starts = sorted(c for c in region if whole.get(c) == OCCUPIED)[::7]
    reached = 0
    for start in starts:
        found = reachable(boxed, rules, start, region)
        assert found == reachable(whole, rules, start, region)
        reached += len(found)
        far = max(found, key=found.get)
        assert shortest_path(boxed, rules, start, far, region) == shortest_path(whole, rules, start, far, region)
        assert ReachMemo().reach(boxed, rules, start, region, False, frozenset()) == found
    assert reached > 2 * len(starts)  # some Catoms move


def test_writing_or_searching_outside_the_box_is_refused_rather_than_read_wrong():
    _, boxed = _pair(5)
    rules = motion_rules(DEFAULT_RULE)
    with pytest.raises(IndexError, match="outside the state array's box"):
        boxed.set((0, 0, 0), OCCUPIED)
    with pytest.raises(IndexError, match="outside the state array's box"):
        reachable(boxed, rules, (5, 5, 7), frozenset({(5, 5, 7), (12, 5, 7)}))
