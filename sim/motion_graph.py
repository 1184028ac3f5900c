"""The motion graph of one mover over a static structure, and the distance oracle built on it.

Nodes are the cells the mover can reach; each directed edge is one (pivot, link) motion, so a
pair of cells may be joined by several edges. The graph is built once without faults: a fault
only ever forbids motions (it frees no cell), so the graph of a faulty structure is obtained by
switching edges off, which is what makes per-episode random faults cheap.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from .faults import NO_FAULTS, Fault, ResolvedFaults, resolve
from .lattice import Cell
from .motion_rules import DEFAULT_RULE, EMPTY, motion_rules
from .world import Motion, World, feasible_motions

UNREACHABLE = -1


@dataclass(frozen=True)
class EdgeMask:
    """Which motion edges survive a set of faults, and the cell adjacency they leave."""

    alive: np.ndarray  # bool per edge
    successors: tuple[tuple[int, ...], ...]  # distinct target node indices per node
    predecessors: tuple[tuple[int, ...], ...]


class MotionGraph:
    """Cells reachable by ``mover`` while every other module stays put, with all its motions.

    The mover is taken out of the structure (it is not its own pivot or obstacle), except under
    the ``loose-graph`` rule, which reproduces GillesAA's graph builder: there the module stays in
    its start cell while the edges between other cells are computed.
    """

    def __init__(self, world: World, mover: int, rule: str = DEFAULT_RULE) -> None:
        self.world_faults: tuple[Fault, ...] = world.faults
        self.rule = rule
        self.mover = mover
        self.start: Cell = world.cell_of(mover)
        rules = motion_rules(rule)
        states = world.states.copy()
        if rules.variant.start_rule is None:
            states.set(self.start, EMPTY)
        self.static_cells: dict[int, Cell] = {m.id: m.cell for m in world if m.id != mover}
        self.module_at: dict[Cell, int] = {c: i for i, c in self.static_cells.items()}
        self.nodes: list[Cell] = [self.start]
        self.index: dict[Cell, int] = {self.start: 0}
        self.motions: list[Motion] = []
        start_rules = motion_rules(rules.variant.start_rule) if rules.variant.start_rule else rules
        frontier = deque([self.start])
        while frontier:
            cell = frontier.popleft()
            for motion in feasible_motions(states, start_rules if cell == self.start else rules, mover, cell, NO_FAULTS):
                if motion.target not in self.index:
                    self.index[motion.target] = len(self.nodes)
                    self.nodes.append(motion.target)
                    frontier.append(motion.target)
                self.motions.append(motion)
        n = len(self.motions)
        self.edge_source = np.fromiter((self.index[m.source] for m in self.motions), dtype=np.int32, count=n)
        self.edge_target = np.fromiter((self.index[m.target] for m in self.motions), dtype=np.int32, count=n)
        self._edges_at_pivot: dict[Cell, list[int]] = {}
        self._edges_at_cell: dict[Cell, list[int]] = {}
        self._edges_from: dict[Cell, list[int]] = {}
        for k, m in enumerate(self.motions):
            self._edges_from.setdefault(m.source, []).append(k)
            self._edges_at_pivot.setdefault(m.pivot, []).append(k)
            self._edges_at_cell.setdefault(m.source, []).append(k)
            self._edges_at_cell.setdefault(m.target, []).append(k)
        self._masks: dict[frozenset[Fault], EdgeMask] = {}
        self._distances: dict[tuple[int, frozenset[Fault]], np.ndarray] = {}

    @property
    def n_nodes(self) -> int:
        return len(self.nodes)

    @property
    def n_edges(self) -> int:
        """Distinct directed cell pairs (several pivots may serve one pair)."""
        return sum(len(s) for s in self.mask().successors)

    def resolve(self, faults: Iterable[Fault] | None) -> ResolvedFaults:
        return resolve(self.world_faults if faults is None else faults, self.static_cells)

    def mask(self, faults: Iterable[Fault] | None = None) -> EdgeMask:
        """Edges intact under ``faults`` (default: the faults of the world the graph came from)."""
        key = frozenset(self.world_faults if faults is None else faults)
        found = self._masks.get(key)
        if found is None:
            found = self._build_mask(self.resolve(key))
            if len(self._masks) > 4096:
                self._masks.clear()
            self._masks[key] = found
        return found

    def _build_mask(self, resolved: ResolvedFaults) -> EdgeMask:
        alive = np.ones(len(self.motions), dtype=bool)
        if resolved:
            links = motion_rules(self.rule).links
            touched: set[int] = set()
            for cell in resolved.dead_cells | {p for p, _ in resolved.broken}:
                touched.update(self._edges_at_pivot.get(cell, ()))
            for cell in resolved.faulty_cells:
                touched.update(self._edges_at_cell.get(cell, ()))
            for k in touched:
                m = self.motions[k]
                link = links[m.link]
                alive[k] = resolved.allows(m.pivot, link.pivot_from, link.pivot_to, m.source, m.target)
        succ: list[set[int]] = [set() for _ in self.nodes]
        pred: list[set[int]] = [set() for _ in self.nodes]
        for k in np.flatnonzero(alive):
            a, b = int(self.edge_source[k]), int(self.edge_target[k])
            succ[a].add(b)
            pred[b].add(a)
        return EdgeMask(alive, tuple(tuple(sorted(s)) for s in succ), tuple(tuple(sorted(p)) for p in pred))

    def motions_from(self, cell: Cell, faults: Iterable[Fault] | None = None) -> list[Motion]:
        """Intact motions out of ``cell`` (in enumeration order)."""
        alive = self.mask(faults).alive
        return [self.motions[k] for k in self._edges_from.get(cell, ()) if alive[k]]

    def successors(self, cell: Cell, faults: Iterable[Fault] | None = None) -> list[Cell]:
        i = self.index.get(cell)
        if i is None:
            return []
        return [self.nodes[j] for j in self.mask(faults).successors[i]]

    def distances_to(self, goal: Cell, faults: Iterable[Fault] | None = None) -> np.ndarray:
        """Number of motions from every node to ``goal`` (``UNREACHABLE`` = -1): the reward's oracle."""
        key_faults = frozenset(self.world_faults if faults is None else faults)
        g = self.index.get(goal)
        key = (-1 if g is None else g, key_faults)
        found = self._distances.get(key)
        if found is None:
            found = np.full(len(self.nodes), UNREACHABLE, dtype=np.int32)
            if g is not None:
                pred = self.mask(key_faults).predecessors
                found[g] = 0
                frontier = deque([g])
                while frontier:
                    b = frontier.popleft()
                    for a in pred[b]:
                        if found[a] == UNREACHABLE:
                            found[a] = found[b] + 1
                            frontier.append(a)
            if len(self._distances) > 8192:
                self._distances.clear()
            self._distances[key] = found
        return found

    def distance(self, source: Cell, goal: Cell, faults: Iterable[Fault] | None = None) -> int | None:
        i = self.index.get(source)
        if i is None:
            return None
        d = int(self.distances_to(goal, faults)[i])
        return None if d == UNREACHABLE else d

    def shortest_path(
        self, goal: Cell, faults: Iterable[Fault] | None = None, source: Cell | None = None
    ) -> list[Cell] | None:
        """A shortest cell path (ties go to the node found first), or None if the goal is unreachable."""
        cell = self.start if source is None else source
        dist = self.distances_to(goal, faults)
        i = self.index.get(cell)
        if i is None or dist[i] == UNREACHABLE:
            return None
        succ = self.mask(faults).successors
        path = [cell]
        while dist[i] > 0:
            i = next(j for j in succ[i] if dist[j] == dist[i] - 1)
            path.append(self.nodes[i])
        return path
