"""Placement search: which cells the Catoms of a unit take, in which order, found under the motion rules.

A unit (the 10 frame Catoms of a dismantled MM) crosses the scaffold hop by hop. Each hop is a
*stream task* (:class:`StreamTask`): Catoms come from a supply -- the frame cells of the MM being
dismantled, or one after another at an MM's entry cell -- and go to a demand -- the next MM's entry
cell, one after another, or the frame (filling) cells of the MM being built (filled). The original
code replays hand-written tables for this; here a depth-first search finds a :class:`StreamPlan`:

* a lone Catom often cannot make a horizontal hop (the porous scaffold offers it no pivot on the
  way), so the first Catoms of the unit may park as *bridges* that the others pivot on; once the
  others are through, the bridges leave in an order in which each still finds a way (``unwind``);
* a dismantle leaves the source cells in an order where every Catom can get out and the Catoms
  left behind stay attached to the structure;
* a build takes the 10 frame cells in an order where every cell can still be reached once the
  earlier ones are occupied (the placed Catoms are pivots for the next ones).

Every check is a breadth-first reachability over the cells the unit may use (the boxes of the MMs
it holds), one Catom moving, the others static, on the occupancy of the moment. Plans are cached by
the occupancy around the task, relative to the task's reference seed: the regular scaffold repeats
the same local situations, so most hops are solved once per shape, Z parity and direction.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

from ..sim.lattice import Cell, neighbours, world_position
from ..sim.motion_rules import DEFAULT_RULE, EMPTY, OCCUPIED, MotionRules, motion_rules
from ..sim.world import StateArray

MAX_BRIDGES = 3
BRANCHING = 30  # candidate cells tried per choice, best first
BUDGET = 4000  # reachability searches per plan before the search gives up

Reach = dict[Cell, int]  # reachable cell -> number of motions


@dataclass(frozen=True)
class StreamTask:
    """One hop of a unit: ``count`` Catoms from ``sources`` (or arriving at ``entry``) to ``exit`` (or ``finals``).

    ``region`` holds the cells the Catoms may pass through or park in (the supply and final cells are
    added to it). ``origin`` is the seed of the MM the task is expressed from: it makes the task
    translatable, which is what the cache keys on.
    """

    origin: Cell
    region: frozenset[Cell]
    sources: tuple[Cell, ...] = ()
    entry: Cell | None = None
    exit: Cell | None = None
    finals: tuple[Cell, ...] = ()
    count: int = 10

    def __post_init__(self) -> None:
        if (not self.sources) == (self.entry is None):
            raise ValueError("a stream task has either source cells or an entry cell")
        if (not self.finals) == (self.exit is None):
            raise ValueError("a stream task has either an exit cell or final cells")
        if self.sources and len(self.sources) != self.count or self.finals and len(self.finals) != self.count:
            raise ValueError(f"a stream task of {self.count} Catoms needs as many source and final cells")
        object.__setattr__(self, "region", frozenset(self.region) | set(self.sources) | set(self.finals))

    def shifted(self, by: Cell) -> StreamTask:
        def move(c: Cell) -> Cell:
            return (c[0] + by[0], c[1] + by[1], c[2] + by[2])

        return StreamTask(
            move(self.origin),
            frozenset(map(move, self.region)),
            tuple(map(move, self.sources)),
            None if self.entry is None else move(self.entry),
            None if self.exit is None else move(self.exit),
            tuple(map(move, self.finals)),
            self.count,
        )


@dataclass(frozen=True)
class StreamPlan:
    """How a unit makes one hop.

    The i-th Catom to start (in ``sources`` order, or in order of arrival at the entry) parks on
    ``bridges[i]`` while ``i < len(bridges)``; every later Catom goes to the exit, or to the next
    cell of ``finals``. When all those are through, the bridges leave in ``unwind`` order, for the
    exit or the last cells of ``finals``.
    """

    bridges: tuple[Cell, ...] = ()
    sources: tuple[Cell, ...] = ()
    finals: tuple[Cell, ...] = ()
    unwind: tuple[Cell, ...] = ()

    def shifted(self, by: Cell) -> StreamPlan:
        def move(cells: tuple[Cell, ...]) -> tuple[Cell, ...]:
            return tuple((c[0] + by[0], c[1] + by[1], c[2] + by[2]) for c in cells)

        return StreamPlan(move(self.bridges), move(self.sources), move(self.finals), move(self.unwind))

    def goal_of(self, k: int, task: StreamTask) -> Cell:
        """Where the ``k``-th Catom to start goes first (a bridge, the exit or a final cell)."""
        n_bridges = len(self.bridges)
        if k < n_bridges:
            return self.bridges[k]
        return task.exit if task.exit is not None else self.finals[k - n_bridges]

    def unwind_goal(self, bridge: Cell, task: StreamTask) -> Cell:
        """Where a bridge goes when it leaves."""
        if task.exit is not None:
            return task.exit
        return self.finals[task.count - len(self.bridges) + self.unwind.index(bridge)]


def reachable(
    states: StateArray,
    rules: MotionRules,
    start: Cell,
    region: frozenset[Cell],
    blocked: frozenset[tuple[Cell, Cell]] = frozenset(),
) -> Reach:
    """Cells of ``region`` that one Catom in ``start`` reaches, the others static (``start`` is read as empty).

    ``blocked`` motions (source, target) are known to fail (a fault the Catom ran into).
    """
    index = states.index(start)
    before = states.flat[index]
    states.flat[index] = EMPTY
    try:
        depth = {start: 0}
        frontier = deque([start])
        while frontier:
            cell = frontier.popleft()
            x, y, z = cell
            p = z & 1
            targets = rules.target_offsets[p]
            d = depth[cell] + 1
            for k in rules.feasible_links(p, states.neighbourhood(rules, cell)):
                o = targets[k]
                t = (x + o[0], y + o[1], z + o[2])
                if t in region and t not in depth and (cell, t) not in blocked:
                    depth[t] = d
                    frontier.append(t)
        return depth
    finally:
        states.flat[index] = before


def shortest_path(
    states: StateArray,
    rules: MotionRules,
    start: Cell,
    goal: Cell,
    region: frozenset[Cell],
    blocked: frozenset[tuple[Cell, Cell]] = frozenset(),
) -> list[Cell] | None:
    """A shortest cell path from ``start`` to ``goal`` inside ``region`` (breadth first), or None."""
    if start == goal:
        return [start]
    index = states.index(start)
    before = states.flat[index]
    states.flat[index] = EMPTY
    try:
        parent: dict[Cell, Cell] = {start: start}
        frontier = deque([start])
        while frontier:
            cell = frontier.popleft()
            x, y, z = cell
            p = z & 1
            targets = rules.target_offsets[p]
            for k in rules.feasible_links(p, states.neighbourhood(rules, cell)):
                o = targets[k]
                t = (x + o[0], y + o[1], z + o[2])
                if t in region and t not in parent and (cell, t) not in blocked:
                    parent[t] = cell
                    if t == goal:
                        path = [t]
                        while path[-1] != start:
                            path.append(parent[path[-1]])
                        return path[::-1]
                    frontier.append(t)
        return None
    finally:
        states.flat[index] = before


def _distance(a: Cell, b: Cell) -> float:
    pa, pb = world_position(a, 1.0), world_position(b, 1.0)
    return math.dist(pa, pb)


class _GiveUp(Exception):
    """The search used its budget."""


@dataclass
class _Search:
    """One depth-first search for a plan with a given number of bridges."""

    states: StateArray
    rules: MotionRules
    task: StreamTask
    n_bridges: int
    check: Callable[[StateArray], bool] | None
    budget: int
    dynamic: set[Cell] = field(default_factory=set)  # unit cells occupied in the working states
    failed: set[tuple] = field(default_factory=set)

    def reach(self, start: Cell) -> Reach:
        self.budget -= 1
        if self.budget < 0:
            raise _GiveUp
        return reachable(self.states, self.rules, start, self.task.region)

    def set(self, cell: Cell, occupied: bool) -> None:
        self.states.set(cell, OCCUPIED if occupied else EMPTY)
        (self.dynamic.add if occupied else self.dynamic.discard)(cell)

    def attached(self) -> bool:
        """Every unit Catom still touches the rest of the structure through occupied cells."""
        states, dynamic = self.states, self.dynamic
        settled: set[Cell] = set()
        for start in dynamic:
            if start in settled:
                continue
            seen, frontier, anchored = {start}, [start], False
            while frontier and not anchored:
                for n in neighbours(frontier.pop()):
                    if n in seen or states.get(n) != OCCUPIED:
                        continue
                    if n not in dynamic:
                        anchored = True
                        break
                    seen.add(n)
                    frontier.append(n)
            if not anchored:
                return False
            settled |= seen
        return True

    def admissible(self) -> bool:
        return self.attached() and (self.check is None or self.check(self.states))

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
            self.set(cell, False)
            ok = self.attached()
            self.set(cell, True)
            if ok:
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
        demand = task.exit if task.exit is not None else None
        for origin, found in self.origins(remaining, demand):
            if k < self.n_bridges:
                goals = self.bridge_cells(found, origin)
            elif task.exit is not None:
                goals = [task.exit] if task.exit in found else []
            else:
                goals = sorted((f for f in finals if f in found), key=lambda f: -found[f])[:BRANCHING]
            for goal in goals:
                result = self.step(k, origin, goal, bridges, order, taken, remaining, finals)
                if result is not None:
                    return result
        self.failed.add(key)
        return None

    def bridge_cells(self, found: Reach, origin: Cell) -> list[Cell]:
        task = self.task
        excluded = {task.entry, task.exit, *task.finals, *task.sources}
        target = task.exit if task.exit is not None else task.finals[0]
        cells = [c for c in found if c not in excluded and c not in self.dynamic and c != origin]
        cells.sort(key=lambda c: (_distance(c, target), c))
        return cells[:BRANCHING]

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
            if not self.admissible():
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
            return StreamPlan(bridges, order, taken, left)
        key = ("unwind", frozenset(self.dynamic))
        if key in self.failed:
            return None
        for bridge in sorted(parked, key=lambda c: _distance(c, task.exit or finals[0])):
            found = self.reach(bridge)
            goals = [task.exit] if task.exit in found else [] if task.exit is not None else [f for f in finals if f in found]
            for goal in goals[:BRANCHING]:
                self.set(bridge, False)
                if goal != task.exit:
                    self.set(goal, True)
                try:
                    if self.admissible():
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
    check: Callable[[StateArray], bool] | None = None,
    max_bridges: int = MAX_BRIDGES,
    budget: int = BUDGET,
) -> StreamPlan | None:
    """A plan for ``task`` on the occupancy ``states`` (the unit's own moving Catoms not in it), fewest bridges first.

    ``check`` is asked about every intermediate occupancy (what must stay possible meanwhile, e.g. the
    previous hop's last Catoms getting through). ``states`` is restored before returning. None when
    no plan with up to ``max_bridges`` bridges is found within ``budget`` reachability searches.
    """
    rules = motion_rules(rule)
    work = states.copy()
    for n_bridges in range(max_bridges + 1):
        search = _Search(work, rules, task, n_bridges, check, budget)
        try:
            found = search.run()
        except _GiveUp:
            found = None
        budget = max(search.budget, 0)
        if found is not None:
            return found
        if budget == 0:
            return None
        work = states.copy()
    return None


class PlanCache:
    """Stream plans by the occupancy around the task, relative to its origin (translation invariant)."""

    def __init__(self, rule: str = DEFAULT_RULE) -> None:
        self.rule = rule
        self._plans: dict[tuple, StreamPlan | None] = {}
        self._windows: dict[tuple, tuple[tuple[Cell, ...], tuple[Cell, ...]]] = {}
        self.hits = 0
        self.misses = 0

    def _window(self, task: StreamTask) -> tuple[tuple[Cell, ...], tuple[Cell, ...]]:
        """The cells the rules may read while the task runs (relative to the origin, sorted), and the relative task."""
        rel = task.shifted((-task.origin[0], -task.origin[1], -task.origin[2]))
        shape = (rel.region, rel.sources, rel.entry, rel.exit, rel.finals, rel.count)
        found = self._windows.get(shape)
        if found is None:
            rules = motion_rules(self.rule)
            cells = {(c[0] + o[0], c[1] + o[1], c[2] + o[2]) for c in rel.region for o in rules.offsets(c[2] & 1)}
            found = (tuple(sorted(cells | rel.region)), shape)  # type: ignore[assignment]
            self._windows[shape] = found  # type: ignore[assignment]
        return found  # type: ignore[return-value]

    def plan(
        self, states: StateArray, task: StreamTask, extra_key: Iterable[object] = (), **kwargs: object
    ) -> StreamPlan | None:
        """:func:`plan_stream`, answered from the cache when the same local situation was solved before.

        ``extra_key`` must tell apart what ``kwargs`` (e.g. a ``check``) make differ, relative to the origin.
        """
        window, shape = self._window(task)
        ox, oy, oz = task.origin
        key = (shape, bytes(states.get((ox + c[0], oy + c[1], oz + c[2])) for c in window), tuple(extra_key))
        if key in self._plans:
            self.hits += 1
            found = self._plans[key]
            return None if found is None else found.shifted(task.origin)
        self.misses += 1
        found = plan_stream(states, task, rule=self.rule, **kwargs)  # type: ignore[arg-type]
        self._plans[key] = None if found is None else found.shifted((-ox, -oy, -oz))
        return found


def replay_ok(states: StateArray, task: StreamTask, plan: StreamPlan, rule: str = DEFAULT_RULE) -> bool:
    """Whether ``plan`` runs on ``states`` one Catom at a time (a test oracle for :func:`plan_stream`)."""
    rules = motion_rules(rule)
    work = states.copy()
    for cell in task.sources:
        work.set(cell, OCCUPIED)
    n_bridges = len(plan.bridges)
    starts: Sequence[Cell] = plan.sources if task.sources else [task.entry] * task.count  # type: ignore[list-item]
    if len(starts) != task.count:
        return False
    for k, start in enumerate(starts):
        goal = plan.goal_of(k, task)
        if goal not in reachable(work, rules, start, task.region):
            return False
        if task.sources:
            work.set(start, EMPTY)
        if goal != task.exit:
            work.set(goal, OCCUPIED)
    for bridge in plan.unwind:
        goal = plan.unwind_goal(bridge, task)
        if goal not in reachable(work, rules, bridge, task.region):
            return False
        work.set(bridge, EMPTY)
        if goal != task.exit:
            work.set(goal, OCCUPIED)
    return len(plan.unwind) == n_bridges
