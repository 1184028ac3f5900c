"""Motions between two cells on the structure as designed, minus the faults the Catom has sensed on its way.

The plan a Catom is handed before the run (its route, as the reconfiguration hands its roles the
target shape) comes with the scaffold as designed. From it the Catom can tell, for each motion it
may make, whether that motion brings it nearer its local goal (the ``planned`` key of the
``hop-v1`` observation). Faults are not part of the design: the Catom learns of them only through
its neighbours' answers (a broken connector in a report; a touching neighbour that never answers),
and it remembers those it met (:func:`sensed_faults`), so that its planned distances go round them
once it has seen them. Other movers are never part of it.
"""

from __future__ import annotations

from collections.abc import Iterable

from .faults import ConnectorFault, DeadModule, Fault
from .lattice import N_DIRECTIONS, Cell, neighbour
from .local_view import LocalView
from .motion_graph import MotionGraph

SensedFault = tuple[Cell, int]  # (a neighbour's cell, the direction of its broken connector; -1: it never answers)


def sensed_faults(view: LocalView) -> frozenset[SensedFault]:
    """The faults ``view`` shows: every broken connector its neighbours report, every touching neighbour that is silent."""
    out = set()
    for d in range(N_DIRECTIONS):
        if view.contacts >> d & 1:
            report = view.reports.get(d)
            cell = neighbour(view.cell, d)
            if report is None:
                out.add((cell, -1))
            else:
                out.update((cell, k) for k in range(N_DIRECTIONS) if report.broken_mask >> k & 1)
    return frozenset(out)


class PlannedDistance:
    """Motions from a cell to a goal on ``graph`` (the lone mover's graph of the designed structure), round the
    sensed faults."""

    def __init__(self, graph: MotionGraph) -> None:
        self.graph = graph
        self._faults: dict[frozenset[SensedFault], tuple[Fault, ...]] = {}

    def faults(self, sensed: frozenset[SensedFault]) -> tuple[Fault, ...]:
        """The sensed faults as the graph's faults (cells the design has no module in are left out)."""
        found = self._faults.get(sensed)
        if found is None:
            found = tuple(_fault(self.graph.module_at[c], k) for c, k in sorted(sensed) if c in self.graph.module_at)
            if len(self._faults) > 4096:
                self._faults.clear()
            self._faults[sensed] = found
        return found

    def __call__(self, cell: Cell, goal: Cell, sensed: frozenset[SensedFault] = frozenset()) -> int | None:
        """Motions from ``cell`` to ``goal``, None if none joins them (distances cached per goal and fault set)."""
        return self.graph.distance(cell, goal, self.faults(sensed))


def _fault(module: int, direction: int) -> Fault:
    return DeadModule(module) if direction < 0 else ConnectorFault(module, direction)


def union(known: frozenset[SensedFault], more: Iterable[SensedFault]) -> frozenset[SensedFault]:
    """``known`` with ``more`` (the same object when nothing is new, so that caches keyed by it still hit)."""
    new = frozenset(more) - known
    return known | new if new else known
