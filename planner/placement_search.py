"""Placement search: which cells the Catoms of a unit take, in which order, found under the motion rules.

The original code replays hand-written tables for each hop (a :class:`~.stream_task.StreamTask`);
here a depth-first search finds a :class:`~.stream_task.StreamPlan`:

* a lone Catom often cannot make a horizontal hop (the porous scaffold offers it no pivot on the
  way), so the first Catoms of the unit may park as *bridges* that the others pivot on; once the
  others are through, the bridges leave in an order in which each still finds a way (``unwind``);
* a dismantle leaves the source cells in an order where every Catom can get out and the structure
  stays in one piece each time one leaves (other units' Catoms count as they stand);
* a build takes the 10 frame cells in an order where every cell can still be reached once the
  earlier ones are occupied (the placed Catoms are pivots for the next ones).

Every check is a breadth-first reachability over the cells the unit may use (the boxes of the MMs
it holds), one Catom moving, the others static, on the occupancy of the moment. Plans are cached by
the occupancy around the task, relative to the task's reference seed: the regular scaffold repeats
the same local situations, so most hops are solved once per shape, Z parity and direction. How
far a search may go is a :class:`SearchLimits` (docs/reconfiguration.md §7.3, docs/planners.md §6).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache, cached_property

import numpy as np

from ..sim.lattice import Cell, connected_without, neighbours, world_position
from ..sim.motion_rules import DEFAULT_RULE, EMPTY, OCCUPIED, MotionRules, motion_rules
from ..sim.world import StateArray
from .reachability import Reach, ReachMemo, rule_window
from .stream_checks import Budget, Check, GiveUp, Phase, Upstream, relative
from .stream_task import StreamPlan, StreamTask


@dataclass(frozen=True)
class SearchLimits:
    """How far a placement search may go; the defaults and the measurements that chose them: docs/reconfiguration.md §7.3.

    * ``budget`` (reachability searches, >= 1): per number of bridges, per plan, its checks included,
      before the search gives up on that number;
    * ``long_way`` (motions, >= 0): a stream plan whose way from entry to exit is longer is weighed
      against the plan with one bridge more, and the one with fewer motions in all kept;
    * ``max_bridges`` (bridges, 0..5): most bridges a hop's plan may have (a hop's ten Catoms and its
      bridges leaving must fit the 16 slots of a step);
    * ``branching`` (cells, >= 1): candidate cells tried per choice (bridge cells, final cells), best first;
    * ``lookahead_budget`` (reachability searches, >= 1) and ``lookahead_bridges`` (0..``max_bridges``):
      the look-ahead's nested search for the next hop (:class:`Lookahead`).
    """

    budget: int = 60_000
    long_way: int = 6
    max_bridges: int = 3
    branching: int = 30
    lookahead_budget: int = 20_000
    lookahead_bridges: int = 2

    def __post_init__(self) -> None:
        for name in ("budget", "branching", "lookahead_budget"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.long_way < 0:
            raise ValueError(f"long_way must be >= 0 motions, got {self.long_way}")
        if not 0 <= self.max_bridges <= 5:
            raise ValueError(f"max_bridges must be in 0..5, got {self.max_bridges}")
        if not 0 <= self.lookahead_bridges <= self.max_bridges:
            raise ValueError(f"lookahead_bridges must be in 0..max_bridges ({self.max_bridges}), got {self.lookahead_bridges}")


@cache
def _position(cell: Cell) -> tuple[float, float, float]:
    return world_position(cell, 1.0)


def _distance(a: Cell, b: Cell) -> float:
    return math.dist(_position(a), _position(b))


@dataclass(frozen=True)
class _Window:
    """The cells the rules read around a region (:func:`~.reachability.rule_window`), as :meth:`_Search.may_leave`
    reads them: each one's place in one gather of flat indices, and those with a neighbour outside."""

    position: dict[Cell, int]
    index: np.ndarray
    border: frozenset[Cell]


@cache
def _leaving_window(region: frozenset[Cell], rules: MotionRules, layout: tuple[tuple[int, ...], Cell]) -> _Window:
    window = sorted(rule_window(region, rules))
    inside = set(window)
    shape, origin = layout
    local = np.array(window, dtype=np.intp).reshape(-1, 3) - np.array(origin, dtype=np.intp)
    if ((local < 0) | (local >= np.array(shape))).any():
        raise IndexError(f"the rules read cells outside the state array's box (origin {origin}, shape {shape})")
    index = local @ np.array([shape[1] * shape[2], shape[2], 1], dtype=np.intp)  # StateArray.index
    border = frozenset(c for c in window if any(n not in inside for n in neighbours(c)))
    return _Window({c: k for k, c in enumerate(window)}, index, border)


