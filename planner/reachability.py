"""Reachability of one Catom under the motion rules, the others static: which cells, and a shortest way.

Every check of the placement search and every A* step of the firmware is a breadth-first search
over the cells a Catom may use, on the occupancy of the moment. :class:`ReachMemo` answers the
very same situation from memory, since the searches ask the same often; its owner (a run's
:class:`~.placement_search.PlanCache`) decides how long the answers live.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import cache

import numpy as np

from ..sim.lattice import Cell
from ..sim.motion_rules import EMPTY, OCCUPIED, MotionRules
from ..sim.world import StateArray
from .reach_tables import RegionTable, flat_rules

Reach = dict[Cell, int]  # reachable cell -> number of motions


def motion_targets(states: StateArray, rules: MotionRules, cell: Cell, no_pivot: frozenset[Cell]) -> list[Cell]:
    """Cells one motion from ``cell`` takes a Catom to, on pivots not in ``no_pivot``."""
    x, y, z = cell
    p = z & 1
    targets, pivots = rules.target_offsets[p], rules.pivot_offsets[p]
    out = []
    for k in rules.feasible_links(p, states.neighbourhood(rules, cell)):
        if no_pivot:
            po = pivots[k]
            if (x + po[0], y + po[1], z + po[2]) in no_pivot:
                continue
        o = targets[k]
        out.append((x + o[0], y + o[1], z + o[2]))
    return out


def _search(
    states: StateArray,
    rules: MotionRules,
    start: Cell,
    region: frozenset[Cell],
    blocked: frozenset[tuple[Cell, Cell]],
    refill: bool,
    no_pivot: frozenset[Cell],
    goal: Cell | None = None,
) -> tuple[RegionTable, list[list[int]], dict[int, int]]:
    """Breadth first from ``start`` in flat indices: the region's table, the indices reached at each depth (the start's
    first) and each one's parent.

    The order of discovery, hence every depth and parent, is that of a cell-by-cell breadth-first
    search asking :func:`motion_targets` (one static occupancy for every cell but the start, whose
    own motions never read its cell). Stops once ``goal`` is reached.
    """
    tables = flat_rules(states, rules)
    table = tables.region(states, region)
    flat = states.flat
    index = states.index(start)
    before = flat[index]
    flat[index] = EMPTY
    try:
        first = tables.moves(tables.parity(index), tables.neighbourhood(states, index))
        if refill:
            flat[index] = OCCUPIED
        rows = table.neighbourhoods(states)
    finally:
        flat[index] = before
    position, parity, width, known = table.position, table.parity, tables.width, tables.known
    avoid = tables.indices(states, no_pivot) if no_pivot else None
    denied = {(states.index(a), states.index(b)) for a, b in blocked} if blocked else None
    target = None if goal is None else states.index(goal)
    parent = {index: index}
    frontier = [index]
    levels = [frontier]
    while frontier:
        reached = []
        for i in frontier:
            if i == index:
                options = first
            else:
                row = position[i]
                at = row * width
                nb = rows[at : at + width]
                options = known[parity[row]].get(nb)
                if options is None:
                    tables.learn(table, rows)
                    options = known[parity[row]][nb]
            for dt, dp in options:
                t = i + dt
                if t in parent or t not in position:
                    continue
                if avoid is not None and i + dp in avoid or denied is not None and (i, t) in denied:
                    continue
                parent[t] = i
                reached.append(t)
                if t == target:
                    return table, [*levels, reached], parent
        frontier = reached
        levels.append(frontier)
    return table, levels, parent


def reachable(
    states: StateArray,
    rules: MotionRules,
    start: Cell,
    region: frozenset[Cell],
    blocked: frozenset[tuple[Cell, Cell]] = frozenset(),
    refill: bool = False,
    no_pivot: frozenset[Cell] = frozenset(),
) -> Reach:
    """Cells of ``region`` that one Catom in ``start`` reaches, the others static (``start`` is read as empty).

    ``blocked`` motions (source, target) are known to fail (a fault the Catom ran into). With
    ``refill`` the start cell is taken again as soon as the Catom has left it (the next Catom of a
    stream arrives there), so only the first motion may count on it being empty. Catoms in
    ``no_pivot`` are obstacles but never pivots: they may leave meanwhile, and since a motion
    needs nothing of the other cells but that they be empty, a way that pivots only on the others
    stays open when they go.
    """
    table, levels, _ = _search(states, rules, start, region, blocked, refill, no_pivot)
    return _depths(table, levels, start)


def _depths(table: RegionTable, levels: list[list[int]], start: Cell) -> Reach:
    cells, position = table.cells, table.position
    depth = {start: 0}
    for d in range(1, len(levels)):
        for i in levels[d]:
            depth[cells[position[i]]] = d
    return depth


@cache
def rule_window(region: frozenset[Cell], rules: MotionRules) -> frozenset[Cell]:
    """``region`` and every cell the motion rules read from a Catom in it."""
    return frozenset({(c[0] + o[0], c[1] + o[1], c[2] + o[2]) for c in region for o in rules.offsets(c[2] & 1)} | region)


class ReachMemo:
    """Reachability answers by (start, region, refill, occupancy the search reads): searches ask the same often.

    The key holds the states of every cell the rules may read from the region (and the
    ``no_pivot`` set), so an answer is reused only for the very same situation.
    """

    LIMIT = 20_000

    def __init__(self) -> None:
        self._answers: dict[tuple, Reach] = {}
        self._windows: dict[tuple, np.ndarray] = {}
        self._near: dict[tuple, int] = {}  # (key, goal) -> depth, of the searches that stopped at their goal
        self.hits = 0

    def _window(self, states: StateArray, rules: MotionRules, region: frozenset[Cell]) -> np.ndarray:
        key = (hash(region), states.layout, rules.variant.name)
        found = self._windows.get(key)
        if found is None:
            cells = rule_window(region, rules)
            found = np.array(sorted(map(states.index, states.in_grid(cells, movers=False))), dtype=np.intp)
            if len(self._windows) > 4096:
                self._windows.clear()
            self._windows[key] = found
        return found

    def _key(
        self,
        states: StateArray,
        rules: MotionRules,
        start: Cell,
        region: frozenset[Cell],
        refill: bool,
        no_pivot: frozenset[Cell],
    ) -> tuple:
        occupancy = states.flat[self._window(states, rules, region)].tobytes()
        return (start, refill, hash(region), hash(no_pivot), occupancy)

    def _keep(self, store: dict, key: tuple, value: object) -> None:
        if len(store) >= self.LIMIT:
            store.clear()
        store[key] = value

    def reach(
        self,
        states: StateArray,
        rules: MotionRules,
        start: Cell,
        region: frozenset[Cell],
        refill: bool,
        no_pivot: frozenset[Cell],
    ) -> Reach:
        """:func:`reachable` of ``start`` in ``region``, from memory when the very same situation was asked before."""
        key = self._key(states, rules, start, region, refill, no_pivot)
        found = self._answers.get(key)
        if found is not None:
            self.hits += 1
            return found
        found = reachable(states, rules, start, region, refill=refill, no_pivot=no_pivot)
        self._keep(self._answers, key, found)
        return found

    def distance(
        self,
        states: StateArray,
        rules: MotionRules,
        start: Cell,
        goal: Cell,
        region: frozenset[Cell],
        refill: bool,
        no_pivot: frozenset[Cell],
    ) -> float:
        """``reach(...).get(goal, inf)``, by a search that stops at ``goal`` when no answer is in memory.

        Breadth first, the goal's depth when it is met is its depth in the whole search; a search
        that never meets it is the whole search, and is kept as :meth:`reach`'s answer.
        """
        if goal == start:
            return 0
        key = self._key(states, rules, start, region, refill, no_pivot)
        found = self._answers.get(key)
        if found is not None:
            self.hits += 1
            return found.get(goal, math.inf)
        near = self._near.get((key, goal))
        if near is not None:
            self.hits += 1
            return near
        table, levels, parent = _search(states, rules, start, region, frozenset(), refill, no_pivot, goal)
        if states.index(goal) in parent:
            self._keep(self._near, (key, goal), len(levels) - 1)
            return len(levels) - 1
        self._keep(self._answers, key, _depths(table, levels, start))
        return math.inf

    def reach_stream(
        self,
        states: StateArray,
        rules: MotionRules,
        entry: Cell,
        region: frozenset[Cell],
        no_pivot: frozenset[Cell] = frozenset(),
    ) -> Reach:
        """Cells a Catom leaving ``entry`` reaches whether or not the next Catom of the stream arrives behind it."""
        alone = self.reach(states, rules, entry, region, False, no_pivot)
        followed = self.reach(states, rules, entry, region, True, no_pivot)
        return {c: d for c, d in alone.items() if c in followed}

    def stream_distance(
        self,
        states: StateArray,
        rules: MotionRules,
        entry: Cell,
        goal: Cell,
        region: frozenset[Cell],
        no_pivot: frozenset[Cell] = frozenset(),
    ) -> float:
        """``reach_stream(...).get(goal, inf)``, by searches that stop at ``goal`` (:meth:`distance`)."""
        alone = self.distance(states, rules, entry, goal, region, False, no_pivot)
        if alone == math.inf or self.distance(states, rules, entry, goal, region, True, no_pivot) == math.inf:
            return math.inf
        return alone


def shortest_path(
    states: StateArray,
    rules: MotionRules,
    start: Cell,
    goal: Cell,
    region: frozenset[Cell],
    blocked: frozenset[tuple[Cell, Cell]] = frozenset(),
    taken: Cell | None = None,
    no_pivot: frozenset[Cell] = frozenset(),
) -> list[Cell] | None:
    """A shortest cell path from ``start`` to ``goal`` inside ``region`` (breadth first), or None.

    ``taken`` is read as occupied but is no pivot (a cell about to be taken again, e.g. the entry
    the next Catom arrives at); ``no_pivot`` as in :func:`reachable`.
    """
    if start == goal:
        return [start]
    if taken is not None:
        no_pivot = no_pivot | {taken}
    filled = None if taken is None or taken == start else states.index(taken)
    held = None if filled is None else states.flat[filled]
    if filled is not None:
        states.flat[filled] = OCCUPIED
    try:
        table, _, parent = _search(states, rules, start, region, blocked, False, no_pivot, goal)
    finally:
        if filled is not None:
            states.flat[filled] = held
    end = states.index(goal)
    if end not in parent:
        return None
    cells, position = table.cells, table.position
    path = [goal]
    i = parent[end]
    while i != parent[i]:
        path.append(cells[position[i]])
        i = parent[i]
    path.append(start)
    return path[::-1]


def leaving_order(
    states: StateArray,
    rules: MotionRules,
    standing: Sequence[Cell],
    goal: Cell,
    region: frozenset[Cell],
    no_pivot: frozenset[Cell] = frozenset(),
) -> tuple[Cell, ...] | None:
    """An order in which the Catoms ``standing`` each reach ``goal`` in turn, the later ones still standing, or None.

    Tries ``standing``'s own order first, so an order that still works is kept. ``states`` is left as found.
    """
    if not standing:
        return ()
    for k, start in enumerate(standing):
        if goal not in reachable(states, rules, start, region, no_pivot=no_pivot):
            continue
        before = states.get(start)
        states.set(start, EMPTY)
        try:
            rest = leaving_order(states, rules, [*standing[:k], *standing[k + 1 :]], goal, region, no_pivot)
        finally:
            states.set(start, before)
        if rest is not None:
            return (start, *rest)
    return None
