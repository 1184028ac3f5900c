"""The light keeper: the MM traffic light of every MM, admitting units in the plan's order.

One Catom that never moves keeps it (docs/reconfiguration.md §3.1): ``LightRequest`` in,
``LightGrant`` out, ``LightRelease`` when a unit has entirely left an MM. A ``LinkClosed`` (a unit
found its hop closed by faults) makes it plan the flow again on the structure of the moment
(:class:`Replan`, docs/reconfiguration.md §6).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass

from ...messaging import ClosedReason, LightGrant, LightRelease, LightRequest, LinkClosed
from ...planner.maxflow import plan_two_stage
from ...planner.mm_graph import keeps_connected, mm_neighbours
from ...planner.plan import MoveKind, UnitMove
from ...planner.traffic_light import LightCoordinator, WaitLink
from ...sim.scaffold import MMCoord
from .plan_setup import ReconfigurationSetup


def _passing(move: UnitMove, others: Iterable[UnitMove]) -> list[tuple[int, MMCoord]]:
    """(other move, MM next to ``move``'s source on its path), for each of ``others`` whose path runs by the source."""
    near = mm_neighbours(move.source)
    return [(e.index, m) for e in others for m in e.path if m in near and m != move.source]


def _leads_to(waits_for: dict[int, set[int]], a: int, b: int) -> bool:
    """Whether move ``a`` waits for move ``b``, directly or through the moves it waits for."""
    seen, todo = {a}, [a]
    while todo:
        for n in waits_for[todo.pop()]:
            if n == b:
                return True
            if n not in seen:
                seen.add(n)
                todo.append(n)
    return False


@dataclass(frozen=True)
class Replan:
    """The flow planned again on the structure of the moment, without the MM links faults closed.

    ``stranded`` units stopped where their hop closed, their Catoms spread over the MMs they held:
    those MMs give no unit and let none through. ``flow`` is how many of the units the target still
    needs (``demand``) the sources left, and the units under way whose way on is open, can bring to
    it on what is open: a flow smaller than the demand proves the target out of reach while the
    stranded units stand where they are; so do stranded units alone (their Catoms stand off the
    target). ``free_flow`` is the same flow were every undelivered unit back on its source, none
    stranded: smaller than the demand, it proves the target out of reach of any unit-level plan on
    the open links (the faults alone close it); at least the demand, the target is out of reach only
    because stranded units cannot back out.
    """

    closed: tuple[tuple[MMCoord, MMCoord, ClosedReason], ...]
    stranded: tuple[int, ...]
    flow: int
    demand: int
    free_flow: int

    @property
    def reachable(self) -> bool:
        return not self.stranded and self.flow >= self.demand

    @property
    def proven(self) -> bool:
        """The faults alone close the target: no flow of the undelivered units, all back on their sources, delivers it."""
        return self.free_flow < self.demand


class LightKeeper:
    """The MM light of every MM, admitting units in the plan's order (a :class:`LightCoordinator` behind a gate).

    A request to enter MM ``m`` is passed to the light only when every dependency of the move for
    entering ``m`` is met (the units before it in ``m`` have left it, or built it), and no MM next
    to ``m`` is being emptied by another unit. A request for the move's own source (its unit
    starts emptying it) also waits for the plan's start dependencies, for the rest of the structure
    to stay connected without the source, until no MM next to it is held or emptied by another
    unit, and until every earlier unit whose path runs next to it has gone by. So while a unit holds
    an MM, the frames of the sources next to it stand still: the unit may pivot on them.

    A later unit whose path runs next to the source is waited for too once it has set out (and
    does not wait for this one, through the plan's dependencies): emptying the source first would
    hold it up at the MM next to it the whole time.

    An earlier unit whose path runs next to the source only at its own source, and that this move
    does not wait for through the plan, may be gone ahead of while it has not set out: of two
    sources side by side, the first to be free empties first and the other waits for it (two
    sources beside each other never empty at once). Each unit is gone ahead of once at most, so a
    source is not kept waiting by one neighbour after another. The measurements behind each rule:
    docs/reconfiguration.md §3.1.
    """

    def __init__(self, setup: ReconfigurationSetup, node_id: int) -> None:
        self.setup = setup
        self.coordinator = LightCoordinator(setup.tiling, node_id)
        plan = setup.plan
        self.structure: set[MMCoord] = set(plan.initial)
        self.left: dict[int, set[MMCoord]] = defaultdict(set)
        self.done: set[int] = set()
        self.emptying: dict[MMCoord, int] = {}  # sources whose unit has started leaving them -> that unit
        self.held: list[LightRequest] = []
        sources = [s for s in plan.moves if s.empties_source]
        # per source move, the (earlier move, MM next to the source on its path) that must be passed first
        self.passing_by: dict[int, list[tuple[int, MMCoord]]] = {}
        self.coming_by: dict[int, list[tuple[int, MMCoord]]] = {}  # ... and the later ones, once they have set out
        self.overtakable: dict[int, list[tuple[int, MMCoord]]] = {}  # earlier moves beside it that it may go ahead of, once
        beside: dict[int, list[tuple[int, MMCoord]]] = {}  # earlier moves whose own source is next to it
        for s in sources:
            earlier = _passing(s, plan.moves[: s.index])
            beside[s.index] = [(e, m) for e, m in earlier if m == plan.moves[e].source]
            self.passing_by[s.index] = [p for p in earlier if p not in beside[s.index]]
        waits_for = {m.index: {d.move for d in m.after} | {e for e, _ in self.passing_by.get(m.index, ())} for m in plan.moves}
        for s in sources:
            self.overtakable[s.index] = [(e, m) for e, m in beside[s.index] if not _leads_to(waits_for, s.index, e)]
            self.passing_by[s.index] += [p for p in beside[s.index] if p not in self.overtakable[s.index]]
            later = [e for e in plan.moves[s.index + 1 :] if not _leads_to(waits_for, e.index, s.index)]
            self.coming_by[s.index] = _passing(s, later)
            waits = self.passing_by[s.index] + self.overtakable[s.index] + self.coming_by[s.index]
            waits_for[s.index].update(e for e, _ in waits)
        self.overtaken: set[int] = set()  # moves a later one went ahead of: they are not overtaken again
        self.set_out: set[int] = set()  # units whose start was admitted
        self.filled: set[MMCoord] = {m for m, f in plan.initial.items() if f}
        self.closed: dict[tuple[MMCoord, MMCoord], ClosedReason] = {}  # MM links faults closed, as units reported them
        self.stranded: set[int] = set()  # units stopped where their hop closed
        self.replans: list[Replan] = []

    def _met(self, move: int, mm: MMCoord | None) -> bool:
        """Move ``move`` has left ``mm`` (with None: is done)."""
        return move in self.done or (mm is not None and mm in self.left[move])

    def _pending(self, unit: int, mm: MMCoord) -> list[WaitLink]:
        move = self.setup.plan.moves[unit]
        before = None if mm == move.source else mm
        waits = [
            WaitLink(unit, d.move, d.left, light=False)
            for d in move.after
            if d.before == before and not self._met(d.move, d.left)
        ]
        if before is None and move.empties_source:
            waits += [WaitLink(unit, e, m, light=False) for e, m in self.passing_by[unit] if not self._met(e, m)]
            waits += [
                WaitLink(unit, e, m, light=False) for e, m in self.coming_by[unit] if e in self.set_out and not self._met(e, m)
            ]
            waits += [
                WaitLink(unit, e, m, light=False)
                for e, m in self.overtakable[unit]
                if (e in self.set_out or e in self.overtaken) and not self._met(e, m)
            ]
        near = [n for n in (mm, *mm_neighbours(mm)) if self.emptying.get(n, unit) != unit]
        waits += [WaitLink(unit, self.emptying[n], n, light=False) for n in near]
        return waits

    def _admissible(self, msg: LightRequest) -> bool:
        mm = self.setup.tiling.coord_of(msg.target)
        move = self.setup.plan.moves[msg.unit]
        if self._pending(msg.unit, mm):
            return False
        if mm != move.source or not move.empties_source:
            return True
        light = self.coordinator.light
        return (
            light.is_green(mm)
            and keeps_connected(self.structure, mm)
            and all(light.inside(n) in (None, msg.unit) for n in mm_neighbours(mm))
        )

    def on_request(self, msg: LightRequest) -> list[LightGrant]:
        if not self._admissible(msg):
            self.held.append(msg)
            return []
        move = self.setup.plan.moves[msg.unit]
        if self.setup.tiling.coord_of(msg.target) == move.source:
            self.set_out.add(msg.unit)
            if move.empties_source:
                self.emptying[move.source] = msg.unit
                self.overtaken.update(e for e, _ in self.overtakable[msg.unit] if e not in self.set_out)
        return self.coordinator.handle(msg)

    def on_release(self, msg: LightRelease) -> list[LightGrant]:
        mm = self.setup.tiling.coord_of(msg.target)
        move = self.setup.plan.moves[msg.unit]
        grants = self.coordinator.release(msg.unit, mm)
        self.left[msg.unit].add(mm)
        if mm == move.source:
            self.filled.discard(mm)
        if mm == move.source and move.empties_source:
            self.structure.discard(mm)
            self.emptying.pop(mm, None)
        if mm == move.target:
            self.done.add(msg.unit)
            self.structure.add(mm)
            if move.kind is MoveKind.FILL:
                self.filled.add(mm)
        waiting, self.held = self.held, []
        for held in waiting:
            grants += self.on_request(held)
        return grants

    def on_link_closed(self, msg: LinkClosed) -> None:
        """Unit ``msg.unit`` stopped: it cannot cross that MM link. Plan the flow again without the closed links."""
        tiling = self.setup.tiling
        self.closed[(tiling.coord_of(msg.source), tiling.coord_of(msg.target))] = msg.reason
        self.stranded.add(msg.unit)
        self.held = [h for h in self.held if h.unit != msg.unit]
        self.replans.append(self.replan())

    def replan(self) -> Replan:
        """The flow of the units not yet delivered on the structure of the moment, without the closed links.

        The sources of stranded units (partly dismantled) and the MMs they hold give no unit and let
        none through; every other source still standing gives its units (those under way included).
        A unit under way whose source is gone delivers its target if its way on from the MMs it holds
        crosses no closed link. The free flow puts every undelivered unit back on its source instead.
        """
        plan = self.setup.plan
        light = self.coordinator.light
        spent = {m for u in self.stranded for m in light.held_by(u)}
        spent |= {plan.moves[u].source for u in self.stranded if plan.moves[u].source in self.structure}
        current = {m: m in self.filled for m in self.structure}
        target = plan.target
        demand = sum(t not in self.structure for t in target) + sum(f and t not in self.filled for t, f in target.items())
        closed = set(self.closed)
        undelivered = [u for u in range(len(plan.moves)) if u not in self.done]
        arriving = dict(current)  # ... with the targets of the units under way that will get there
        for u in undelivered:
            move = plan.moves[u]
            if u not in self.stranded and move.source not in self.structure and self._open_ahead(u, closed):
                arriving[move.target] = arriving.get(move.target, False) or move.kind is MoveKind.FILL
        found = plan_two_stage(arriving, target, closed=closed, spent=spent)
        back = dict(current)  # ... with every undelivered unit back on its source
        for u in undelivered:
            source = plan.moves[u].source
            if source not in self.structure:
                back[source] = source in back  # a second unit of the same source: it was filled
        free = plan_two_stage(back, target, closed=closed)
        links = tuple((a, b, reason) for (a, b), reason in sorted(self.closed.items()))
        return Replan(
            links,
            tuple(sorted(self.stranded)),
            demand - len(found.unbuilt) - len(found.unfilled),
            demand,
            demand - len(free.unbuilt) - len(free.unfilled),
        )

    def _open_ahead(self, unit: int, closed: set[tuple[MMCoord, MMCoord]]) -> bool:
        """Unit ``unit``'s path on from the farthest MM it holds (its source if none) crosses no closed link."""
        path = self.setup.plan.moves[unit].path
        held = self.coordinator.light.held_by(unit)
        here = max((path.index(m) for m in held if m in path), default=0)
        return not any(link in closed for link in zip(path[here:], path[here + 1 :], strict=False))

    @property
    def unreachable(self) -> bool:
        """The last re-plan proved the target out of reach."""
        return bool(self.replans) and not self.replans[-1].reachable

    def wait_links(self) -> list[WaitLink]:
        """Who waits for whom at MM level: queued at a red light, or held back by a plan dependency."""
        links = self.coordinator.light.wait_links()
        for msg in self.held:
            links += self._pending(msg.unit, self.setup.tiling.coord_of(msg.target))
        return links