@dataclass(frozen=True)
class Lookahead:
    """A :class:`Check` that the next hop still has a plan once this hop's bridges stand (and ``inner`` holds).

    A hop's bridges may stand in the next MM's box, where they can close the next hop's way; so
    once a candidate plan is complete, the next hop is searched with its bridges standing as the
    next hop's :class:`Upstream` (within ``limits.lookahead_budget``, paid from the outer search's,
    with at most ``limits.lookahead_bridges`` bridges). Catoms in
    ``no_pivot`` that stand in the next hop's region only are taken out for that search: they are
    other units' Catoms on their way through the MMs ahead, gone once the unit is let in there (one
    standing on the next exit would otherwise rule out every streaming plan of this hop).
    """

    task: StreamTask
    after: StreamTask
    inner: Upstream | None = None
    rule: str = DEFAULT_RULE
    no_pivot: frozenset[Cell] = frozenset()
    limits: SearchLimits = SearchLimits()

    @property
    def region(self) -> frozenset[Cell]:
        return self.after.region | (self.inner.region if self.inner else frozenset())

    @cached_property
    def gone(self) -> tuple[Cell, ...]:
        """The cells of :attr:`no_pivot` in the next hop's region and not in this one's."""
        return tuple(sorted(c for c in self.no_pivot if c in self.after.region and c not in self.task.region))

    def key(self, origin: Cell) -> tuple:
        inner = self.inner.key(origin) if self.inner else ()
        return ("lookahead", relative([self.after.origin], origin), relative(self.gone, origin), inner)

    def __call__(
        self, phase: Phase, states: StateArray, taken: Cell | None, bridges: tuple[Cell, ...], budget: Budget
    ) -> bool:
        if self.inner is not None and not self.inner(phase, states, taken, bridges, budget):
            return False
        if phase is not Phase.DONE:
            return True
        work = states.copy()
        for cell in self.gone:
            work.set(cell, EMPTY)
        upstream = Upstream(self.task, bridges, True, self.after, self.rule, self.no_pivot)
        limits = self.limits
        nested = Budget(min(limits.lookahead_budget, budget.left), budget.memo)
        try:
            found = plan_stream(
                work,
                self.after,
                rule=self.rule,
                check=upstream,
                budget=nested,
                max_bridges=limits.lookahead_bridges,
                no_pivot=self.no_pivot,
                limits=limits,
            )
        finally:
            budget.spend(min(limits.lookahead_budget, budget.left) - max(nested.left, 0))
        return found is not None


