"""What a mobile Catom remembers of its neighbours' answers, so that it asks each static Catom once.

A neighbour's answer (its contacts and broken connectors) changes only when something moves or
breaks next to it. While the Catom navigates alone through a standing structure, the only thing
that moves is the Catom itself, and it knows where it was when each answer was given: the remembered answer is
the one a fresh query would bring once the contact with that old cell is moved to the cell the
Catom is in now. So the Catom needs to query only the modules it has not heard from, and the view
it builds is the one fresh queries would give.

When the structure does change under it (a motion denied, a contact that changed without its own
motion, a neighbour that went away), what it remembers may be wrong: it forgets, and asks again.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from ..sim.lattice import Cell, direction_to, neighbour, opposite
from ..sim.local_view import NeighbourReport


@dataclass(frozen=True)
class _Answer:
    cell: Cell  # of the module that answered
    asker: Cell  # where the asking Catom was then
    report: NeighbourReport


class ReportMemory:
    """The answers a Catom has had, by module id."""

    def __init__(self) -> None:
        self._answers: dict[int, _Answer] = {}

    def __len__(self) -> int:
        return len(self._answers)

    def remember(self, module: int, cell: Cell, asker: Cell, report: NeighbourReport) -> None:
        self._answers[module] = _Answer(cell, asker, report)

    def recall(self, here: Cell, touching: Mapping[int, int]) -> dict[int, NeighbourReport]:
        """Reports by direction for the modules touching ``here`` (direction -> module id) that answered before."""
        out: dict[int, NeighbourReport] = {}
        for d, module in touching.items():
            answer = self._answers.get(module)
            if answer is None or answer.cell != neighbour(here, d):
                continue
            occupied = answer.report.occupied_mask
            left = direction_to(answer.cell, answer.asker)
            if left is not None:
                occupied &= ~(1 << left)
            out[d] = NeighbourReport(occupied | 1 << opposite(d), answer.report.broken_mask)
        return out

    def forget(self, module: int | None = None) -> None:
        """Forget ``module``'s answer, or every answer (None)."""
        if module is None:
            self._answers.clear()
        else:
            self._answers.pop(module, None)
