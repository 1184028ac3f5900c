"""Meta-module reconfiguration planning: which MMs dismantle, where their units stream, what they build.

Two planners, both centralised and deterministic (docs/planners.md §4):

* :func:`plan_two_stage` -- G3 (docs/planners.md §4.1): a goal cover per connected goal region
  (how many units each border MM must receive and how they spread into the empty target
  positions), then one global flow from the sources to the border MMs. Several units may cross an
  MM one after the other.
* :func:`plan_unit_capacity` -- G1 (docs/planners.md §4.2): iterations of a unit-node-capacity flow
  from the leaf sources of a 0/1-weighted BFS tree, so that streams of one iteration never share an MM.

The flows themselves (Edmonds-Karp, the spread flow, the goal cover, the global flow) are in
:mod:`.flows`.

Flows are then turned into unit moves (:class:`~.plan.UnitMove`), the MM sequence each
dismantled unit follows, under three rules: a source leaves only after every unit that crosses it
has left it (docs/planners.md §4.1 step 5), a unit crosses a new MM only once it is built, and an
MM is filled only after every unit that crosses it has left it. Surplus units (the target has
fewer MMs than the initial structure) fill MMs of the target, as G1 does.

The moves come in a feasible sequential order, found by playing the flow unit by unit; their
dependencies let an executor run them in parallel: every MM admits units in that order (which
holds all the rules above and excludes deadlocks), and a source empties ahead of an earlier one
only if that cannot cut the structure. One guard stays dynamic, for the executor: a unit that
empties its source starts only if the rest stays connected (:func:`keeps_connected`).

What a plan cannot do is reported in :class:`~.plan.ReconfigurationPlan` (``unbuilt``, ``unfilled``,
``stranded``, ``issues``), never raised.
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict, deque
from collections.abc import Hashable, Mapping, Sequence, Set
from dataclasses import dataclass, field

from ..sim.scaffold import MMCoord
from .flows import SINK, SOURCE, cancel_cycles, edmonds_karp, global_flow, goal_cover
from .mm_graph import cut_mms, is_connected, keeps_connected, mm_neighbours
from .plan import Dependency, MMSetLike, MoveKind, ReconfigurationPlan, UnitMove, as_mm_map


@dataclass
class _State:
    """The structure as planned moves change it, in planning order."""

    target: dict[MMCoord, bool]
    present: set[MMCoord]
    filled: set[MMCoord]
    supply: dict[MMCoord, int]  # units still to leave each source
    drafts: list[tuple[MoveKind, tuple[MMCoord, ...], int, bool]] = field(default_factory=list)
    issues: list[str] = field(default_factory=list)
    closed: frozenset[tuple[MMCoord, MMCoord]] = frozenset()  # MM links no unit can cross (faults)
    spent: frozenset[MMCoord] = frozenset()  # MMs that stand but neither give a unit nor let one through

    @classmethod
    def start(
        cls,
        initial: dict[MMCoord, bool],
        target: dict[MMCoord, bool],
        closed: Set[tuple[MMCoord, MMCoord]] = frozenset(),
        spent: Set[MMCoord] = frozenset(),
    ) -> _State:
        filled = {m for m, f in initial.items() if f}
        state = cls(dict(target), set(initial), filled, {}, closed=frozenset(closed), spent=frozenset(spent))
        for m, f in initial.items():
            if m in state.spent:
                continue
            if m not in target:
                state.supply[m] = 2 if f else 1
            elif f and not target[m]:
                state.issues.append(f"MM {m} is filled initially but not in the target: emptying a pore is not planned")
        if not is_connected(state.present):
            state.issues.append("the initial structure is not connected")
        return state

    def is_open(self, m: MMCoord) -> bool:
        return m in self.present and m not in self.filled and m not in self.spent

    def sources(self) -> list[MMCoord]:
        return sorted(s for s, k in self.supply.items() if k > 0)

    def unbuilt(self) -> list[MMCoord]:
        return sorted(t for t in self.target if t not in self.present)

    def required_fills(self) -> list[MMCoord]:
        return sorted(t for t, f in self.target.items() if f and t in self.present and t not in self.filled)

    def surplus(self) -> int:
        """Units beyond what the target still needs (builds, plus fills of target MMs marked filled)."""
        pending_fills = sum(1 for t, f in self.target.items() if f and t not in self.filled)
        return sum(self.supply.values()) - len(self.unbuilt()) - pending_fills

    def may_leave(self, source: MMCoord) -> bool:
        """The next unit of ``source`` may go: it only empties the MM if the rest stays connected."""
        return self.supply[source] > 1 or keeps_connected(self.present, source)

    def record(self, kind: MoveKind, path: Sequence[MMCoord], iteration: int) -> None:
        source, last = path[0], path[-1]
        self.supply[source] -= 1
        empties = self.supply[source] == 0
        if empties:
            self.present.discard(source)
            self.filled.discard(source)
        if kind is MoveKind.BUILD:
            self.present.add(last)
        else:
            self.filled.add(last)
        self.drafts.append((kind, tuple(path), iteration, empties))


def _dependencies(
    initial: Set[MMCoord], drafts: list[tuple[MoveKind, tuple[MMCoord, ...], int, bool]]
) -> list[tuple[Dependency, ...]]:
    """Each MM admits units in planning order; a source empties early only where that is harmless.

    The first rule holds every safety rule of the sequential plan at once: a source's own unit
    comes after the units crossing it, a new MM is crossed only once built, an MM is filled only
    after the units crossing it; and no move ever waits for a later one, so there is no deadlock.
    The second: a source that empties later in the plan waits for an earlier one when emptying it
    first would cut the structure at the earlier one's turn (checked pair by pair).
    """
    visit: dict[MMCoord, tuple[int, bool]] = {}  # MM -> (last move through it so far, whether it ended there)
    out: list[list[Dependency]] = []
    for j, (_, path, _, _) in enumerate(drafts):
        after = []
        for k, m in enumerate(path):
            if m in visit:
                i, ended = visit[m]
                after.append(Dependency(i, None if ended else m, m if k else None))
            visit[m] = (j, k == len(path) - 1)
        out.append(after)
    structure = set(initial)
    departures = [j for j, draft in enumerate(drafts) if draft[3]]
    for j, (kind, path, _, empties) in enumerate(drafts):
        if empties:
            structure.discard(path[0])
            cuts = cut_mms(structure)
            for k in departures:
                if k > j and drafts[k][1][0] in cuts:
                    out[k].append(Dependency(j, path[0]))
        if kind is MoveKind.BUILD:
            structure.add(path[-1])
    return [tuple(dict.fromkeys(after)) for after in out]


def _finish(
    method: str,
    initial: dict[MMCoord, bool],
    state: _State,
    border: list[MMCoord],
    entry_flow: dict[MMCoord, int],
    round_flows: list[int],
    barrier: bool,
) -> ReconfigurationPlan:
    if barrier:
        by_iteration: dict[int, list[int]] = defaultdict(list)
        for j, draft in enumerate(state.drafts):
            by_iteration[draft[2]].append(j)
        after = [tuple(Dependency(i) for i in by_iteration.get(d[2] - 1, ())) for d in state.drafts]
    else:
        after = _dependencies(initial.keys(), state.drafts)
    moves = tuple(UnitMove(j, *draft[:2], after[j], *draft[2:]) for j, draft in enumerate(state.drafts))
    target = state.target
    if state.surplus() < 0 and not state.sources():
        state.issues.append(f"{-state.surplus()} more unit(s) needed than the initial structure can give")
    return ReconfigurationPlan(
        method,
        initial,
        dict(target),
        tuple(sorted(initial.keys() - target.keys())),
        tuple(border),
        entry_flow,
        tuple(round_flows),
        moves,
        {m: m in state.filled for m in sorted(state.present)},
        tuple(state.unbuilt()),
        tuple(sorted(t for t, f in target.items() if f and t not in state.filled)),
        tuple(state.sources()),
        tuple(state.issues),
    )


def _border(state: _State) -> list[MMCoord]:
    empty = set(state.unbuilt())
    return [
        m
        for m in sorted(state.present)
        if m in state.target and state.is_open(m) and any(n in empty and (m, n) not in state.closed for n in mm_neighbours(m))
    ]


class _Walker:
    """Remaining flow on MM edges, consumed unit by unit along the lexicographically first edge."""

    def __init__(self, flow: Mapping[tuple[MMCoord, MMCoord], int]) -> None:
        self.remaining: Counter[tuple[MMCoord, MMCoord]] = Counter(flow)
        self.inflow: Counter[MMCoord] = Counter()
        self.out: dict[MMCoord, list[MMCoord]] = defaultdict(list)
        for (u, v), f in sorted(flow.items()):
            self.inflow[v] += f
            self.out[u].append(v)

    def step(self, u: MMCoord) -> MMCoord | None:
        for v in self.out.get(u, ()):
            if self.remaining[(u, v)] > 0:
                self.remaining[(u, v)] -= 1
                self.inflow[v] -= 1
                return v
        return None


class _ReadyQueue:
    """Sources whose routed units may go (all crossings done, docs/planners.md §4.1 step 5), in the order they became ready.

    First come, first planned (ties in lexicographic order): the planning order then interleaves
    independent streams as a parallel run would, rather than finishing one stream before the next,
    so the dependencies derived from it constrain a parallel run less.
    """

    def __init__(self, units: Counter[MMCoord], walker: _Walker) -> None:
        self.units, self.walker = units, walker
        self.queue: list[MMCoord] = []

    def pop(self, state: _State) -> MMCoord | None:
        ready = (s for s, k in sorted(self.units.items()) if k > 0 and self.walker.inflow[s] == 0)
        self.queue += [s for s in ready if s not in self.queue]
        for s in self.queue:
            if state.may_leave(s):
                self.queue.remove(s)
                self.units[s] -= 1
                return s
        return None


def _report_blocked(state: _State, units: Counter[MMCoord], what: str) -> None:
    blocked = sorted(s for s, k in units.items() if k > 0)
    if blocked:
        names = ", ".join(map(str, blocked))
        state.issues.append(f"{what}: no safe order for the units of {names} (leaving would disconnect the structure)")


def _build_round(state: _State, iteration: int, spread: bool) -> tuple[int, list[MMCoord], dict[MMCoord, int]]:
    """One two-stage round: goal cover, global flow, then units in a safe order. Returns (value, border, entry)."""
    border = _border(state)
    covers = goal_cover(border, state.unbuilt(), state.closed)
    entry = {b: k for cover in covers for b, k in cover.entry_flow.items()}
    supply = {s: state.supply[s] for s in state.sources()}
    flow = global_flow(state.present, supply, entry, state.filled | state.spent, spread, state.closed)
    unreachable = sorted(set(state.unbuilt()) - {p for cover in covers for p in cover.positions})
    if unreachable:
        listed = ", ".join(map(str, unreachable[:5])) + (" ..." if len(unreachable) > 5 else "")
        state.issues.append(f"round {iteration}: no MM that stays borders the target region of {listed}")
    if flow.value == 0 and covers:
        state.issues.append(f"round {iteration}: no source can reach any of the border MMs {', '.join(map(str, border))}")
    walker = _Walker(flow.flow)
    goal = _Walker({e: f for cover in covers for e, f in cover.flow.items()})
    sink = Counter(flow.sink_flow)
    units = Counter(flow.source_flow)
    ready = _ReadyQueue(units, walker)
    while (s := ready.pop(state)) is not None:
        path = [s]
        while sink[path[-1]] == 0:
            nxt = walker.step(path[-1])
            if nxt is None:
                state.issues.append(f"round {iteration}: the global flow from {s} ends at {path[-1]}")
                return flow.value, border, entry
            path.append(nxt)
        sink[path[-1]] -= 1
        while path[-1] in state.present:
            nxt = goal.step(path[-1])
            if nxt is None:
                state.issues.append(f"round {iteration}: the goal cover from {path[-1]} has no edge left for the unit of {s}")
                return flow.value, border, entry
            path.append(nxt)
        state.record(MoveKind.BUILD, path, iteration)
    _report_blocked(state, units, f"round {iteration}")
    return flow.value, border, entry


def _fill_round(state: _State, iteration: int, candidates: list[MMCoord]) -> int:
    """Fill ``candidates`` (one unit each) from the remaining sources; units go as deep as the flow goes."""
    supply = {s: state.supply[s] for s in state.sources()}
    n = len(state.present)
    capacity: dict[tuple[Hashable, Hashable], int] = {(SOURCE, s): k for s, k in supply.items()}
    for u in sorted(state.present):
        for v in mm_neighbours(u):
            if (u, v) in state.closed:
                continue
            if state.is_open(v) and (u in supply or (state.is_open(u) and v not in supply)):
                capacity[(u, v)] = n
    capacity.update({(x, SINK): 1 for x in candidates})
    value, raw = edmonds_karp(capacity, [SINK, SOURCE, *sorted(state.present)], SOURCE, SINK)
    walker = _Walker(cancel_cycles({(u, v): f for (u, v), f in raw.items() if u != SOURCE and v != SINK}))  # type: ignore[misc]
    units = Counter({s: raw.get((SOURCE, s), 0) for s in supply})
    sink = Counter({x: raw.get((x, SINK), 0) for x in candidates})
    ready = _ReadyQueue(units, walker)
    while (s := ready.pop(state)) is not None:
        path = [s]
        while (nxt := walker.step(path[-1])) is not None:
            path.append(nxt)
        if sink[path[-1]] == 0:
            state.issues.append(f"round {iteration}: the fill flow from {s} ends at {path[-1]}, not a fill target")
            return value
        sink[path[-1]] -= 1
        state.record(MoveKind.FILL, path, iteration)
    _report_blocked(state, units, f"round {iteration} (fill)")
    return value


def _fill_candidates(state: _State) -> list[MMCoord]:
    """Target MMs marked filled first; when units are left over, any open MM of the target."""
    required = state.required_fills()
    if required or state.surplus() <= 0:
        return required
    return [m for m in sorted(state.present) if m in state.target and state.is_open(m)]


def plan_two_stage(
    initial: MMSetLike,
    target: MMSetLike,
    *,
    max_rounds: int = 8,
    spread: bool = True,
    closed: Set[tuple[MMCoord, MMCoord]] = frozenset(),
    spent: Set[MMCoord] = frozenset(),
) -> ReconfigurationPlan:
    """G3 (docs/planners.md §4.1): goal cover + global flow, repeated on what is left while a round helps.

    The first round is the original's single computation; later rounds (rarely needed) replan what
    the first could not route, then surplus units fill target MMs. ``spread``: the global flow is
    :func:`spread_flow`'s rather than Edmonds-Karp's (``spread=False``: the original's flow).
    ``closed``: MM links ``(from, to)`` no unit may cross (faults closed them); ``spent``: MMs that
    stand but give no unit and let none through (a unit stopped in them). Without both, the plan of
    the fault-free structure.
    """
    start, goal = as_mm_map(initial), as_mm_map(target)
    state = _State.start(start, goal, closed, spent)
    round_flows: list[int] = []
    first_border: list[MMCoord] = []
    first_entry: dict[MMCoord, int] = {}
    for iteration in range(max_rounds):
        before = len(state.drafts)
        if state.unbuilt() and state.sources():
            value, border, entry = _build_round(state, iteration, spread)
            if not round_flows:
                first_border, first_entry = border, entry
            round_flows.append(value)
        if len(state.drafts) == before and state.sources() and (candidates := _fill_candidates(state)):
            round_flows.append(_fill_round(state, iteration, candidates))
        if len(state.drafts) == before:
            break
    if not round_flows:
        first_border = _border(state)
    return _finish("two-stage", start, state, first_border, first_entry, round_flows, barrier=False)


# --- G1: unit node capacity, iterations -----------------------------------------------------------------


def source_tree(structure: Set[MMCoord], sources: Set[MMCoord], root: MMCoord) -> dict[MMCoord, MMCoord]:
    """Parent of each MM in G1's coordination tree (docs/planners.md §4.2): BFS from ``root`` where entering a source costs 1.

    A 0/1 BFS: each MM keeps the neighbour that last improved its distance (neighbours scanned in
    lexicographic order), so the tree prefers to run through MMs that stay.
    """
    dist = {root: 0}
    parent: dict[MMCoord, MMCoord] = {}
    queue = deque([root])
    while queue:
        u = queue.popleft()
        for v in mm_neighbours(u):
            if v not in structure:
                continue
            w = 1 if v in sources else 0
            if dist[u] + w < dist.get(v, math.inf):
                dist[v] = dist[u] + w
                parent[v] = u
                if w:
                    queue.append(v)
                else:
                    queue.appendleft(v)
    return parent


def _leaf_sources(state: _State, root: MMCoord) -> list[MMCoord]:
    sources = set(state.sources())
    structure = state.present
    if root not in structure or root in sources:
        staying = sorted(structure - sources)
        if not staying:
            return []
        root = staying[0]
    parent = source_tree(structure, sources, root)
    has_child = set(parent.values())
    return [s for s in sorted(sources) if s in parent and s not in has_child]


def _unit_capacity_paths(state: _State, root: MMCoord) -> tuple[MoveKind, list[tuple[MMCoord, ...]]]:
    """One G1 iteration: vertex-disjoint paths from the leaf sources to the destinations (or fill targets)."""
    eligible = _leaf_sources(state, root)
    sources = set(state.sources())
    empty = state.unbuilt()
    capacity: dict[tuple[Hashable, Hashable], int] = {(SOURCE, (s, 0)): 1 for s in eligible}
    for u in sorted(state.present):
        if state.is_open(u) or u in sources:
            capacity[((u, 0), (u, 1))] = 1
            capacity.update({((u, 1), (v, 0)): 1 for v in mm_neighbours(u) if state.is_open(v)})
    kind = MoveKind.BUILD if empty else MoveKind.FILL
    if empty:
        for d in _border(state):
            for p in mm_neighbours(d):
                if p in empty:
                    capacity[((d, 1), (p, 2))] = 1
                    capacity[((p, 2), SINK)] = 1
    else:
        capacity.update({((x, 1), SINK): 1 for x in _farthest(state, _fill_candidates(state))})
    nodes = sorted({node for edge in capacity for node in edge if node not in (SOURCE, SINK)})
    _, flow = edmonds_karp(capacity, [SINK, SOURCE, *nodes], SOURCE, SINK)
    successors: dict[Hashable, list[Hashable]] = defaultdict(list)
    for (u, v), f in flow.items():  # edmonds_karp lists edges in node order
        successors[u].extend([v] * f)
    paths = []
    for s in eligible:
        if flow.get((SOURCE, (s, 0)), 0) == 0:
            continue
        node: Hashable = (s, 0)
        path = [s]
        while node != SINK:
            node = successors[node].pop(0)
            if node != SINK and node[0] != path[-1]:  # type: ignore[index]
                path.append(node[0])  # type: ignore[index]
        paths.append(tuple(path))
    return kind, paths


def _farthest(state: _State, candidates: list[MMCoord]) -> list[MMCoord]:
    """The candidates farthest from the sources through open MMs: filling them never cuts a shorter way to another."""
    dist = {s: 0 for s in state.sources()}
    queue = deque(dist)
    while queue:
        u = queue.popleft()
        for v in mm_neighbours(u):
            if state.is_open(v) and v not in dist:
                dist[v] = dist[u] + 1
                queue.append(v)
    reached = [x for x in candidates if x in dist]
    return [x for x in reached if dist[x] == max(dist[y] for y in reached)]


def plan_unit_capacity(
    initial: MMSetLike, target: MMSetLike, *, root: MMCoord = (0, 0, 0), max_iterations: int | None = None
) -> ReconfigurationPlan:
    """G1 (docs/planners.md §4.2): per iteration, only leaf sources of the source-counting BFS tree move,
    along MM-disjoint paths of a unit-node-capacity max-flow; iterations are separated by barriers.

    ``root`` is the coordination tree's root (the configured seed MM); when it is missing or a source,
    the lexicographically first MM that stays is used.
    """
    start, goal = as_mm_map(initial), as_mm_map(target)
    state = _State.start(start, goal)
    limit = max_iterations if max_iterations is not None else 2 * len(start) + 2
    round_flows: list[int] = []
    first_border = _border(state)
    for iteration in range(limit):
        if not state.sources() or not (state.unbuilt() or _fill_candidates(state)):
            break
        kind, paths = _unit_capacity_paths(state, root)
        if not paths:
            state.issues.append(f"iteration {iteration}: no leaf source reaches a destination")
            break
        round_flows.append(len(paths))
        for path in paths:
            state.record(kind, path, iteration)
    else:
        if state.sources() and (state.unbuilt() or _fill_candidates(state)):
            state.issues.append(f"stopped after {limit} iterations")
    return _finish("unit-capacity", start, state, first_border, {}, round_flows, barrier=True)