@dataclass
class _Search:
    """One depth-first search for a plan with a given number of bridges."""

    states: StateArray
    rules: MotionRules
    task: StreamTask
    n_bridges: int
    check: Check | None
    budget: Budget
    no_pivot: frozenset[Cell] = frozenset()
    may_fill: frozenset[Cell] = frozenset()
    branching: int = SearchLimits.branching
    dynamic: set[Cell] = field(default_factory=set)  # unit cells occupied in the working states
    failed: set[tuple] = field(default_factory=set)

    @cached_property
    def leaving_no_pivot(self) -> frozenset[Cell]:
        return self.no_pivot | self.may_fill

    def leaving_reach(self, bridge: Cell) -> Reach:
        """What a bridge reaches when it leaves, the :attr:`may_fill` cells taken as filled but never as pivots.

        A bridge stands while the rest of the unit passes, and meanwhile other units build their
        MMs beside it: its way out must not need those cells empty, nor a Catom in them.
        """
        with self.states.reading(occupied=self.may_fill):
            self.budget.spend()
            return self.budget.memo.reach(self.states, self.rules, bridge, self.task.region, False, self.leaving_no_pivot)

    def reach(self, start: Cell) -> Reach:
        self.budget.spend()
        if start == self.task.entry:
            self.budget.spend()
            return self.budget.memo.reach_stream(self.states, self.rules, start, self.task.region, self.no_pivot)
        return self.budget.memo.reach(self.states, self.rules, start, self.task.region, False, self.no_pivot)

    def set(self, cell: Cell, occupied: bool) -> None:
        self.states.set(cell, OCCUPIED if occupied else EMPTY)
        (self.dynamic.add if occupied else self.dynamic.discard)(cell)

    def occupied(self, cell: Cell) -> bool:
        return self.states.get(cell) == OCCUPIED

    def may_leave(self, cell: Cell) -> bool:
        """The structure stays in one piece without the Catom in ``cell`` (other units' Catoms included).

        Only the cells the rules read around the region are looked at, the rest of the structure
        taken as connected: the answer then depends on nothing outside that window, which is what
        a cached plan is keyed on.
        """
        window = _leaving_window(self.task.region, self.rules, self.states.layout)
        occupancy = self.states.flat[window.index].tobytes()
        position = window.position

        def inside(c: Cell) -> bool:
            at = position.get(c)
            return at is not None and occupancy[at] == OCCUPIED

        return connected_without(cell, inside, window.border.__contains__)

    def admissible(self, phase: Phase, bridges: tuple[Cell, ...], taken: Cell | None = None) -> bool:
        return self.check is None or self.check(phase, self.states, taken, bridges, self.budget)

    def run(self) -> StreamPlan | None:
        task = self.task
        for cell in task.sources:
            self.set(cell, True)
        return self.place(0, (), (), (), list(task.sources), list(task.finals))

    def key(self, k: int, bridges: tuple[Cell, ...]) -> tuple:
        return (k, bridges, frozenset(self.dynamic))

    def origins(self, remaining: list[Cell], demand: Cell | None) -> list[tuple[Cell, Reach]]:
        """Where the next Catom can start from, with what it reaches: the entry, or a source cell that may leave."""
        task = self.task
        if task.entry is not None:
            return [(task.entry, self.reach(task.entry))]
        out = []
        for cell in remaining:
            if self.may_leave(cell):
                found = self.reach(cell)
                if len(found) > 1:
                    out.append((cell, found))
        target = demand or task.origin
        out.sort(key=lambda item: (demand is not None and demand not in item[1], _distance(item[0], target)))
        return out

    def place(
        self,
        k: int,
        bridges: tuple[Cell, ...],
        order: tuple[Cell, ...],
        taken: tuple[Cell, ...],
        remaining: list[Cell],
        finals: list[Cell],
    ) -> StreamPlan | None:
        """Catom ``k`` starts (``bridges``, ``order`` of sources and ``taken`` finals so far)."""
        task = self.task
        if k == task.count:
            return self.unwind(bridges, list(bridges), (), order, taken, finals)
        key = self.key(k, bridges)
        if key in self.failed:
            return None
        if k == self.n_bridges and not self.admissible(Phase.PASSING, bridges):
            self.failed.add(key)
            return None
        demand = task.exit if task.exit is not None else None
        for origin, found in self.origins(remaining, demand):
            if k < self.n_bridges:
                goals = self.bridge_cells(found, origin)
            elif task.exit is not None:
                goals = [task.exit] if task.exit in found else []
            else:
                goals = sorted((f for f in finals if f in found), key=lambda f: -found[f])[: self.branching]
            for goal in goals:
                result = self.step(k, origin, goal, bridges, order, taken, remaining, finals)
                if result is not None:
                    return result
        self.failed.add(key)
        return None

    def bridge_cells(self, found: Reach, origin: Cell) -> list[Cell]:
        """Bridge candidates among the cells reached, those that bring the next Catom nearest to the demand first.

        A bridge is a pivot for the Catoms after it: what it is worth shows in how close to the exit
        (or the final cells) the next Catom gets with it standing, and then in how few motions.
        """
        task = self.task
        excluded = {task.entry, task.exit, *task.finals, *task.sources}
        targets = [task.exit] if task.exit is not None else [f for f in task.finals if f not in self.dynamic]
        start = task.entry if task.entry is not None else origin
        scored = []
        for cell in found:
            if cell in excluded or cell in self.dynamic or cell == origin:
                continue
            self.states.set(cell, OCCUPIED)
            ahead = self.reach(start) if task.entry is not None else found
            self.states.set(cell, EMPTY)
            gap = min(_distance(c, t) for c in ahead for t in targets)
            motions = min((ahead[t] for t in targets if t in ahead), default=math.inf)
            scored.append((gap, motions, -len(ahead), _distance(cell, targets[0]), cell))
        scored.sort()
        return [cell for *_, cell in scored[: self.branching]]

    def step(
        self,
        k: int,
        origin: Cell,
        goal: Cell,
        bridges: tuple[Cell, ...],
        order: tuple[Cell, ...],
        taken: tuple[Cell, ...],
        remaining: list[Cell],
        finals: list[Cell],
    ) -> StreamPlan | None:
        task = self.task
        is_bridge = k < self.n_bridges
        is_source = task.entry is None
        if is_source:
            self.set(origin, False)
        if goal != task.exit:
            self.set(goal, True)
        try:
            phase = Phase.PLACING if is_bridge else Phase.PASSING
            if goal != task.exit and not self.admissible(phase, bridges + (goal,) if is_bridge else bridges, goal):
                return None
            if not is_bridge and task.exit is not None and task.entry is not None:
                # every further arrival meets the same cells: one check covers them all
                return self.unwind(bridges, list(bridges), (), order, taken, finals)
            return self.place(
                k + 1,
                bridges + (goal,) if is_bridge else bridges,
                order + (origin,) if is_source else order,
                taken if is_bridge or goal == task.exit else taken + (goal,),
                [c for c in remaining if c != origin],
                [f for f in finals if f != goal],
            )
        finally:
            if goal != task.exit:
                self.set(goal, False)
            if is_source:
                self.set(origin, True)

    def unwind(
        self,
        bridges: tuple[Cell, ...],
        parked: list[Cell],
        left: tuple[Cell, ...],
        order: tuple[Cell, ...],
        taken: tuple[Cell, ...],
        finals: list[Cell],
    ) -> StreamPlan | None:
        """The bridges leave one by one for the exit (or the remaining finals)."""
        task = self.task
        if not parked:
            return StreamPlan(bridges, order, taken, left) if self.admissible(Phase.DONE, bridges) else None
        key = ("unwind", frozenset(self.dynamic))
        if key in self.failed:
            return None
        for bridge in sorted(parked, key=lambda c: _distance(c, task.exit or finals[0])):
            if not self.may_leave(bridge):
                continue
            found = self.leaving_reach(bridge)
            goals = [task.exit] if task.exit in found else [] if task.exit is not None else [f for f in finals if f in found]
            for goal in goals[: self.branching]:
                self.set(bridge, False)
                if goal != task.exit:
                    self.set(goal, True)
                try:
                    if self.admissible(Phase.UNWINDING, bridges, None if goal == task.exit else goal):
                        result = self.unwind(
                            bridges,
                            [b for b in parked if b != bridge],
                            left + (bridge,),
                            order,
                            taken if goal == task.exit else taken + (goal,),
                            [f for f in finals if f != goal],
                        )
                        if result is not None:
                            return result
                finally:
                    if goal != task.exit:
                        self.set(goal, False)
                    self.set(bridge, True)
        self.failed.add(key)
        return None


