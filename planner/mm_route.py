"""Meta-module routes: the hops a lone Catom can make between neighbouring MMs, and the shortest route over them.

A hop goes from the entry cell of one MM to the entry cell of a 6-neighbouring MM, by the lone
Catom's motions (its :class:`~catomnav.sim.motion_graph.MotionGraph`, every other Catom static)
through the cells of the hop's section only: the two MMs' boxes (the cells
:meth:`~catomnav.sim.scaffold.Tiling.coord_of` gives to either) and the free space outside the
scaffold. A hop exists when that section joins the two entry cells; its length is the number of
motions it takes. A route is the planner's plan for one navigation, computed before the run and
handed to the Catom: the MMs to pass through, whose entry cells are the Catom's successive local
goals. The Catom aims at the next MM's entry cell and has made the hop as soon as it stands in a
cell of that MM (the tiling is periodic, so its own cell tells it which MM it is in), which spares it
the detour to the entry cell itself.
"""

from __future__ import annotations

import heapq
import math
from collections import deque
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from itertools import product
from typing import ClassVar

from ..sim.lattice import Cell
from ..sim.motion_graph import MotionGraph
from ..sim.scaffold import MMCoord, Scaffold
from .mm_graph import mm_neighbours


class NoRouteError(ValueError):
    """No sequence of hops joins the two meta-modules."""


@dataclass(frozen=True)
class RetryConfig:
    """When a Catom counts a local goal as closed, and how many other cells of its MM it then tries.

    A hop may take ``budget_factor`` attempts per fault-free motion from where the hop began, plus
    ``budget_extra``; past that the local goal counts as closed (a fault the Catom cannot get round)
    and the Catom aims at the next of the MM's other cells (:meth:`HopGraph.alternative_goals`), up
    to ``alternatives`` of them, before it gives the hop up.
    """

    budget_factor: float = 2.0  # attempts per planned motion
    budget_extra: int = 8  # attempts
    alternatives: int = 3  # cells

    def __post_init__(self) -> None:
        if self.budget_factor < 1 or self.budget_extra < 0 or self.alternatives < 0:
            raise ValueError("a hop's budget must be at least its planned motions, and counts cannot be negative")


