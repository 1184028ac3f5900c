"""What must stay possible while a hop's plan runs: the checks the placement search asks at each stage.

A search spends a :class:`Budget` of reachability searches (checks included) and reads them
through its :class:`~.reachability.ReachMemo`. :class:`Upstream` checks that the hop before, still
under way, gets its last Catoms through; the look-ahead (:class:`~.placement_search.Lookahead`)
that the next hop still has a plan.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Protocol

from ..sim.lattice import Cell
from ..sim.motion_rules import DEFAULT_RULE, EMPTY, OCCUPIED, motion_rules
from ..sim.world import StateArray
from .reachability import ReachMemo
from .stream_task import StreamTask


class GiveUp(Exception):
    """The search used its budget."""


@dataclass
class Budget:
    """Reachability searches a plan may still spend (nested checks spend from the same budget), and the memo they read."""

    left: int
    memo: ReachMemo = field(default_factory=ReachMemo)

    def spend(self, n: int = 1) -> None:
        self.left -= n
        if self.left < 0:
            raise GiveUp


class Phase(StrEnum):
    """When a plan's ``check`` is asked: a bridge was placed, the passers start (or one took a final cell), a bridge
    left, or the plan is complete (the occupancy is then the one after the hop)."""

    PLACING = "placing"
    PASSING = "passing"
    UNWINDING = "unwinding"
    DONE = "done"


class Check(Protocol):
    """What must stay possible while a plan runs, asked at each stage of the search.

    ``taken`` is the cell a Catom just took (a bridge, or a final cell), ``bridges`` the plan's
    bridges so far; ``states`` is the search's occupancy and must be left as it was found; every
    reachability search the check makes is paid from ``budget``.
    """

    @property
    def region(self) -> frozenset[Cell]:
        """The cells whose occupancy the check reads (besides the task's own)."""
        ...

    def key(self, origin: Cell) -> tuple:
        """What sets this check apart, relative to ``origin`` (for :class:`PlanCache`)."""
        ...

    def __call__(
        self, phase: Phase, states: StateArray, taken: Cell | None, bridges: tuple[Cell, ...], budget: Budget
    ) -> bool: ...


def relative(cells: Sequence[Cell], origin: Cell) -> tuple[Cell, ...]:
    return tuple((c[0] - origin[0], c[1] - origin[1], c[2] - origin[2]) for c in cells)


@dataclass(frozen=True)
class Upstream:
    """The hop before, still under way while this one starts: a :class:`Check` that its Catoms still get through.

    ``parked`` are its bridges still standing, in the order they will leave; ``passing`` whether
    Catoms of it are still to come through its entry; ``waiting`` the source cells of its Catoms
    yet to start. While this hop places its bridges and lets its first Catoms pass, the upstream
    Catoms must still reach the upstream exit (this hop's entry), and each new cell must be
    reachable with the upstream bridges standing; this hop's passage must work with the upstream
    bridges standing, and as each of them leaves. The bridges leave once every other upstream
    Catom is through: by then the waiting ones have left their sources.
    """

    task: StreamTask
    parked: tuple[Cell, ...]
    passing: bool
    downstream: StreamTask
    rule: str = DEFAULT_RULE
    no_pivot: frozenset[Cell] = frozenset()
    waiting: tuple[Cell, ...] = ()

    @property
    def region(self) -> frozenset[Cell]:
        return self.task.region

    def key(self, origin: Cell) -> tuple:
        cells = [self.task.entry or self.task.origin, *self.parked]
        return ("upstream", relative(cells, origin), self.passing, relative(self.waiting, origin))

    def __call__(
        self, phase: Phase, states: StateArray, taken: Cell | None, bridges: tuple[Cell, ...], budget: Budget
    ) -> bool:
        if phase in (Phase.UNWINDING, Phase.DONE):
            return True  # this hop's bridges leave once the upstream is through
        rules = motion_rules(self.rule)
        up, down = self.task, self.downstream
        assert down.entry is not None

        def reaches(start: Cell, goal: Cell | None, task: StreamTask, stream: bool = False) -> bool:
            budget.spend(1 + stream)
            memo = budget.memo
            if goal is None:
                return False
            if stream:
                return memo.stream_distance(states, rules, start, goal, task.region, self.no_pivot) < math.inf
            return memo.distance(states, rules, start, goal, task.region, False, self.no_pivot) < math.inf

        waiting = {cell: states.get(cell) for cell in self.waiting}  # put back as found, whatever stood there
        for cell in self.parked:
            states.set(cell, OCCUPIED)
        try:
            if taken is not None:
                states.set(taken, EMPTY)
                reached = reaches(down.entry, taken, down, stream=True)
                states.set(taken, OCCUPIED)
                if not reached:
                    return False
            if self.passing and up.entry is not None and not reaches(up.entry, up.exit, up, stream=True):
                return False
            for cell in waiting:
                states.set(cell, EMPTY)
            for cell in self.parked:  # each leaves in turn, the later ones still standing
                states.set(cell, EMPTY)
                if not reaches(cell, up.exit, up):
                    return False
            if phase is Phase.PASSING and taken is None and down.exit is not None:
                for k in range(len(self.parked) + 1):
                    for cell, state in waiting.items():
                        states.set(cell, state if k == 0 else EMPTY)
                    for j, cell in enumerate(self.parked):
                        states.set(cell, OCCUPIED if j >= k else EMPTY)
                    if not reaches(down.entry, down.exit, down, stream=True):
                        return False
            return True
        finally:
            for cell in self.parked:
                states.set(cell, EMPTY)
            for cell, state in waiting.items():
                states.set(cell, state)
