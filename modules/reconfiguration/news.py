"""What a leader passes on to the Catoms of its unit on their way: the motions near each one now, the rest when it matters.

A leader hears every motion of its unit (``MotionReport``) and, from the keeper, those of other
units near it (:mod:`.relay`). A Catom on its way plans its motions on what it knows; the motion
rules read only a few cells around it and its body tells it the twelve next to it exactly, so a
motion far from it changes at most which of its ways is shortest. So it hears at once (one
``Positions`` a round at most) of the motions from or to a cell within ``tuning.news_near`` of it,
of the others once they come that near, and of all of them with its next order. The keeper hears
everything of the unit's Catoms, each round something changed.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

from ...sim.lattice import Cell, neighbours
from .knowledge import Knowledge, Position
from .plan_setup import ReconfigurationSetup


class News:
    """A leader's account, per receiver, of what it has heard and not yet told it.

    What a receiver believes of a Catom is what it was told or, if later, what its body felt: a
    Catom seen touching it stays where it was felt until the receiver is told it left. So a motion
    from that cell matters to it once it comes near it, however far the Catom has gone since.
    """

    def __init__(self, setup: ReconfigurationSetup, knowledge: Knowledge) -> None:
        self.knowledge = knowledge
        self._start = {m: c for unit in setup.units for m, c in zip(unit.members, unit.cells, strict=True)}
        self._read: dict[int, int] = {}  # receiver -> how much of the leader's knowledge was looked through for it
        self._kept: dict[int, set[int]] = {}  # receiver -> Catoms whose news it has not been told
        self._said: dict[int, dict[int, Cell]] = {}  # receiver -> Catom -> the cell it was told (else its start)

    def unread(self, receivers: Iterable[int]) -> bool:
        """The leader has heard something it has not looked through for one of ``receivers``."""
        heard = self.knowledge.heard
        return any(self._read.get(r, 0) < heard for r in receivers)

    def for_(
        self, receiver: int, matters: Callable[[Cell], bool] | None = None, about: Iterable[int] | None = None
    ) -> list[Position]:
        """What to tell ``receiver`` now, in id order: each Catom (of ``about``) it was not told of, if it moved
        from or to a cell that ``matters`` (None: all); the others are kept for a later call."""
        knows = self.knowledge
        kept = self._kept.setdefault(receiver, set())
        kept.update(m for m, _ in knows.since(self._read.get(receiver, 0), about) if m != receiver)
        self._read[receiver] = knows.heard
        said = self._said.setdefault(receiver, {})
        here = knows.cell_of(receiver)
        for cell in () if here is None else neighbours(here):
            felt = knows.module_at(cell)
            if felt is not None and felt in self._start and felt != receiver:
                said[felt] = cell  # its body tells it who touches it: what it believes until told otherwise
        out = []
        for catom in sorted(kept):
            cell = knows.cell_of(catom)
            before = said.get(catom, self._start[catom])
            if cell is None or cell == before:
                kept.discard(catom)  # known to it already, or gone to a cell the leader was not told
            elif matters is None or matters(cell) or matters(before):
                kept.discard(catom)
                said[catom] = cell
                out.append((catom, cell))
        return out
