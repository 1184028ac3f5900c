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
from collections import deque
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from typing import ClassVar

from ..sim.lattice import Cell
from ..sim.motion_graph import MotionGraph
from ..sim.scaffold import MMCoord, Scaffold
from .mm_graph import mm_neighbours


class NoRouteError(ValueError):
    """No sequence of hops joins the two meta-modules."""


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

    @classmethod
    def build(cls, scaffold: Scaffold, graph: MotionGraph) -> HopGraph:
        """Every hop between neighbouring MMs whose entry cells the mover can reach at all."""
        entries = {c: mm.entry_cell() for c, mm in scaffold.meta_modules.items() if mm.entry_cell() in graph.index}
        hops: dict[MMCoord, dict[MMCoord, int]] = {a: {} for a in sorted(entries)}
        for a in hops:
            for b in mm_neighbours(a):
                if b in entries:
                    length = _section_distance(scaffold, graph, (a, b), entries[a], entries[b])
                    if length is not None:
                        hops[a][b] = length
        return cls(scaffold, graph, hops, {cell: coord for coord, cell in entries.items()})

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
        the ``closed`` hops (a route repair's: reported closed by a fault) are not taken.
        """
        if start not in self.hops or goal not in self.hops:
            raise NoRouteError(f"meta-module {start if start not in self.hops else goal} has no hop a lone Catom can make")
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
                if (mm, nxt) in closed:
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

    def local_goals(self, start: Cell, goal: Cell, closed: Collection[tuple[MMCoord, MMCoord]] = ()) -> list[Cell]:
        """The Catom's plan from ``start`` to ``goal``: the entry cells of the route's MMs after the first, then ``goal``."""
        mms = self.route(self.mm_of(start), self.mm_of(goal), closed)
        return [self.entry(mm) for mm in mms[1:-1]] + [goal]

    def __call__(self, start: Cell, goal: Cell) -> list[Cell]:
        return self.local_goals(start, goal)

    def arrived(self, cell: Cell, local_goal: Cell) -> bool:
        """A hop is made once the Catom stands in a cell of the next MM (its box), not only on its entry cell."""
        return self.scaffold.mm_of_cell(cell) == self.mm_of(local_goal)


def _section_distance(
    scaffold: Scaffold, graph: MotionGraph, section: Sequence[MMCoord], source: Cell, target: Cell
) -> int | None:
    """Motions from ``source`` to ``target`` on the mover's graph through the section's cells only (BFS)."""
    tiling, allowed = scaffold.tiling, set(section)
    succ = graph.mask([]).successors

    def inside(cell: Cell) -> bool:
        mm = tiling.coord_of(cell)
        return mm in allowed or mm not in scaffold.meta_modules

    start, goal = graph.index[source], graph.index[target]
    depth = {start: 0}
    frontier = deque([start])
    while frontier:
        i = frontier.popleft()
        if i == goal:
            return depth[i]
        for j in succ[i]:
            if j not in depth and inside(graph.nodes[j]):
                depth[j] = depth[i] + 1
                frontier.append(j)
    return None