def plan_stream(
    states: StateArray,
    task: StreamTask,
    *,
    rule: str = DEFAULT_RULE,
    check: Check | None = None,
    max_bridges: int | None = None,
    budget: int | Budget | None = None,
    no_pivot: frozenset[Cell] = frozenset(),
    may_fill: frozenset[Cell] = frozenset(),
    limits: SearchLimits = SearchLimits(),
    memo: ReachMemo | None = None,
) -> StreamPlan | None:
    """A plan for ``task`` on the occupancy ``states`` (the unit's own moving Catoms not in it), fewest bridges first.

    Fewest bridges, unless the way past them is long: a stream from an entry to an exit whose way
    takes more than ``limits.long_way`` motions is weighed against the next plan found with more bridges,
    and the one with fewer motions in all kept (every Catom of the stream walks the way, each bridge
    twice). Bridges on the way can shorten it for every Catom of the stream by more than their own
    walks add, and the Catoms then follow each other that much closer (docs/reconfiguration.md
    §7.3).

    ``check`` is asked about the intermediate occupancies (what must stay possible meanwhile, e.g.
    the previous hop's last Catoms getting through, see :class:`Upstream`). Catoms in ``no_pivot``
    may leave meanwhile: the plan never pivots on them (see :func:`~.reachability.reachable`); empty cells in
    ``may_fill`` may be filled meanwhile (other units building beside the hop): the bridges get
    out whether they are or not (see :meth:`_Search.leaving_reach`). None when no plan
    with up to ``max_bridges`` (default ``limits.max_bridges``) bridges is found within ``budget``
    (default ``limits.budget``) reachability searches (checks included). A number given as
    ``budget`` is for each number of bridges: proving that fewer bridges do not do costs most where
    more do, and must not leave the search for more without budget. The searches read ``memo`` (a
    :class:`Budget` given carries its own).
    """
    rules = motion_rules(rule)
    if max_bridges is None:
        max_bridges = limits.max_bridges
    if budget is None:
        budget = limits.budget
    if memo is None:
        memo = budget.memo if isinstance(budget, Budget) else ReachMemo()
    best: tuple[float, StreamPlan] | None = None  # (motions in all, plan) of a long way, to weigh
    for n_bridges in range(max_bridges + 1):
        spend = budget if isinstance(budget, Budget) else Budget(budget, memo)
        search = _Search(states.copy(), rules, task, n_bridges, check, spend, no_pivot, may_fill, limits.branching)
        try:
            found = search.run()
        except GiveUp:
            if spend is budget:
                break
            continue
        if found is None:
            continue
        if task.entry is None or task.exit is None:
            return found
        way = _stream_way(states, rules, task, found, no_pivot, spend.memo)
        motions = (task.count + n_bridges) * way
        if best is not None:
            return found if motions < best[0] else best[1]
        if way <= limits.long_way:
            return found
        best = (motions, found)
    return None if best is None else best[1]


