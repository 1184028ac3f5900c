"""A Catom's local view read straight from a world's state array: the vectorised twin of ``local_view``.

:func:`~catomnav.sim.local_view.view_in` builds the view a Catom assembles from its neighbours'
answers, and :meth:`~catomnav.sim.local_view.LocalView.believed_motions` and
:meth:`~catomnav.sim.observation.Observer.occupancy` read it. The simulator knows the true
occupancy, so what the Catom learns is a fixed function of which of its 12 neighbours hold live
modules: it knows its neighbour cells, and every neighbour cell of a live neighbour. This module
tabulates that function per layer parity and evaluates it with a few numpy operations, ~20 times
faster, which the multi-agent environment needs (other Catoms move, so views are rarely reused).
Both paths must agree exactly; ``tests/sim/test_multi_navigation_env.py`` checks them against
each other.
"""

from __future__ import annotations

from collections.abc import Collection

import numpy as np

from .faults import ResolvedFaults
from .lattice import N_DIRECTIONS, NEIGHBOUR_OFFSETS, Cell
from .local_view import BelievedMotion
from .motion_rules import OCCUPIED, OUTSIDE, MotionRules
from .navigation_core import CellView
from .observation import TWO_HOP_OFFSETS
from .world import StateArray


def _reveals(offsets: tuple[Cell, ...], parity: int) -> tuple[np.ndarray, np.ndarray]:
    """For cells at ``offsets``: whether each is a neighbour, and which neighbours' answers reveal it."""
    near = NEIGHBOUR_OFFSETS[parity]
    own = np.array([o in near for o in offsets])
    reveal = np.zeros((len(offsets), len(near)), dtype=bool)
    for d, (nx, ny, nz) in enumerate(near):
        around = {(nx + dx, ny + dy, nz + dz) for dx, dy, dz in NEIGHBOUR_OFFSETS[nz & 1 ^ parity]}
        for j, o in enumerate(offsets):
            reveal[j, d] = o in around
    return own, reveal


class StateViews:
    """Views of Catoms in a grid's state arrays (any :class:`StateArray` of that grid) under ``rules``.

    ``targets``, if given, are the only cells a believed motion may lead to (the navigable region).
    """

    def __init__(self, states: StateArray, rules: MotionRules, targets: Collection[Cell] | None = None) -> None:
        self.rules = rules
        self.targets = targets
        base = states.index((0, 0, 0))
        # the cells a view reads, relative to the Catom, in one gather: neighbours, the rule's cells, two-hop cells
        self._cells = []
        self._reveals = []
        for p in (0, 1):
            offsets = (*NEIGHBOUR_OFFSETS[p], *rules.offsets(p), *TWO_HOP_OFFSETS[p])
            self._cells.append(np.array([states.index(o) - base for o in offsets], dtype=np.intp))
            self._reveals.append((_reveals(rules.offsets(p), p), _reveals(TWO_HOP_OFFSETS[p], p)))
        self._n_rule = len(rules.offsets(0))
        self._hop_cells = [self._cells[p][N_DIRECTIONS + self._n_rule :] for p in (0, 1)]
        self._masks: dict[tuple[int, bytes], tuple[np.ndarray, np.ndarray]] = {}
        self._motions: dict[tuple[Cell, int], BelievedMotion | None] = {}

    def _known(self, parity: int, live: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Masks to ``&`` with the true states of the rule's cells and of the two-hop cells, given the live neighbours.

        A known cell keeps its state; an unknown one reads as empty, except outside the grid (``OUTSIDE``
        has a bit of its own, which the rule mask keeps), as ``LocalView.neighbourhood`` does.
        """
        key = (parity, live.tobytes())
        found = self._masks.get(key)
        if found is None:
            (own, reveal), (hop_own, hop_reveal) = self._reveals[parity]
            rule_known = own | reveal[:, live].any(axis=1)
            hop_known = hop_own | hop_reveal[:, live].any(axis=1)
            found = np.where(rule_known, 0xFF, OUTSIDE).astype(np.uint8), np.where(hop_known, 0xFF, 0).astype(np.uint8)
            self._masks[key] = found
        return found

    def _motion(self, cell: Cell, link: int) -> BelievedMotion | None:
        """The motion of ``link`` from ``cell`` (None if it leaves the navigable region); one object per motion."""
        key = (cell, link)
        if key not in self._motions:
            x, y, z = cell
            po, to = self.rules.pivot_offsets[z & 1][link], self.rules.target_offsets[z & 1][link]
            target = (x + to[0], y + to[1], z + to[2])
            ok = self.targets is None or target in self.targets
            self._motions[key] = BelievedMotion((x + po[0], y + po[1], z + po[2]), target, link) if ok else None
        return self._motions[key]

    def around(self, states: StateArray, cell: Cell) -> bytes:
        """The states of the cells within two lattice steps of ``cell``: with the cell and the faults near it,
        everything a view there depends on (a cache key)."""
        return states.flat[self._hop_cells[cell[2] & 1] + states.index(cell)].tobytes()

    def view(self, states: StateArray, cell: Cell, resolved: ResolvedFaults) -> CellView:
        """What a Catom in ``cell`` believes it can do, and its occupancy input (``Observer.occupancy``)."""
        p = cell[2] & 1
        cells = states.flat[self._cells[p] + states.index(cell)]
        live = cells[:N_DIRECTIONS] == OCCUPIED
        if resolved.dead_cells:
            x, y, z = cell
            live &= np.array([(x + dx, y + dy, z + dz) not in resolved.dead_cells for dx, dy, dz in NEIGHBOUR_OFFSETS[p]])
        rule_mask, hop_mask = self._known(p, live)
        n = N_DIRECTIONS + self._n_rule
        links = self.rules.links
        believed = []
        for k in self.rules.feasible_links(p, (cells[N_DIRECTIONS:n] & rule_mask).tobytes()):
            link = links[k]
            if not live[link.mover_dir_to_pivot]:
                continue
            motion = self._motion(cell, k)
            if motion is None:
                continue
            if resolved and not resolved.allows(motion.pivot, link.pivot_from, link.pivot_to, cell, motion.target):
                continue
            believed.append(motion)
        return CellView(tuple(believed), _OCCUPANCY[cells[n:] & hop_mask])


_OCCUPANCY = np.array([1.0 if v == OCCUPIED else 0.0 for v in range(256)], dtype=np.float32)  # state -> input
