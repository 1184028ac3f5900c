"""The light keeper's relay of positions between units: each leader hears where other units' Catoms are near it.

A unit moves only inside the MMs it holds, but the motion rules and the placement search read a
little beyond them: the cells of the MMs next to the ones it holds, where another unit may be
moving at the same time. Every leader tells the keeper where its Catoms went (``Positions``, each
round something changed); the keeper, which grants the lights and so knows which MMs each unit
holds, tells each unit in play what changed in and next to its MMs since it last told it, and at
a grant everything that changed there. What a leader hears it passes on to its Catoms.
"""

from __future__ import annotations

from ...planner.mm_graph import mm_neighbours
from ...sim.lattice import Cell
from ...sim.scaffold import MMCoord
from .knowledge import Knowledge, Position
from .plan_setup import ReconfigurationSetup


class PositionRelay:
    """Which MMs each unit holds (from the light messages the keeper handles), and what it told each unit's leader."""

    def __init__(self, setup: ReconfigurationSetup) -> None:
        self.setup = setup
        self.held: dict[int, set[MMCoord]] = {}
        self._asked: dict[int, MMCoord] = {}
        self._told: dict[int, dict[int, Cell]] = {}  # unit -> catom -> the cell its leader was told (else its start)
        self._start = {m: c for unit in setup.units for m, c in zip(unit.members, unit.cells, strict=True)}

    def asked(self, unit: int, seed: Cell) -> None:
        self._asked[unit] = self.setup.tiling.coord_of(seed)

    def granted(self, unit: int) -> None:
        """The one request ``unit`` had out was granted (a leader asks for one light at a time)."""
        mm = self._asked.pop(unit, None)
        if mm is not None:
            self.held.setdefault(unit, set()).add(mm)

    def released(self, unit: int, seed: Cell) -> None:
        self.held.get(unit, set()).discard(self.setup.tiling.coord_of(seed))

    @property
    def in_play(self) -> list[int]:
        """Units holding a light, in order."""
        return sorted(u for u, mms in self.held.items() if mms)

    def news_for(self, unit: int, knows: Knowledge) -> list[Position]:
        """Other units' Catoms that moved, as far as ``knows`` says, from or to a cell in or next to ``unit``'s MMs."""
        near = {n for mm in self.held.get(unit, ()) for n in (mm, *mm_neighbours(mm))}
        if not near:
            return []
        told = self._told.setdefault(unit, {})
        mates = set(self.setup.units[unit].members)
        coord_of = self.setup.tiling.coord_of
        out = []
        for catom in sorted(knows.catoms - mates):
            cell = knows.cell_of(catom)
            before = told.get(catom, self._start[catom])
            if cell is None or cell == before or (coord_of(cell) not in near and coord_of(before) not in near):
                continue
            told[catom] = cell
            out.append((catom, cell))
        return out
