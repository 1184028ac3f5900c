"""What one Catom of a reconfiguration knows of where the Catoms are, and how it learns it.

A Catom is given the plan before the run, so it knows the initial shape and where every unit's
Catoms start; the Catoms no unit carries never move. From then on it learns only:

* from its body: its own motions (``MotionDone``) and which module touches each of its connectors
  (``NeighbourChanged``), exact for the twelve cells around it;
* from messages, each one counted: a unit Catom reports every motion to its leader
  (``MotionReport``); a leader tells the Catoms of its unit on their way what changed since it last
  told them (``Positions``), and the light keeper where its Catoms went; the keeper tells each unit
  where other units' Catoms went in and next to the MMs it holds (:mod:`.relay`).

So a leader knows its own unit exactly and the others near it a round late at most (units move
only inside the MMs they hold). Where that is out of date the world's denials say so, and the
Catom plans again on what it knows.
"""

from __future__ import annotations

from collections.abc import Iterable

from ...sim.lattice import Cell
from ...sim.motion_rules import EMPTY, OCCUPIED
from ...sim.world import StateArray
from .plan_setup import ReconfigurationSetup

STAYING = -1  # the id ``module_at`` gives a Catom no unit carries (known from the plan by its cell only)

Position = tuple[int, Cell]  # a unit Catom and the cell it stands in


class Knowledge:
    """One Catom's occupancy: the plan's initial shape, then what its body and its messages told it.

    ``version`` changes whenever something changed since it was last read (what a search that
    failed waits for before it is tried again); ``states`` is what the motion rules and the
    planners read, over the plan's box only (:attr:`ReconfigurationSetup.box`): a Catom of a large
    grid would otherwise hold the whole grid. Nothing here is shared with another Catom.
    """

    def __init__(self, setup: ReconfigurationSetup) -> None:
        self.states = StateArray(setup.grid, setup.box)
        for cell in setup.initial_cells:
            self.states.set(cell, OCCUPIED)
        self._where: dict[int, Cell] = {m: c for unit in setup.units for m, c in zip(unit.members, unit.cells, strict=True)}
        self._at: dict[Cell, int] = {c: m for m, c in self._where.items()}
        self.catoms = frozenset(self._where)  # the unit Catoms, the only ones that move
        self._log: list[Position] = []  # every position learnt, in order (what a leader passes on)
        self._version = 0
        self._changed = False

    @property
    def version(self) -> int:
        if self._changed:
            self._version += 1
            self._changed = False
        return self._version

    def module_at(self, cell: Cell) -> int | None:
        """The unit Catom believed in ``cell``, ``STAYING`` for another Catom, or None for an empty cell."""
        found = self._at.get(cell)
        if found is not None:
            return found
        return STAYING if self.states.get(cell) == OCCUPIED else None

    def cell_of(self, catom: int) -> Cell | None:
        """Where unit Catom ``catom`` was last known to stand (None: it left a cell this Catom felt it leave)."""
        return self._where.get(catom)

    def is_occupied(self, cell: Cell) -> bool:
        return self.states.get(cell) == OCCUPIED

    def moved(self, catom: int, cell: Cell) -> bool:
        """Unit Catom ``catom`` stands in ``cell`` now; False if that was known already."""
        before = self._where.get(catom)
        if before == cell:
            return False
        if before is not None and self._at.get(before) == catom:
            del self._at[before]
            self.states.set(before, EMPTY)
        other = self._at.get(cell)
        if other is not None and other != catom:
            self._where.pop(other, None)  # it was there; it has gone somewhere this Catom was not told
        self._where[catom] = cell
        self._at[cell] = catom
        self.states.set(cell, OCCUPIED)
        self._log.append((catom, cell))
        self._changed = True
        return True

    def learn(self, positions: Iterable[Position]) -> None:
        for catom, cell in positions:
            self.moved(catom, cell)

    def felt_empty(self, cell: Cell) -> None:
        """The body says nothing touches the connector facing ``cell``."""
        if self.states.get(cell) != OCCUPIED:
            return
        catom = self._at.pop(cell, None)
        if catom is not None:
            self._where.pop(catom, None)
        self.states.set(cell, EMPTY)
        self._changed = True

    def felt_staying(self, cell: Cell) -> None:
        """The body says a Catom no unit carries touches the connector facing ``cell`` (it never moves)."""
        if self.states.get(cell) != OCCUPIED:
            self.states.set(cell, OCCUPIED)
            self._changed = True

    @property
    def heard(self) -> int:
        """How many positions it has learnt so far (a mark for :meth:`since`)."""
        return len(self._log)

    def since(self, mark: int, about: Iterable[int] | None = None) -> list[Position]:
        """The latest position of each unit Catom learnt after ``mark`` (only of ``about``, if given), in id order."""
        latest = dict(self._log[mark:])
        wanted = latest.keys() if about is None else latest.keys() & set(about)
        return sorted((m, latest[m]) for m in wanted if self._where.get(m) == latest[m])
