"""The unit leader: walks its unit along its MM path, hop by hop, telling each Catom its next cell.

The first Catom of each unit leads it (docs/reconfiguration.md §3.2). For each hop whose lights are
green it searches a stream plan on the occupancy it knows (:mod:`.knowledge`) (:mod:`catomnav.planner.placement_search`:
bridges, a dismantle order, a build order), tells each Catom its next cell (an :class:`Order`, sent
as ``Coordinate``) and hears when it got there (``CoordinateBack``).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field, replace

from ...planner.placement_search import Lookahead, PlanCache
from ...planner.reachability import leaving_order, rule_window
from ...planner.stream_checks import Check, Upstream
from ...planner.stream_task import StreamPlan, StreamTask
from ...sim.lattice import Cell
from ...sim.motion_rules import EMPTY, motion_rules
from ...sim.scaffold import MMCoord
from ...sim.world import StateArray
from .knowledge import Knowledge
from .plan_setup import ReconfigurationSetup
from .step import Placement, Segment, Step, borrowed, placements


@dataclass(frozen=True)
class Order:
    """Tell ``catom`` to go to ``cell`` (step ``step``)."""

    catom: int
    step: Step
    cell: Cell


@dataclass(frozen=True)
class LightCall:
    """Ask for (or, with ``release``, give back) the light of ``mm``."""

    mm: MMCoord
    release: bool = False


@dataclass(frozen=True)
class ClosedLink:
    """Tell the keeper that the unit cannot cross from ``source`` into ``target`` (it stops where it is)."""

    source: MMCoord
    target: MMCoord


Action = Order | LightCall | ClosedLink


@dataclass
class Hop:
    """One segment of a unit's path, ``path[a]`` to ``path[b]`` (a single hop unless merged), and how far it got.

    The leader's record of the segment (``UnitLeader.hops``): its plan once found, the placement in
    use, which Catoms are on their way, parked, or through.
    """

    a: int
    b: int
    task: StreamTask
    placements: tuple[Placement, ...] = (Placement(),)  # the placements to try, in order (see UnitLeader)
    tried: int = 0  # ... the one of them in use
    from_pore: bool = False  # the segment before parked the unit on this one's first MM
    plan: StreamPlan | None = None
    queue: list[int] = field(default_factory=list)  # Catoms at the entry, in order of arrival
    started: int = 0  # Catoms given their order of this segment
    passed: int = 0  # non-bridge Catoms that reached the demand
    parked: dict[Cell, int] = field(default_factory=dict)  # bridge cell -> Catom parked there
    unwound: int = 0  # bridges told to leave
    done: int = 0  # Catoms that reached the demand (exit or final cell)
    flying: set[int] = field(default_factory=set)  # slots of the Catoms of this segment on their way
    unclear: set[int] = field(default_factory=set)  # ... of those, the ones not yet two motions from the entry (or pore cell)
    holding: list[tuple[int, int]] = field(default_factory=list)  # (Catom, slot) told to hold short of the exit
    failed: int = -1  # knowledge version at which the last search failed
    backoff: int = 1  # versions to wait before searching again (doubles on each failure)

    @property
    def n_bridges(self) -> int:
        return 0 if self.plan is None else len(self.plan.bridges)

    @property
    def through(self) -> bool:
        """Every Catom that is not a bridge has reached the demand, and every bridge is parked."""
        return self.passed == self.task.count - self.n_bridges and len(self.parked) == self.n_bridges

    @property
    def finished(self) -> bool:
        return self.done == self.task.count

    @property
    def clear(self) -> bool:
        """The entry is free for the next Catom to come: no Catom of this segment is near it on its way out."""
        return not self.unclear

    def may_follow(self, in_flight: int) -> bool:
        """Whether the next Catom may start behind those on their way (it then holds short of the exit).

        Only Catoms going to the exit follow each other, at most ``in_flight`` at once, each starting
        once the one before is clear of the entry, or of the pore cell it left. Catoms leaving the
        source's frame go one at a time as far as the exit, the next setting out once the one before
        is there: the plan checked that the frame holds with them gone in that order (one leaving
        while the one before was still on its way closed that way on every small scenario). Bridges
        and builders go one at a time, as their plan was checked.
        """
        task = self.task
        if task.exit is None or not self.n_bridges <= self.started < task.count:
            return False
        if task.entry is None and not self.from_pore:
            return not self.flying
        return len(self.flying) < in_flight and not self.unclear and all(f >= self.n_bridges for f in self.flying)

    @property
    def segment(self) -> Segment:
        """The segment as a step names it: its hops, whether it starts from a pore, and the placement in use."""
        return Segment(self.a, self.b, self.from_pore, self.placements[self.tried])

    def step(self, slot: int, hold: bool = False) -> Step:
        return Step(self.segment, slot, hold=hold)


class UnitLeader:
    """Walks unit ``index`` along its MM path, segment by segment; every method returns the actions to take.

    Catoms stream through each hop one after the other, the first ones parking as bridges when the
    plan says so; those that go to the exit from its entry or from a pore follow each other two at
    a time, the second setting out once the first is clear of the entry (pore cell) and holding two
    motions short of the exit until the first has been taken on and is clear of it (the plan was
    checked for one at a time; the hold keeps the exit's neighbourhood as that check saw it); those
    leaving the source frame set out, held, once the one before is at the exit. When a hop finds no such
    plan (typically: its bridges and those of the next hop cannot stand together while Catoms still
    come through), it tries its other :func:`placements` in turn: borrowing the free MMs beside it
    (rooms, under their lights), or parking the unit on the filling cells of the next MM and making
    the next hop from there once all ten are in.
    Lights are asked for one at a time, in path order (a grant always answers the one request
    out): the first hop's at the start, the next hop's once a hop has its plan.
    """

    def __init__(self, setup: ReconfigurationSetup, index: int, knowledge: Knowledge, cache: PlanCache) -> None:
        self.setup = setup
        self.index = index
        self.unit = setup.units[index]
        self.path = self.unit.move.path
        self.knowledge = knowledge
        self.cache = cache
        n = setup.n_hops(index)
        self.hops = [
            Hop(
                h,
                h + 1,
                setup.task(index, Segment(h, h + 1)),
                placements=placements(len(setup.rooms(index, h, h + 1)), h + 1 < n),
            )
            for h in range(n)
        ]
        self.granted: set[MMCoord] = set()
        self.asked: MMCoord | None = None  # the request out
        self.to_ask: list[MMCoord] = []
        self.settled: dict[int, Cell] = {}  # members standing still where the plan put them (bridges, final cells)
        self.finished = False
        self.closed: tuple[MMCoord, MMCoord] | None = None  # the MM link a Catom found closed: the unit stopped there

    def _request(self, mms: tuple[MMCoord, ...]) -> list[Action]:
        for mm in mms:
            if mm not in self.granted and mm != self.asked and mm not in self.to_ask:
                self.to_ask.append(mm)
        return self._next_request()

    def _next_request(self) -> list[Action]:
        if self.asked is not None or not self.to_ask:
            return []
        self.asked = self.to_ask.pop(0)
        return [LightCall(self.asked)]

    @property
    def started(self) -> bool:
        return self.asked is not None or bool(self.granted)

    def start(self) -> list[Action]:
        return self._request(self.path[:2])

    def on_grant(self) -> list[Action]:
        """The request out was granted."""
        assert self.asked is not None
        self.granted.add(self.asked)
        self.asked = None
        return self._next_request() + self.advance()

    @property
    def waiting_for_plan(self) -> bool:
        """A segment could start but no plan was found yet: worth trying again once the occupancy changed."""
        return self.closed is None and any(hop.plan is None and self._ready(i) for i, hop in enumerate(self.hops))

    def on_hop_blocked(self, step: Step) -> list[Action]:
        """A Catom of the unit found the hop of ``step`` closed: the unit stops, and the keeper hears which MM link.

        The Catom's own rule bounds the wait (``tuning.closed_looks``); the first report is enough.
        """
        if self.closed is not None or self.finished:
            return []
        self.closed = (self.path[step.segment.a], self.path[step.segment.b])
        return [ClosedLink(*self.closed)]

    def _ready(self, i: int) -> bool:
        hop = self.hops[i]
        lights = all(m in self.granted for m in self._lights(i))
        if hop.from_pore:
            return lights and self.hops[i - 1].finished
        return lights and (hop.a == 0 or bool(hop.queue))

    def _plan(self, i: int) -> StreamPlan | None:
        """Search segment ``i``'s plan on the occupancy the leader knows, the unit's moving Catoms taken out."""
        hop, knows = self.hops[i], self.knowledge
        if hop.failed >= 0 and knows.version < hop.failed + hop.backoff:
            return None
        states = knows.states.copy()
        for cell in self._on_their_way():
            states.set(cell, EMPTY)
        no_pivot = self.setup.transient(knows.cell_of, self.index, self.granted)
        upstream = None
        before = self.hops[i - 1] if i else None
        if before is not None and before.plan is not None and not before.finished:
            parked = before.plan.unwind[before.unwound :]
            for cell in parked:
                states.set(cell, EMPTY)  # the check puts them back where they matter
            passing = before.passed < before.task.count - before.n_bridges
            waiting = before.plan.sources[before.started :]
            upstream = Upstream(before.task, parked, passing, hop.task, self.setup.rule, no_pivot, waiting)
        check: Check | None = upstream
        if i + 1 < len(self.hops) and hop.task.exit is not None:
            after = self.hops[i + 1]
            ahead = self.setup.transient(knows.cell_of, self.index, self.granted | set(self.path[after.a : after.b + 1]))
            check = Lookahead(hop.task, after.task, upstream, self.setup.rule, no_pivot=ahead, limits=self.cache.limits)
        found = self.cache.plan(states, hop.task, check, no_pivot, self._built_beside(i, states))
        if found is None:
            hop.backoff = 1 if hop.failed < 0 else min(2 * hop.backoff, self.setup.tuning.max_backoff)
            hop.failed = knows.version
        return found

    def _built_beside(self, i: int, states: StateArray) -> frozenset[Cell]:
        """Empty final cells of other units near segment ``i``, outside the MMs it holds: they may fill while it stands."""
        window = rule_window(self.hops[i].task.region, motion_rules(self.setup.rule))
        lights = set(self._lights(i))
        return frozenset(
            c
            for unit, finals in enumerate(self.setup.finals)
            if unit != self.index and self.setup.plan.moves[unit].target not in lights
            for c in finals
            if c in window and states.get(c) == EMPTY
        )

    def _on_their_way(self) -> list[Cell]:
        """The cells of the unit's Catoms that are not standing where the plan put them."""
        cells = (self.knowledge.cell_of(m) for m in self.unit.members if m not in self.settled)
        return [c for c in cells if c is not None]

    def _rooms(self, i: int) -> tuple[MMCoord, ...]:
        """The rooms segment ``i`` borrows."""
        hop = self.hops[i]
        return borrowed(hop.segment.placement, self.setup.rooms(self.index, hop.a, hop.b))

    def _lights(self, i: int) -> tuple[MMCoord, ...]:
        """The MMs segment ``i`` needs the light of: those it crosses, and the rooms it borrows."""
        hop = self.hops[i]
        return self.path[hop.a : hop.b + 1] + self._rooms(i)

    def _fall_back(self, i: int) -> list[Action] | None:
        """Segment ``i`` found no plan: move on to its next placement, or None to search the same one again later.

        The last placement is searched again and again, ever less often; once its wait has grown to
        the longest (``tuning.max_backoff``) and it still has no plan, the segment starts over from the first:
        what closed the others (another unit's Catoms passing by) may have gone meanwhile.
        """
        hop = self.hops[i]
        last = hop.tried + 1 >= len(hop.placements)
        if last and (hop.failed < self.knowledge.version or hop.backoff < self.setup.tuning.max_backoff):
            return None
        before = self._rooms(i)
        hop.tried = 0 if last else hop.tried + 1
        self._retask(hop)
        after = self.hops[i + 1] if i + 1 < len(self.hops) else None
        parked = hop.segment.placement.to_pore
        if after is not None and after.from_pore != parked:
            after.from_pore = parked
            self._retask(after)
        now = self._rooms(i)
        return self._give_back(i, [m for m in before if m not in now]) + self._request(now)

    def _retask(self, hop: Hop) -> None:
        hop.task = self.setup.task(self.index, hop.segment)
        hop.failed, hop.backoff = -1, 1

    def _give_back(self, i: int, rooms: Iterable[MMCoord]) -> list[Action]:
        """Segment ``i`` is done with ``rooms``: release their lights, but those another segment still borrows."""
        others = {m for k, hop in enumerate(self.hops) if k != i and not hop.finished for m in self._lights(k)}
        released = [m for m in rooms if m in self.granted and m not in others]
        self.granted.difference_update(released)
        return [LightCall(m, release=True) for m in released]

    def advance(self) -> list[Action]:
        """Start what can start: plans of segments whose lights are green, then the next Catom of every idle segment."""
        actions: list[Action] = []
        if self.closed is not None:
            return actions
        i = 0
        while i < len(self.hops):
            hop = self.hops[i]
            if hop.plan is None and self._ready(i):
                hop.plan = self._plan(i)
                fallen = self._fall_back(i) if hop.plan is None else None
                if fallen is not None:
                    actions += fallen
                    continue
                if hop.plan is not None and i + 1 < len(self.hops):
                    after = self.hops[i + 1]
                    actions += self._request(self.path[after.a : after.b + 1])
            after = self.hops[i + 1] if i + 1 < len(self.hops) else None
            exit_taken = after is not None and (bool(after.queue) or not after.clear)
            if hop.plan is not None:
                actions += self._release_holding(i, exit_taken)
                can_start = hop.started < hop.task.count and (bool(hop.task.sources) or bool(hop.queue))
                if can_start and (hop.flying or exit_taken) and hop.may_follow(self.setup.tuning.in_flight):
                    actions.append(self._order_start(i, hold=True))
                elif not hop.flying and not exit_taken:  # alone, towards a free exit
                    if can_start:
                        actions.append(self._order_start(i))
                    elif hop.through and hop.unwound < hop.n_bridges:
                        actions.append(self._order_unwind(i))
            i += 1
        return actions

    def _release_holding(self, i: int, exit_taken: bool) -> list[Action]:
        """Let the first Catom holding short of segment ``i``'s exit go on, once every one before it is there and gone."""
        hop = self.hops[i]
        if not hop.holding or exit_taken or min(hop.flying) != hop.holding[0][1]:
            return []
        catom, slot = hop.holding.pop(0)
        return [Order(catom, hop.step(slot), hop.plan.goal_of(slot, hop.task))]  # type: ignore[union-attr]

    def _order_start(self, i: int, hold: bool = False) -> Order:
        """The order of the next Catom to start segment ``i``: the next source cell of the plan, or the next arrival.

        With ``hold``, it stops two motions short of the exit until it is told again (``_release_holding``).
        """
        hop = self.hops[i]
        assert hop.plan is not None
        slot = hop.started
        hop.started += 1
        hop.flying.add(slot)
        if not hop.task.sources or hop.from_pore:
            hop.unclear.add(slot)
        if hop.a == 0:
            catom = self.unit.members[self.unit.cells.index(hop.plan.sources[slot])]
        elif hop.task.sources:
            catom = next(m for m, c in self.settled.items() if c == hop.plan.sources[slot])
            del self.settled[catom]
        else:
            catom = hop.queue.pop(0)
        if hold:
            hop.holding.append((catom, slot))
        return Order(catom, hop.step(slot, hold), hop.plan.goal_of(slot, hop.task))

    def _order_unwind(self, i: int) -> Order:
        hop = self.hops[i]
        assert hop.plan is not None
        hop.plan = self._unwind_order(i)
        bridge = hop.plan.unwind[hop.unwound]
        catom = hop.parked[bridge]
        del self.settled[catom]
        hop.flying.add(hop.task.count + hop.unwound)
        order = Order(catom, hop.step(hop.task.count + hop.unwound), hop.plan.unwind_goal(bridge, hop.task))
        hop.unwound += 1
        return order

    def _unwind_order(self, i: int) -> StreamPlan:
        """Segment ``i``'s plan, its standing bridges in an order in which each still gets to the exit, as things are now.

        The plan's order was checked when the segment started; the occupancy around it changes
        meanwhile (other units build MMs beside it), and an order that worked then can leave a
        bridge with no way out. The plan's order is kept while it works, or if none does.
        The unit's own Catoms on their way are no pivots, as other units' are: they may be gone by
        the time a bridge passes them.
        """
        hop = self.hops[i]
        plan, task = hop.plan, hop.task
        assert plan is not None
        standing = plan.unwind[hop.unwound :]
        if task.exit is None or len(standing) < 2:
            return plan
        knows = self.knowledge
        no_pivot = self.setup.transient(knows.cell_of, self.index, self.granted) | frozenset(self._on_their_way())
        order = leaving_order(knows.states, motion_rules(self.setup.rule), standing, task.exit, task.region, no_pivot)
        return plan if order is None else replace(plan, unwind=plan.unwind[: hop.unwound] + order)

    def on_reached(self, catom: int, step: Step) -> list[Action]:
        """``catom`` is where ``step`` sent it (or, with ``step.clear``, two motions away from the entry)."""
        slot = step.slot
        i = next(k for k, hop in enumerate(self.hops) if (hop.a, hop.b) == (step.segment.a, step.segment.b))
        hop = self.hops[i]
        plan, task = hop.plan, hop.task
        assert plan is not None
        if step.clear:
            hop.unclear.discard(slot)
            return self.advance()
        hop.flying.discard(slot)
        hop.unclear.discard(slot)
        actions: list[Action] = []
        if slot < hop.n_bridges:
            hop.parked[plan.bridges[slot]] = catom
            self.settled[catom] = plan.bridges[slot]
        elif slot < task.count:
            hop.passed += 1
            actions += self._demand_reached(i, catom, plan.goal_of(slot, task))
        else:
            actions += self._demand_reached(i, catom, plan.unwind_goal(plan.unwind[slot - task.count], task))
        return actions + self.advance()

    def _demand_reached(self, i: int, catom: int, goal: Cell) -> list[Action]:
        hop = self.hops[i]
        hop.done += 1
        actions: list[Action] = []
        if goal == hop.task.exit:
            self.hops[i + 1].queue.append(catom)
        else:
            self.settled[catom] = goal
        if hop.finished:
            last = i == len(self.hops) - 1
            actions += [LightCall(m, release=True) for m in self.path[hop.a : hop.b + last]]
            actions += self._give_back(i, self._rooms(i))
            self.finished = last
        return actions

    def waiting(self) -> list[str]:
        """What this unit waits for, in words (for a deadlock report)."""
        if self.finished:
            return []
        if self.closed is not None:
            return [f"unit {self.index} stopped: its hop {self.closed[0]} -> {self.closed[1]} is closed"]
        if self.asked is not None:
            return [f"unit {self.index} waits for the light of MM {self.asked}"]
        out = []
        for i, hop in enumerate(self.hops):
            where = f"unit {self.index} {self.path[hop.a]} -> {self.path[hop.b]}"
            if hop.plan is None and self._ready(i):
                out.append(f"{where}: no placement found")
            elif hop.plan is not None and hop.done < hop.task.count:
                bridges = len(hop.parked) - hop.unwound
                out.append(f"{where}: {hop.done}/{hop.task.count} through, {bridges} bridge(s) parked")
        return out
