"""Flat-index tables that let a reachability search read the motion rules in bulk.

A breadth-first search over a region asks the rules about every cell it reaches. Done one cell
at a time, each question builds the cell's neighbourhood (66 cells) with a numpy gather and turns
every allowed link into a cell tuple. Here the neighbourhoods of every cell of the region are
gathered in one numpy read (:meth:`RegionTable.neighbourhoods`), and each neighbourhood string is
answered by the flat-index deltas of the motions it allows (:meth:`FlatRules.moves`), so the search
itself only adds integers. The answers are those of :meth:`~catomnav.sim.motion_rules.MotionRules.feasible_links`,
in the same link order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..sim.lattice import Cell
from ..sim.motion_rules import MotionRules
from ..sim.world import StateArray

Move = tuple[int, int]  # (flat delta to the target, flat delta to the pivot)

_MOVES_LIMIT = 1 << 18  # neighbourhood strings remembered per parity before the table starts over
_REGIONS_LIMIT = 2048  # region tables kept per layout before they start over
_INDICES_LIMIT = 4096  # cell sets kept in flat indices per layout before they start over


@dataclass(frozen=True)
class RegionTable:
    """One region's cells inside the grid, by flat index, and the flat indices of their neighbourhoods."""

    position: dict[int, int]  # flat index -> row
    cells: tuple[Cell, ...]  # row -> cell
    gather: np.ndarray  # rows x offsets: the flat indices each row's rule reads
    parity: tuple[int, ...]  # row -> layer parity

    def neighbourhoods(self, states: StateArray) -> bytes:
        """Every row's neighbourhood string, one after the other (``len(rules.offsets(p))`` bytes each)."""
        return states.flat[self.gather].tobytes()


class FlatRules:
    """The rule of one variant over state arrays of one shape, in flat indices."""

    def __init__(self, states: StateArray, rules: MotionRules) -> None:
        self.rules = rules
        self.layout = states.layout
        self.z_stride = states.shape[2]
        self._z_origin = states.origin[2]
        a, b = states.shape[1] * states.shape[2], states.shape[2]
        self.width = len(rules.offsets(0))
        if len(rules.offsets(1)) != self.width:
            raise ValueError("both layer parities must read as many cells for bulk reads")

        def flat(offset: Cell) -> int:
            return offset[0] * a + offset[1] * b + offset[2]

        self.reads = tuple(np.array([flat(o) for o in rules.offsets(p)], dtype=np.intp) for p in (0, 1))
        pairs = (zip(rules.target_offsets[p], rules.pivot_offsets[p], strict=True) for p in (0, 1))
        self._deltas = tuple(tuple((flat(t), flat(q)) for t, q in links) for links in pairs)
        self.known: tuple[dict[bytes, tuple[Move, ...]], dict[bytes, tuple[Move, ...]]] = ({}, {})  # what moves() found
        self._regions: dict[frozenset[Cell], RegionTable] = {}
        self._indices: dict[frozenset[Cell], frozenset[int]] = {}

    def parity(self, index: int) -> int:
        return ((index % self.z_stride) + self._z_origin) & 1

    def moves(self, parity: int, neighbourhood: bytes) -> tuple[Move, ...]:
        """The motions ``neighbourhood`` allows a Catom of that parity, as flat deltas, in link order."""
        found = self.known[parity].get(neighbourhood)
        if found is None:
            self._learn(parity, [neighbourhood])
            found = self.known[parity][neighbourhood]
        return found

    def learn(self, table: RegionTable, rows: bytes) -> None:
        """Make :attr:`known` answer every neighbourhood of ``rows`` (:meth:`RegionTable.neighbourhoods`), the new
        ones evaluated together: a search that meets one new neighbourhood usually meets several."""
        width, known = self.width, self.known
        new: tuple[dict[bytes, None], dict[bytes, None]] = ({}, {})
        for row, parity in enumerate(table.parity):
            at = row * width
            nb = rows[at : at + width]
            if nb not in known[parity]:
                new[parity][nb] = None
        for parity in (0, 1):
            if new[parity]:
                self._learn(parity, list(new[parity]))

    def _learn(self, parity: int, neighbourhoods: list[bytes]) -> None:
        table = self.known[parity]
        if len(table) + len(neighbourhoods) > _MOVES_LIMIT:
            table.clear()
        states = np.frombuffer(b"".join(neighbourhoods), dtype=np.uint8).reshape(len(neighbourhoods), self.width)
        deltas = self._deltas[parity]
        for nb, links in zip(neighbourhoods, self.rules.feasible_links_many(parity, states), strict=True):
            table[nb] = tuple(deltas[k] for k in links)

    def neighbourhood(self, states: StateArray, index: int) -> bytes:
        return states.flat[self.reads[self.parity(index)] + index].tobytes()

    def indices(self, states: StateArray, cells: frozenset[Cell]) -> frozenset[int]:
        """The flat indices of ``cells``: a plan's searches ask about the same ``no_pivot`` Catoms again and again."""
        found = self._indices.get(cells)
        if found is None:
            index = states.index
            found = frozenset(index(c) for c in cells)
            if len(self._indices) >= _INDICES_LIMIT:
                self._indices.clear()
            self._indices[cells] = found
        return found

    def region(self, states: StateArray, region: frozenset[Cell]) -> RegionTable:
        """The table of ``region`` (its cells outside the grid left out: no Catom ever moves there)."""
        found = self._regions.get(region)
        if found is None:
            cells = tuple(sorted(states.in_grid(region)))
            index = [states.index(c) for c in cells]
            parity = tuple(c[2] & 1 for c in cells)
            gather = np.empty((len(cells), self.width), dtype=np.intp)
            for row, (i, p) in enumerate(zip(index, parity, strict=True)):
                gather[row] = self.reads[p] + i
            found = RegionTable({i: row for row, i in enumerate(index)}, cells, gather, parity)
            if len(self._regions) >= _REGIONS_LIMIT:
                self._regions.clear()
            self._regions[region] = found
        return found


_layouts: dict[tuple[tuple[tuple[int, ...], Cell], str], FlatRules] = {}


def flat_rules(states: StateArray, rules: MotionRules) -> FlatRules:
    """The shared tables for arrays of ``states``' layout under ``rules``."""
    key = (states.layout, rules.variant.name)
    found = _layouts.get(key)
    if found is None:
        found = _layouts[key] = FlatRules(states, rules)
    return found
