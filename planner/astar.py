"""A* over a mover's motion graph: the planning method of the A* baselines and of the firmware.

The graph is explored lazily from the world's motion rules, so a plan costs only the cells it
expands. Every motion has cost 1 and moves the mover's centre by at most sqrt(2) block sizes (a
rotation across a square face), so the straight-line distance divided by that is an admissible,
consistent heuristic.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from ..sim.faults import Fault, ResolvedFaults, resolve
from ..sim.lattice import Cell, world_position
from ..sim.motion_rules import DEFAULT_RULE, EMPTY, motion_rules
from ..sim.world import Motion, World, feasible_motions

_MAX_STEP = math.sqrt(2.0)


def lattice_heuristic(goal: Cell) -> Callable[[Cell], float]:
    gx, gy, gz = world_position(goal, 1.0)

    def h(cell: Cell) -> float:
        x, y, z = world_position(cell, 1.0)
        return math.sqrt((x - gx) ** 2 + (y - gy) ** 2 + (z - gz) ** 2) / _MAX_STEP

    return h


@dataclass
class Plan:
    """A shortest path (cells, start included) and its motions, or ``path=None`` if none exists."""

    path: list[Cell] | None
    motions: list[Motion] = field(default_factory=list)
    expanded: int = 0

    @property
    def length(self) -> int | None:
        return None if self.path is None else len(self.path) - 1


def astar(
    start: Cell,
    goal: Cell,
    successors: Callable[[Cell], Iterable[tuple[Cell, Motion | None]]],
    heuristic: Callable[[Cell], float] | None = None,
) -> Plan:
    """Generic A* with unit edge costs; ties go to the deeper node, then to the earlier push."""
    h = heuristic or lattice_heuristic(goal)
    counter = itertools.count()
    open_heap: list[tuple[float, int, int, Cell]] = [(h(start), 0, next(counter), start)]
    best: dict[Cell, int] = {start: 0}
    parent: dict[Cell, tuple[Cell, Motion | None]] = {}
    closed: set[Cell] = set()
    while open_heap:
        _, neg_g, _, cell = heapq.heappop(open_heap)
        if cell in closed:
            continue
        if cell == goal:
            path, motions = [cell], []
            while cell in parent:
                cell, motion = parent[cell]
                path.append(cell)
                if motion is not None:
                    motions.append(motion)
            return Plan(path[::-1], motions[::-1], len(closed))
        closed.add(cell)
        g = -neg_g + 1
        for nxt, motion in successors(cell):
            if nxt in closed or best.get(nxt, g + 1) <= g:
                continue
            best[nxt] = g
            parent[nxt] = (cell, motion)
            heapq.heappush(open_heap, (g + h(nxt), -g, next(counter), nxt))
    return Plan(None, [], len(closed))


class MoverSuccessors:
    """Motions of one mover over the static rest of a world, honouring a set of faults."""

    def __init__(self, world: World, mover: int, rule: str = DEFAULT_RULE, faults: Iterable[Fault] | None = None):
        rules = motion_rules(rule)
        self.start = world.cell_of(mover)
        self.mover = mover
        self.states = world.states.copy()
        if rules.variant.start_rule is None:
            self.states.set(self.start, EMPTY)
            self._start_rules = rules
        else:
            self._start_rules = motion_rules(rules.variant.start_rule)
        self.rules = rules
        cells = {m.id: m.cell for m in world if m.id != mover}
        self.faults: ResolvedFaults = resolve(world.faults if faults is None else faults, cells)

    def __call__(self, cell: Cell) -> list[tuple[Cell, Motion]]:
        rules = self._start_rules if cell == self.start else self.rules
        return [(m.target, m) for m in feasible_motions(self.states, rules, self.mover, cell, self.faults)]


def plan(
    world: World,
    mover: int,
    goal: Cell,
    rule: str = DEFAULT_RULE,
    faults: Iterable[Fault] | None = None,
    source: Cell | None = None,
) -> Plan:
    """Shortest motion sequence for ``mover`` to ``goal``, others static (``faults`` default: the world's)."""
    successors = MoverSuccessors(world, mover, rule, faults)
    return astar(source or successors.start, goal, successors)