@dataclass(frozen=True)
class HopGraph:
    """Directed hops between the MMs of ``scaffold`` for the mover of ``graph``: ``hops[a][b]`` = motions.

    Called with a start and a goal cell, it gives the Catom's plan (:meth:`local_goals`): the router
    that ``catomnav evaluate --route mm`` hands to the evaluation.
    """

    name: ClassVar[str] = "mm"
    scaffold: Scaffold
    graph: MotionGraph = field(repr=False)
    hops: dict[MMCoord, dict[MMCoord, int]] = field(repr=False)
    entries: dict[Cell, MMCoord] = field(repr=False)
    retry: RetryConfig = RetryConfig()

    @classmethod
    def build(cls, scaffold: Scaffold, graph: MotionGraph, retry: RetryConfig | None = None) -> HopGraph:
        """Every hop between neighbouring MMs whose entry cells the mover can reach at all."""
        entries = {c: mm.entry_cell() for c, mm in scaffold.meta_modules.items() if mm.entry_cell() in graph.index}
        hops: dict[MMCoord, dict[MMCoord, int]] = {a: {} for a in sorted(entries)}
        for a in hops:
            for b in mm_neighbours(a):
                if b in entries:
                    length = _section_distance(scaffold, graph, (a, b), entries[a], entries[b])
                    if length is not None:
                        hops[a][b] = length
        return cls(scaffold, graph, hops, {cell: coord for coord, cell in entries.items()}, retry or RetryConfig())

    def entry(self, mm: MMCoord) -> Cell:
        return self.scaffold.meta_modules[mm].entry_cell()

    def mm_of(self, cell: Cell) -> MMCoord:
        """The MM a cell belongs to: the MM it is the entry cell of, else the MM whose box holds it.

        A cell outside every box of the hop graph (a goal beside the structure) goes to the MM whose
        entry cell is the fewest motions from it (ties to the lowest coordinates).
        """
        found = self.entries.get(cell)
        if found is not None:
            return found
        box = self.scaffold.mm_of_cell(cell)
        if box in self.hops:
            return box
        distance = self.graph.distances_to(cell)
        near = [(int(distance[self.graph.index[self.entry(mm)]]), mm) for mm in self.hops]
        near = [pair for pair in near if pair[0] >= 0]
        if not near:
            raise NoRouteError("cell {},{},{} is reached from no meta-module a lone Catom can hop to".format(*cell))
        return min(near)[1]

    def route(self, start: MMCoord, goal: MMCoord, closed: Collection[tuple[MMCoord, MMCoord]] = ()) -> list[MMCoord]:
        """The MMs from ``start`` to ``goal`` (both included) on the fewest motions, then the fewest hops.

        Dijkstra on (motions, hops, MM coordinates), so equal routes are always broken the same way;
        the ``closed`` hops (a route repair's: reported closed by a fault) are not taken, nor is any
        other hop into an MM a closed hop led into (but the goal's): the Catom could not get in there.
        """
        if start not in self.hops or goal not in self.hops:
            raise NoRouteError(f"meta-module {start if start not in self.hops else goal} has no hop a lone Catom can make")
        avoid = {into for _, into in closed} - {start, goal}
        best: dict[MMCoord, tuple[int, int]] = {start: (0, 0)}
        previous: dict[MMCoord, MMCoord] = {}
        queue = [(0, 0, start)]
        while queue:
            motions, count, mm = heapq.heappop(queue)
            if mm == goal:
                break
            if (motions, count) > best[mm]:
                continue
            for nxt, length in self.hops[mm].items():
                if (mm, nxt) in closed or nxt in avoid:
                    continue
                cost = (motions + length, count + 1)
                if nxt not in best or cost < best[nxt]:
                    best[nxt] = cost
                    previous[nxt] = mm
                    heapq.heappush(queue, (*cost, nxt))
        if goal not in best:
            raise NoRouteError(f"no route of lone-Catom hops from meta-module {start} to {goal}")
        path = [goal]
        while path[-1] != start:
            path.append(previous[path[-1]])
        return path[::-1]

    def section(self, here: MMCoord, into: MMCoord) -> tuple[MMCoord, ...]:
        """The boxes whose Catoms a hop from ``here`` into ``into`` moves along (a per-hop gather's region), sorted.

        The two boxes and their 6-neighbours; a box beside the structure (the planned path may cut through
        the free space) holds no MM, and the Catoms the mover pivots on there are those of the MMs all round
        it (diagonal ones too): its 26-neighbours that are MMs. At most the 3 x 3 x 4 boxes round the hop.
        """
        boxes = {here, into, *mm_neighbours(here), *mm_neighbours(into)}
        for box in (here, into):
            if box not in self.scaffold.meta_modules:
                x, y, z = box
                around = product((x - 1, x, x + 1), (y - 1, y, y + 1), (z - 1, z, z + 1))
                boxes.update(mm for mm in around if mm in self.scaffold.meta_modules)
        return tuple(sorted(boxes))

    def corridor(self, route: Sequence[MMCoord]) -> frozenset[MMCoord]:
        """The route's MMs and their 6-neighbours: where the planned cell path may run (with the free space outside)."""
        return frozenset(route).union(*(mm_neighbours(mm) for mm in route))

    def planned_path(self, start: Cell, goal: Cell, closed: Collection[tuple[MMCoord, MMCoord]] = ()) -> list[Cell]:
        """The shortest fault-free cell path from ``start`` to ``goal`` inside the corridor of the MM route.

        The corridor widens the route by one MM on every side, so the path is the true optimum
        whenever the optimum stays within one MM of the route (on random entry pairs of
        scaffold-4x4x4 and -5x5x5 it is 1.002-1.003 times the optimum; the entry cells alone: 1.20-1.25).
        """
        route = self.route(self.mm_of(start), self.mm_of(goal), closed)
        avoid = frozenset({into for _, into in closed} - {self.scaffold.mm_of_cell(start), self.scaffold.mm_of_cell(goal)})
        path = _section_path(self.scaffold, self.graph, self.corridor(route) - avoid, start, goal, avoid)
        if path is None:
            raise NoRouteError("no lone-Catom path from {},{},{} to {},{},{} along its route".format(*start, *goal))
        return path

    def local_goals(self, start: Cell, goal: Cell, closed: Collection[tuple[MMCoord, MMCoord]] = ()) -> list[Cell]:
        """The Catom's plan from ``start`` to ``goal``: one cell per MM the planned path enters, then ``goal``.

        The local goal of an MM is the last cell of the planned path in that MM's box: the best cell
        of the MM towards the ones after. A box the path leaves and enters again counts from its
        last entry only, and the goal's own box has no local goal but the goal itself. ``closed``: MM links
        the route must avoid (a route repair).
        """
        box = self.scaffold.mm_of_cell
        runs: list[tuple[MMCoord, Cell]] = []  # (box, the path's last cell in it so far)
        for cell in self.planned_path(start, goal, closed)[1:]:
            here = box(cell)
            if here == (runs[-1][0] if runs else box(start)):
                if runs:
                    runs[-1] = (here, cell)
                continue
            boxes = [b for b, _ in runs]
            if here in boxes:
                del runs[boxes.index(here) :]
            runs.append((here, cell))
        while runs and runs[-1][0] == box(goal):
            runs.pop()
        return [cell for _, cell in runs] + [goal]

    def __call__(self, start: Cell, goal: Cell) -> list[Cell]:
        return self.local_goals(start, goal)

    def arrived(self, cell: Cell, local_goal: Cell) -> bool:
        """A hop is made once the Catom stands in a cell of the local goal's MM (its box), not only on the goal."""
        return self.scaffold.mm_of_cell(cell) == self.scaffold.mm_of_cell(local_goal)

    def hop_budget(self, cell: Cell, local_goal: Cell) -> int:
        """Attempts a hop from ``cell`` towards ``local_goal`` may take before the goal counts as closed."""
        planned = self.graph.distance(cell, local_goal, []) or 0
        return math.ceil(self.retry.budget_factor * planned) + self.retry.budget_extra

    def alternative_goals(self, local_goal: Cell, cell: Cell, after: Cell) -> list[Cell]:
        """Other cells of ``local_goal``'s MM to aim at when the Catom in ``cell`` finds it closed, best first.

        Best = fewest fault-free motions from ``cell`` through the cell to ``after`` (the next local
        goal, or the goal), ties to the lowest cell; at most ``retry.alternatives`` of them. The same
        rule in the evaluation and in the firmware, from the fault-free plan alone.
        """
        box = self.scaffold.mm_of_cell(local_goal)
        onward = self.graph.distances_to(after, [])
        ranked = []
        for c in self.graph.nodes:
            if c != local_goal and self.scaffold.mm_of_cell(c) == box and onward[self.graph.index[c]] >= 0:
                there = self.graph.distance(cell, c, [])
                if there is not None:
                    ranked.append((there + int(onward[self.graph.index[c]]), c))
        return [c for _, c in sorted(ranked)[: self.retry.alternatives]]