def _stream_way(
    states: StateArray, rules: MotionRules, task: StreamTask, plan: StreamPlan, no_pivot: frozenset[Cell], memo: ReachMemo
) -> float:
    """Motions from the entry to the exit of ``task`` with ``plan``'s bridges standing."""
    assert task.entry is not None and task.exit is not None
    with states.reading(occupied=plan.bridges):
        return memo.stream_distance(states, rules, task.entry, task.exit, task.region, no_pivot)


class PlanCache:
    """Stream plans by the occupancy around the task, relative to its origin (translation invariant).

    One per run: it owns the run's reachability memo (:attr:`memo`, which the firmware's own
    searches read too) and the limits every search of the run keeps to.
    """

    def __init__(self, rule: str = DEFAULT_RULE, limits: SearchLimits = SearchLimits()) -> None:
        self.rule = rule
        self.limits = limits
        self.memo = ReachMemo()
        self._plans: dict[tuple, StreamPlan | None] = {}
        self._windows: dict[tuple, tuple[Cell, ...]] = {}
        self.hits = 0
        self.misses = 0

    def _window(self, shape: tuple, region: frozenset[Cell]) -> tuple[Cell, ...]:
        """The cells the rules may read from the relative ``region`` (sorted): what the key must hold."""
        found = self._windows.get(shape)
        if found is None:
            found = self._windows[shape] = tuple(sorted(rule_window(region, motion_rules(self.rule))))
        return found

    def plan(
        self,
        states: StateArray,
        task: StreamTask,
        check: Check | None = None,
        no_pivot: frozenset[Cell] = frozenset(),
        may_fill: frozenset[Cell] = frozenset(),
    ) -> StreamPlan | None:
        """:func:`plan_stream`, answered from the cache when the same local situation was solved before."""
        origin = task.origin
        back = (-origin[0], -origin[1], -origin[2])
        rel = task.shifted(back)
        region = rel.region
        extra: tuple = ()
        if check is not None:
            region = region | frozenset(relative(sorted(check.region), origin))
            extra = check.key(origin)
        shape = (rel.region, rel.sources, rel.entry, rel.exit, rel.finals, rel.count, region)
        window = self._window(shape, region)
        ox, oy, oz = origin
        cells = [(ox + c[0], oy + c[1], oz + c[2]) for c in window]
        key = (shape, bytes(states.get(c) + 2 * (c in no_pivot) + 4 * (c in may_fill) for c in cells), extra)
        if key in self._plans:
            self.hits += 1
            found = self._plans[key]
            return None if found is None else found.shifted(origin)
        self.misses += 1
        found = plan_stream(
            states, task, rule=self.rule, check=check, no_pivot=no_pivot, may_fill=may_fill, limits=self.limits, memo=self.memo
        )
        self._plans[key] = None if found is None else found.shifted(back)
        return found
