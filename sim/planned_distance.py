"""Motions between two cells on the structure as designed: what the plan tells a Catom, faults aside.

The plan a Catom is handed before the run (its route, as the reconfiguration hands its roles the
target shape) comes with the scaffold as designed. From it the Catom can tell, for each motion it
may make, whether that motion brings it nearer its local goal on the designed structure (the
``planned`` key of the ``hop-v1`` observation). Faults and other movers are not part of the
design: the Catom learns of them only through its connectors and its neighbours' answers.
"""

from __future__ import annotations

from .lattice import Cell
from .motion_graph import MotionGraph


class PlannedDistance:
    """Fault-free motions from a cell to a goal on ``graph`` (the lone mover's graph of the designed structure)."""

    def __init__(self, graph: MotionGraph) -> None:
        self.graph = graph

    def __call__(self, cell: Cell, goal: Cell) -> int | None:
        """Motions from ``cell`` to ``goal`` on the designed structure, None if none joins them (distances cached per goal)."""
        return self.graph.distance(cell, goal, ())
