"""Planning on a gathered graph: what the gather-graph A* baselines know of the structure, and their plans.

The mobile Catom of these baselines knows the structure only through the records its gathers brought
back (each answering Catom's cell, its connectors that touch a module, its broken connectors) and
through its own contacts. :class:`GatheredGraph` rebuilds from them the cell states the motion rules
read and the faults the broken masks show, and plans with :func:`~catomnav.planner.astar.astar`:

* a cell is occupied if a Catom answered from it, or a record's contact mask or the mover's own
  contacts say so; any other cell reads as empty (as in a Catom's local view);
* only a Catom that answered can be a pivot: one that did not (dead, or beyond the gather's reach)
  still fills its cell, but nothing is known of its connectors;
* a connector in a broken mask cannot latch (a faulty cell shows as the broken connectors facing it,
  which forbids exactly the motions that start or end there);
* a motion the world denied is never planned again (faults never heal), and every cell the mover has
  been in is empty (only the mover moves, so records that still show it there are out of date).

Given the records of every live Catom this is the mover's motion graph of the world with its faults
(``tests/planner/test_gather_graph.py`` checks it against :class:`~catomnav.planner.astar.MoverSuccessors`).
When the gathers do not reach the whole structure (a gather radius), a goal beyond the known part is
approached: the plan leads to the known cell nearest to it, where the mover gathers again.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable

from ..sim.faults import ResolvedFaults
from ..sim.lattice import N_DIRECTIONS, Cell, Grid, neighbours
from ..sim.motion_rules import DEFAULT_RULE, OCCUPIED, motion_rules
from ..sim.world import Motion, StateArray, feasible_motions
from .astar import Plan, astar, lattice_heuristic

Record = tuple[Cell, int, int]  # what a Catom tells of itself: (cell, occupied connector mask, broken connector mask)
Successors = Callable[[Cell], list[tuple[Cell, Motion]]]


class GatheredGraph:
    """The picture of the structure that ``mover`` assembles from gathered records, on ``grid``.

    ``complete`` says whether a gather reaches every live Catom (no radius): then a goal missing from
    the picture is unreachable; otherwise :meth:`plan` heads for the frontier.
    """

    def __init__(self, grid: Grid, mover: int, rule: str = DEFAULT_RULE, complete: bool = True) -> None:
        self.grid = grid
        self.mover = mover
        self.rules = motion_rules(rule)
        self.complete = complete
        self.records: dict[Cell, tuple[int, int]] = {}
        self.touching: set[Cell] = set()  # occupied cells the mover's own connectors felt
        self.denied: set[tuple[Cell, Cell]] = set()
        self.vacated: set[Cell] = set()

    def learn(self, records: Iterable[Record], *, replace: bool, silent: Iterable[Cell] = ()) -> None:
        """Take in a gather's records: a fresh picture (``replace``) or a repair over the old one.

        ``silent`` are cells whose Catom was asked and did not answer: whatever an older record said
        of its connectors no longer holds (it died), so it stops being a pivot.
        """
        if replace:
            self.records = {}
        for cell, occupied, broken in records:
            self.records[tuple(cell)] = (occupied, broken)  # type: ignore[index]
        for cell in silent:
            self.records.pop(cell, None)

    def visit(self, cell: Cell, contacts: int) -> None:
        """The mover is in ``cell`` and its connectors ``contacts`` touch a module."""
        self.vacated.add(cell)
        self.touching.update(n for d, n in enumerate(neighbours(cell)) if contacts >> d & 1)

    def refuse(self, source: Cell, target: Cell) -> None:
        self.denied.add((source, target))

    def occupied(self) -> set[Cell]:
        cells = set(self.records) | self.touching
        for cell, (mask, _) in self.records.items():
            cells.update(n for d, n in enumerate(neighbours(cell)) if mask >> d & 1)
        return cells - self.vacated

    def successors(self) -> Successors:
        """Successor function of A* over the current picture: the motions believed possible from a cell."""
        states = StateArray(self.grid)
        for cell in self.occupied():
            if self.grid.contains(cell):
                states.set(cell, OCCUPIED)
        broken = frozenset((c, d) for c, (_, mask) in self.records.items() for d in range(N_DIRECTIONS) if mask >> d & 1)
        faults = ResolvedFaults(frozenset(), broken, frozenset())
        pivots, denied, rules, mover = self.records.keys(), self.denied, self.rules, self.mover

        def successors(cell: Cell) -> list[tuple[Cell, Motion]]:
            return [
                (m.target, m)
                for m in feasible_motions(states, rules, mover, cell, faults)
                if m.pivot in pivots and (cell, m.target) not in denied
            ]

        return successors

    def plan(self, start: Cell, goal: Cell) -> Plan:
        """A shortest plan to ``goal`` on the picture; with an incomplete picture, towards it if it is not in view."""
        successors = self.successors()
        found = astar(start, goal, successors)
        if found.path is not None or self.complete:
            return found
        return _towards(start, goal, successors)


def _towards(start: Cell, goal: Cell, successors: Successors) -> Plan:
    """A shortest plan to the reachable cell nearest to ``goal`` (straight-line), if it is nearer than ``start``."""
    h = lattice_heuristic(goal)
    parent: dict[Cell, tuple[Cell, Motion]] = {}
    frontier = deque([start])
    seen = [start]  # in BFS order, so that ties go to the nearer cell (min keeps the first)
    while frontier:
        cell = frontier.popleft()
        for nxt, motion in successors(cell):
            if nxt != start and nxt not in parent:
                parent[nxt] = (cell, motion)
                seen.append(nxt)
                frontier.append(nxt)
    best = min(seen, key=h)
    if h(best) >= h(start):
        return Plan(None, [], len(seen))
    path, motions, cell = [best], [], best
    while cell in parent:
        cell, motion = parent[cell]
        path.append(cell)
        motions.append(motion)
    return Plan(path[::-1], motions[::-1], len(seen))
