"""What the mobile Catom remembers during one navigation episode, and the question it puts to the policy.

A policy trained in ``NavigationEnv`` must be asked the same question inside the firmware: the same
choices and observation (:class:`~catomnav.sim.observation.Observer`) from the same local view and
the same memory. This class is that memory, so that there is one definition of it: the visits of
each cell this episode, the targets the world refused from the current cell (forgotten once the
Catom moves), the attempts made, granted or not, and the faults its views have shown.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .lattice import Cell
from .local_view import BelievedMotion
from .observation import Choices, Observer
from .planned_distance import PlannedDistance, SensedFault, union


@dataclass
class NavigationMemory:
    """An episode from ``cell`` to ``goal``; ``steps`` counts attempts."""

    cell: Cell
    goal: Cell
    visited: Counter[Cell] = field(default_factory=Counter)
    denied: set[Cell] = field(default_factory=set)
    steps: int = 0
    sensed: frozenset[SensedFault] = frozenset()  # the faults its views have shown this episode

    def __post_init__(self) -> None:
        if not self.visited:
            self.visited[self.cell] = 1

    def question(
        self,
        observer: Observer,
        believed: Sequence[BelievedMotion],
        occupancy: np.ndarray,
        planned: PlannedDistance | None = None,
        sensed: frozenset[SensedFault] = frozenset(),
    ) -> tuple[Choices, dict[str, np.ndarray]]:
        """The choices offered here and the policy's observation (``occupancy`` from ``observer.occupancy``;
        ``planned``: the designed structure's distances, which the ``hop-v1`` layout needs, round the faults
        sensed so far, ``sensed`` those of this view)."""
        choices = observer.choices(self.cell, believed, self.denied)
        goal = self.goal
        self.sensed = union(self.sensed, sensed)
        known = self.sensed
        towards = None if planned is None else (lambda cell: planned(cell, goal, known))
        return choices, observer.observe(self.cell, goal, choices, occupancy, self.visited, towards)

    def moved(self, cell: Cell) -> bool:
        """The Catom moved to ``cell``; returns whether it had been there before."""
        revisit = cell in self.visited
        self.steps += 1
        self.cell = cell
        self.visited[cell] += 1
        self.denied.clear()
        return revisit

    def refused(self, target: Cell) -> None:
        """The world denied the motion to ``target``: not offered again until the Catom moves."""
        self.steps += 1
        self.denied.add(target)