def _section_distance(
    scaffold: Scaffold, graph: MotionGraph, section: Sequence[MMCoord], source: Cell, target: Cell
) -> int | None:
    """Motions from ``source`` to ``target`` on the mover's graph through the section's cells only."""
    path = _section_path(scaffold, graph, frozenset(section), source, target)
    return None if path is None else len(path) - 1


def _section_path(
    scaffold: Scaffold,
    graph: MotionGraph,
    section: frozenset[MMCoord],
    source: Cell,
    target: Cell,
    avoid: frozenset[MMCoord] = frozenset(),
) -> list[Cell] | None:
    """A shortest fault-free cell path from ``source`` to ``target`` through the section's boxes and the free space (BFS).

    The free space is that of the boxes beside the structure, but the ``avoid`` ones (boxes a closed hop led
    into: a route repair must not plan through them either). Ties go to the successor found first, so the
    same pair always gives the same path.
    """
    tiling = scaffold.tiling
    succ = graph.mask([]).successors

    def inside(cell: Cell) -> bool:
        mm = tiling.coord_of(cell)
        return mm in section or (mm not in scaffold.meta_modules and mm not in avoid)

    start, goal = graph.index[source], graph.index[target]
    previous = {start: start}
    frontier = deque([start])
    while frontier:
        i = frontier.popleft()
        if i == goal:
            path = [goal]
            while path[-1] != start:
                path.append(previous[path[-1]])
            return [graph.nodes[k] for k in reversed(path)]
        for j in succ[i]:
            if j not in previous and inside(graph.nodes[j]):
                previous[j] = i
                frontier.append(j)
    return None
