"""The flows of the max-flow planners: Edmonds-Karp, the spread flow, the goal cover and the global flow.

Both planners of :mod:`.maxflow` use scipy's Edmonds-Karp with nodes numbered "super nodes
first, then MMs in lexicographic (X, Y, Z) order", which is the neighbour order of the original
code's ``std::map`` and makes ties deterministic. G3's global flow is by default
:func:`spread_flow`'s instead: a maximum flow of the same capacities, of the fewest MM hops in
all, that counts the queue at each MM (units cross an MM one at a time), because Edmonds-Karp's
shortest augmenting paths may send many units through one MM while a parallel way of the same
length stays unused (docs/reconfiguration.md §1). The networks: docs/planners.md §4.
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict, deque
from collections.abc import Hashable, Iterable, Mapping, Sequence, Set
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_array
from scipy.sparse.csgraph import maximum_flow

from ..sim.scaffold import MMCoord
from ._graph import find_cycle
from .mm_graph import mm_neighbours

SOURCE = "super-source"
SINK = "super-sink"


def edmonds_karp(
    capacity: Mapping[tuple[Hashable, Hashable], int], order: Sequence[Hashable], source: Hashable, sink: Hashable
) -> tuple[int, dict[tuple[Hashable, Hashable], int]]:
    """Maximum flow by Edmonds-Karp; the breadth-first search scans neighbours in ``order``.

    Returns the flow value and the positive net flow of each edge (opposite flows cancel out).
    """
    index = {node: k for k, node in enumerate(order)}
    edges = [(index[u], index[v], c) for (u, v), c in capacity.items() if c > 0]
    n = len(order)
    rows, cols, data = (np.array(column, dtype=np.int32) for column in zip(*edges, strict=True)) if edges else ([], [], [])
    graph = csr_array((data, (rows, cols)), shape=(n, n), dtype=np.int32)
    result = maximum_flow(graph, index[source], index[sink], method="edmonds_karp")
    flow = result.flow.tocoo()
    positive = {(order[i], order[j]): int(f) for i, j, f in zip(flow.row, flow.col, flow.data, strict=True) if f > 0}
    return int(result.flow_value), positive


def spread_flow(
    capacity: Mapping[tuple[Hashable, Hashable], int], order: Sequence[Hashable], source: Hashable, sink: Hashable
) -> tuple[int, dict[tuple[Hashable, Hashable], int]]:
    """A maximum flow that spreads the units over the nodes, for units that cross a node one at a time.

    Of all maximum flows, one with the fewest edges between nodes in all (edges out of ``source``
    and into ``sink`` are free), and of those, one where the units wait least: a unit that crosses a
    node k units cross before it waits k crossings. Edmonds-Karp's flow is built of shortest
    augmenting paths, but can send every unit through the same node while a parallel way of the
    same length stays unused (and is not always shortest in all).

    Successive shortest augmenting paths, one unit at a time, under the cost "edges times more than
    all the waits could add up to, plus waits"; each found by Bellman-Ford (the residual graph has
    negative arcs) in passes over the arcs in ``order``, so ties are deterministic. Returns the
    flow value and the positive net flow of each edge, like :func:`edmonds_karp`.
    """
    index = {node: k for k, node in enumerate(order)}
    edges = sorted((e for e, c in capacity.items() if c > 0), key=lambda e: (index[e[0]], index[e[1]]))
    nodes = [x for x in order if x not in (source, sink)]
    supply = sum(c for (u, _), c in capacity.items() if u == source)
    edge_cost = 1 + len(nodes) * supply * supply  # more than the waits of any flow add up to
    flow: Counter[Hashable] = Counter()  # units over each edge
    crossed: Counter[Hashable] = Counter()  # units through each node
    # a node x is split in two: (x, False) where units arrive, (x, True) where they leave
    Arc = tuple[tuple[Hashable, bool], tuple[Hashable, bool], int, Counter[Hashable], Hashable, int]

    def residual() -> Iterable[Arc]:
        """Every residual arc, crossings first: tail, head, cost, and the counter entry it moves by +1 or -1."""
        for x in nodes:
            yield (x, False), (x, True), crossed[x], crossed, x, 1
            if crossed[x]:
                yield (x, True), (x, False), 1 - crossed[x], crossed, x, -1
        for u, v in edges:
            cost = 0 if u == source or v == sink else edge_cost
            if flow[(u, v)] < capacity[(u, v)]:
                yield (u, True), (v, False), cost, flow, (u, v), 1
            if flow[(u, v)]:
                yield (v, False), (u, True), -cost, flow, (u, v), -1

    start, end = (source, True), (sink, False)
    value = 0
    while True:
        distance = {start: 0}
        via: dict[tuple[Hashable, bool], tuple[tuple[Hashable, bool], Counter[Hashable], Hashable, int]] = {}
        changed = True
        while changed:
            changed = False
            for tail, head, cost, counter, key, sign in residual():
                if tail in distance and distance[tail] + cost < distance.get(head, math.inf):
                    distance[head] = distance[tail] + cost
                    via[head] = (tail, counter, key, sign)
                    changed = True
        if end not in distance:
            return value, {e: f for e, f in flow.items() if f > 0}  # type: ignore[misc]
        node = end
        while node != start:
            node, counter, key, sign = via[node]
            counter[key] += sign
        value += 1


def cancel_cycles(flow: Mapping[tuple[MMCoord, MMCoord], int]) -> dict[tuple[MMCoord, MMCoord], int]:
    """The same flow without circulations: units can only follow a flow that has no directed cycle."""
    remaining = {edge: f for edge, f in flow.items() if f > 0}
    while True:
        successors: dict[MMCoord, list[MMCoord]] = defaultdict(list)
        for u, v in sorted(remaining):
            successors[u].append(v)
        cycle = find_cycle(successors)
        if cycle is None:
            return remaining
        edges = list(zip(cycle, cycle[1:], strict=False))
        delta = min(remaining[e] for e in edges)
        for e in edges:
            remaining[e] -= delta
            if not remaining[e]:
                del remaining[e]


# --- stage A: goal cover ------------------------------------------------------------------------------


@dataclass(frozen=True)
class GoalCover:
    """Stage A, the goal cover, for one connected goal region: border MMs plus the empty target positions they reach.

    Its network and capacities: docs/planners.md §4.1 step 1.
    """

    border: tuple[MMCoord, ...]
    positions: tuple[MMCoord, ...]
    entry_capacity: int  # e = max(1, ceil((N - B) / B))
    entry_flow: dict[MMCoord, int]  # units each border MM must receive
    flow: dict[tuple[MMCoord, MMCoord], int]  # units over each goal edge, circulation-free


def goal_cover(
    border: Iterable[MMCoord], positions: Iterable[MMCoord], closed: Set[tuple[MMCoord, MMCoord]] = frozenset()
) -> list[GoalCover]:
    """Solve the goal cover of every region reached from ``border`` through border MMs and ``positions``.

    Every border MM of a region solves the same problem in the original, so one solve per region.
    ``closed`` MM links (faults) carry no unit.
    """
    borders, empties = set(border), set(positions)
    nodes = borders | empties
    covers: list[GoalCover] = []
    seen: set[MMCoord] = set()
    for start in sorted(borders):
        if start in seen:
            continue
        region = {start}
        queue = deque([start])
        while queue:
            for n in mm_neighbours(queue.popleft()):
                if n in nodes and n not in region:
                    region.add(n)
                    queue.append(n)
        seen |= region
        n_nodes, n_border = len(region), len(region & borders)
        e = max(1, math.ceil((n_nodes - n_border) / n_border))
        capacity: dict[tuple[Hashable, Hashable], int] = {}
        for m in sorted(region):
            capacity[(SOURCE, m) if m in borders else (m, SINK)] = e if m in borders else 1
            capacity.update({(m, n): n_nodes for n in mm_neighbours(m) if n in region and (m, n) not in closed})
        _, flow = edmonds_karp(capacity, [SINK, SOURCE, *sorted(region)], SOURCE, SINK)
        in_region = sorted(region & borders)
        covers.append(
            GoalCover(
                tuple(in_region),
                tuple(sorted(region - borders)),
                e,
                {b: flow.get((SOURCE, b), 0) for b in in_region},
                cancel_cycles({(u, v): f for (u, v), f in flow.items() if u != SOURCE and v != SINK}),  # type: ignore[misc]
            )
        )
    return covers


# --- stage B: global flow -----------------------------------------------------------------------------


@dataclass(frozen=True)
class GlobalFlow:
    """Stage B, the global flow: units from the sources to the border MMs through the existing structure.

    Its network and capacities: docs/planners.md §4.1 step 2.
    """

    value: int
    source_flow: dict[MMCoord, int]  # units leaving each source
    sink_flow: dict[MMCoord, int]  # units each border MM receives
    flow: dict[tuple[MMCoord, MMCoord], int]  # units over each MM edge, circulation-free


def global_flow(
    structure: Set[MMCoord],
    supply: Mapping[MMCoord, int],
    entry_flow: Mapping[MMCoord, int],
    closed: Set[MMCoord] = frozenset(),
    spread: bool = True,
    links: Set[tuple[MMCoord, MMCoord]] = frozenset(),
) -> GlobalFlow:
    """The global flow with the capacities of docs/planners.md §4.1 step 2 (n = number of MMs).

    s* -> source: its units; source -> any adjacent MM: n; between MMs that are neither source nor
    border: n both ways; any MM -> adjacent border MM: n; border -> t*: its entry flow. ``closed``
    MMs (filled pores) are never entered, closed ``links`` (faults) never crossed. With ``spread`` the
    maximum flow is :func:`spread_flow`'s (units one at a time per MM, so queues count), else
    Edmonds-Karp's as in the original.
    """
    n = len(structure)
    border = set(entry_flow)
    plain = structure - set(supply) - border
    capacity: dict[tuple[Hashable, Hashable], int] = {(SOURCE, s): k for s, k in supply.items()}
    for u in sorted(structure):
        sends = u in supply or u not in closed
        for v in mm_neighbours(u):
            if not sends or v not in structure or v in closed or (u, v) in links:
                continue
            if u in supply or v in border or (u in plain and v in plain):
                capacity[(u, v)] = n
    capacity.update({(b, SINK): k for b, k in entry_flow.items()})
    solve = spread_flow if spread else edmonds_karp
    value, flow = solve(capacity, [SINK, SOURCE, *sorted(structure)], SOURCE, SINK)
    return GlobalFlow(
        value,
        {s: flow.get((SOURCE, s), 0) for s in sorted(supply)},
        {b: flow.get((b, SINK), 0) for b in sorted(border)},
        cancel_cycles({(u, v): f for (u, v), f in flow.items() if u != SOURCE and v != SINK}),  # type: ignore[misc]
    )
