"""The moving Catom's legs: the way to the cell of one order, and the rules it walks it by.

A Catom told to go somewhere starts a :class:`Leg`: the goal, the region it may use, and what it
must watch for. :class:`LegWalker` decides its motions on the occupancy it knows (:mod:`.knowledge`): the next A*
motion, the motions on a shortest way (what the policy chooses among), whether to hold, to make
room for a unit-mate, or to give way to another unit (docs/reconfiguration.md §3.3).
"""

from __future__ import annotations

import math
from contextlib import AbstractContextManager
from dataclasses import dataclass, field

from ...planner.reachability import ReachMemo, shortest_path
from ...sim.faults import NO_FAULTS
from ...sim.lattice import Cell, neighbours, second_ring, world_position
from ...sim.motion_rules import EMPTY, OCCUPIED, MotionRules
from ...sim.world import Motion, feasible_motions
from .knowledge import Knowledge
from .plan_setup import ReconfigurationSetup
from .step import Step


def _distance(a: Cell, b: Cell) -> float:
    return math.dist(world_position(a, 1.0), world_position(b, 1.0))


@dataclass
class Leg:
    """The way to the cell of one order."""

    step: Step
    goal: Cell
    region: frozenset[Cell]
    refill: Cell | None = None  # the entry left behind, where the next Catom of the unit will arrive
    clear_of: Cell | None = None  # the entry or pore cell to get two motions away from before the next Catom sets out
    cleared: bool = True  # told the leader it is clear of ``clear_of`` (or need not)
    blocked: set[tuple[Cell, Cell]] = field(default_factory=set)  # motions a broken connector forbids (the world said so)
    path: list[Cell] | None = None
    tried: int = -1  # knowledge version of the last failed path search
    policy: bool = False  # the policy drives this leg (until it fails)
    trail: list[Cell] = field(default_factory=list)  # cells of this leg so far, the current one last
    stuck: int = 0  # rounds in a row without a way
    held: bool = False  # hold two motions short of the goal until the leader says go on
    pause: int = 0  # rounds to stay put after giving way
    fills: frozenset[Cell] = frozenset()  # the unit's final cells in the region, which unit-mates fill meanwhile
    held_for: int = 0  # times it has looked while holding since it last made room (again when messages come mid-round)
    faulted: int = 0  # motions the world refused it for a fault in this leg
    since_fault: int = 0  # looks since the first of them (not held), without reaching the goal

    @classmethod
    def start(cls, setup: ReconfigurationSetup, unit: int, step: Step, here: Cell, goal: Cell) -> Leg:
        """The leg of unit ``unit``'s Catom in ``here`` told ``step`` (without its ``hold``, which sets :attr:`held`)."""
        task = setup.task(unit, step.segment)
        slot = step.slot
        at_entry = task.entry is not None and here == task.entry and slot < task.count
        followed = at_entry and slot < task.count - 1
        refill = task.entry if followed else None
        from_pore = step.segment.from_pore and slot < task.count
        clear_of = task.entry if at_entry else here if from_pore else None
        fills = frozenset() if goal in setup.finals[unit] else setup.finals[unit] & task.region
        return cls(
            Step(step.segment, slot),
            goal,
            task.region,
            refill,
            clear_of,
            clear_of is None,
            trail=[here],
            held=step.hold,
            fills=fills,
        )

    def moved(self, cell: Cell) -> None:
        """The Catom got to ``cell``: it is on its trail, and the Catom is no longer stuck."""
        self.trail.append(cell)
        self.stuck = 0

    def readings(self) -> tuple[frozenset[Cell], ...]:
        """The cells to read as filled when looking for a way: the unit's final cells first, then none."""
        return (self.fills, frozenset()) if self.fills else (frozenset(),)


class LegWalker:
    """How Catom ``node_id`` of unit ``unit`` walks its legs, on the occupancy it knows.

    It keeps what it has seen of its unit-mates' motions (who moved lately), which the holding
    rule reads; everything else it reads afresh from its knowledge.
    """

    def __init__(
        self, setup: ReconfigurationSetup, node_id: int, unit: int, knowledge: Knowledge, rules: MotionRules, memo: ReachMemo
    ) -> None:
        self.setup = setup
        self.node_id = node_id
        self.unit = unit
        self.knowledge = knowledge
        self.rules = rules
        self.memo = memo
        self.tuning = setup.tuning
        self.seen: dict[int, tuple[Cell, int]] = {}  # unit-mate -> where it was last seen, and when it got there
        self._watched: tuple[int, Step, list[Cell]] | None = None  # (knowledge version, leg step, movers) last looked up

    def motions(self, here: Cell) -> list[Motion]:
        """The motions the rules allow from ``here`` on the occupancy it knows."""
        return feasible_motions(self.knowledge.states, self.rules, self.node_id, here, NO_FAULTS)

    def holding(self, leg: Leg, here: Cell) -> bool:
        """Held, and standing within ``hold_from_exit`` of the goal or ``hold_from_mates`` of a unit-mate on its way.

        A follower keeps its distance to the Catoms ahead of it (else, on a narrow way, it can take
        the cell the one ahead needs) and to the exit, which the one ahead leaves. It waits one shell
        nearer the exit than the mates, so that once let go it has a motion less to make; where that
        still brings it in the way of the one ahead, it makes room (:meth:`make_room`).
        """
        if not leg.held:
            return False
        if _distance(here, leg.goal) < self.tuning.hold_from_exit:
            return True
        return any(_distance(here, c) < self.tuning.hold_from_mates for c in self.movers(leg))

    def make_room(self, leg: Leg, here: Cell) -> Motion | None:
        """Held a while beside a unit-mate nearer the goal that it walls in or alone holds on: the motion that frees it.

        A held Catom waits for the one ahead of it to reach the goal, so standing where that one has
        no motion, or cannot leave without cutting this Catom off the structure, is a deadlock.
        Keeping away from unit-mates on their way does not rule it out: two Catoms decide on the
        same occupancy and move in the same round, and the one ahead may have stood still too
        long to count as on its way.
        """
        leg.held_for += 1
        if leg.held_for < self.tuning.make_room_after:
            return None
        knows, states, rules = self.knowledge, self.knowledge.states, self.rules
        mine = _distance(here, leg.goal)
        contacts = [c for c in neighbours(here) if knows.module_at(c) is not None]
        ahead = []
        for cell in (*neighbours(here), *second_ring(here)):
            mate = knows.module_at(cell)
            if mate is None or cell not in leg.region or cell in leg.fills or self.setup.unit_of.get(mate) != self.unit:
                continue
            if _distance(cell, leg.goal) < mine and (
                contacts == [cell] or not feasible_motions(states, rules, mate, cell, NO_FAULTS)
            ):
                ahead.append((mate, cell))
        if not ahead:
            return None
        back = leg.trail[-2] if len(leg.trail) > 1 else None
        freed = {cell for _, cell in ahead}
        moves = self.steps_aside(leg, here)
        for move in sorted(moves, key=lambda m: (m.target != back, -_distance(m.target, leg.goal))):
            with states.reading(empty=[here], occupied=[move.target]):
                held_on = any(states.get(c) == OCCUPIED and c not in freed for c in neighbours(move.target))
                if held_on and all(feasible_motions(states, rules, mate, cell, NO_FAULTS) for mate, cell in ahead):
                    leg.held_for = 0
                    leg.pause = self.tuning.yield_pause
                    leg.path = None
                    return move
        return None

    def movers(self, leg: Leg) -> list[Cell]:
        """Where the unit-mates in the leg's region are that moved in the last ``mover_memory`` rounds with motions.

        Looked up once per round and leg (the occupancy changes only between rounds), however many
        times the Catom asks itself whether to hold.
        """
        knows, unit_of, memory = self.knowledge, self.setup.unit_of, self.tuning.mover_memory
        now = knows.version
        if self._watched is not None and self._watched[:2] == (now, leg.step):
            return self._watched[2]
        out = []
        for cell in leg.region:
            mate = knows.module_at(cell)
            if mate is None or mate == self.node_id or unit_of.get(mate) != self.unit:
                continue
            seen = self.seen.get(mate)
            if seen is None or seen[0] != cell:
                self.seen[mate] = (cell, now if seen is not None else -memory)
            if now - self.seen[mate][1] < memory:
                out.append(cell)
        self._watched = (now, leg.step, out)
        return out

    def give_way(self, leg: Leg, here: Cell) -> Motion | None:
        """Stuck near a Catom of an earlier unit (which has the way): step back, and keep still for a while.

        Two units' Catoms can block each other across the border of their MMs, touching or facing
        each other across a square face (a motion's blocking cells reach that far); the later
        unit's yields first, so such a standoff has a way out. Stuck three times as long, a Catom
        gives way to any unit's Catom near it (the other may have no motion left). Back along its
        own trail if it can, else to the free cell farthest from the Catoms it gives way to; never
        into a cell where it would have no motion at all (two Catoms stepping aside at once could
        wall each other in).
        """
        unit_of, knows = self.setup.unit_of, self.knowledge
        patient = leg.stuck >= 3 * self.tuning.yield_after
        near = (knows.module_at(c) for c in (*neighbours(here), *second_ring(here)))
        ahead = [m for m in near if m is not None and m in unit_of and (patient or unit_of[m] < self.unit)]
        if not ahead:
            return None
        moves = self.steps_aside(leg, here)
        if not moves:
            return None
        back = leg.trail[-2] if len(leg.trail) > 1 else None
        others = [c for m in ahead if (c := knows.cell_of(m)) is not None]
        best = max(moves, key=lambda m: (m.target == back, min((math.dist(m.target, c) for c in others), default=0.0)))
        leg.stuck = 0
        leg.pause = self.tuning.yield_pause
        leg.path = None
        return best

    def steps_aside(self, leg: Leg, here: Cell) -> list[Motion]:
        """The motions it may step aside by: inside the leg's region, not forbidden, and not into a cell without a motion."""
        return [
            m
            for m in self.motions(here)
            if m.target in leg.region and (here, m.target) not in leg.blocked and self.onward(here, m.target)
        ]

    def shortest_way(self, leg: Leg, here: Cell, targets: list[Cell]) -> set[Cell]:
        """Those of ``targets`` that bring this Catom closer to the goal, on the occupancy it knows.

        A rotation is not always reversible, and here the others keep moving: unmasked, a policy
        that has only seen a small scaffold can take a Catom into a pocket with no way on, and even a
        detour that keeps the goal reachable can end in one once the unit's next Catoms take their
        cells around it. So the policy chooses among the motions on a shortest way. The entry it left
        is read as taken (the next Catom of the unit arrives there) unless no way is left so, and the
        occupancy as :meth:`reading` gives it, first with the unit's final cells filled: as A* reads them.
        """
        states = self.knowledge.states
        refill = frozenset() if leg.refill is None else frozenset({leg.refill})
        ways: set[Cell] = set()
        with states.reading(empty=[here]):
            filled = {c for c in refill if states.get(c) == EMPTY}  # the entry, read as taken (it may be the cell just left)
            for fills in leg.readings():
                with self.reading(leg, fills):
                    with states.reading(occupied=filled):
                        ways = self._closer(leg, here, targets, refill | fills) - filled
                    if not ways and refill:
                        ways = self._closer(leg, here, targets, fills)
                if ways:
                    return ways - fills
        return ways

    def _closer(self, leg: Leg, here: Cell, targets: list[Cell], no_pivot: frozenset[Cell]) -> set[Cell]:
        """Those of ``targets`` in the region from which the goal is fewer motions away than from ``here``."""
        states = self.knowledge.states

        def to_goal(cell: Cell) -> float:
            return self.memo.reach(states, self.rules, cell, leg.region, False, no_pivot).get(leg.goal, math.inf)

        now = to_goal(here)
        return {t for t in targets if t in leg.region and (t == leg.goal or to_goal(t) < now)}

    def reading(self, leg: Leg, fills: frozenset[Cell]) -> AbstractContextManager[None]:
        """The occupancy a way is planned on: ``fills`` taken (never pivots), and a held Catom's goal empty.

        Unit-mates fill the unit's final cells while this Catom is on its way past them: a way that
        runs beside one can close behind it. A held Catom is told to set out as the one ahead
        reaches the goal, which leaves it first: read as taken, the goal would leave the Catom
        without a way for a round, and a policy leg would give up to A* there and then.
        """
        return self.knowledge.states.reading(occupied=fills, empty=[leg.goal] if leg.held else [])

    def astar_step(self, leg: Leg, here: Cell) -> Motion | None:
        """The next rotation towards the goal on the occupancy it knows, or None to wait for a way."""
        states = self.knowledge.states
        motions = self.motions(here)
        path = leg.path
        if path is None or not self._holds(here, path, motions):
            if leg.tried == self.knowledge.version:
                return None
            blocked = frozenset(leg.blocked)
            path = None
            for fills in leg.readings():
                with self.reading(leg, fills):
                    path = shortest_path(states, self.rules, here, leg.goal, leg.region, blocked, leg.refill, fills)
                    if path is None and leg.refill is not None:
                        path = shortest_path(states, self.rules, here, leg.goal, leg.region, blocked, no_pivot=fills)
                if path is not None:
                    break
            leg.path = path
            if path is None:
                leg.tried = self.knowledge.version
                return None
        found = next((m for m in motions if m.target == path[1]), None)
        if found is None:
            leg.path = None
        return found

    def _holds(self, here: Cell, path: list[Cell], motions: list[Motion]) -> bool:
        """Whether ``path``, found on an earlier occupancy, still leads on: its next motion, and the one after.

        Catoms that arrived meanwhile can close the way a step further on; taking the next step
        regardless can leave this Catom where it has no motion at all, waiting for others to move
        (and they may be waiting for it).
        """
        if path[0] != here or not any(m.target == path[1] for m in motions):
            return False
        return len(path) < 3 or any(m.target == path[2] for m in self.onward(here, path[1]))

    def onward(self, here: Cell, cell: Cell) -> list[Motion]:
        """The motions this Catom, now in ``here``, would have from ``cell`` one motion away, on the occupancy it knows."""
        states = self.knowledge.states
        states.set(here, EMPTY)
        try:
            return feasible_motions(states, self.rules, self.node_id, cell, NO_FAULTS)
        finally:
            states.set(here, OCCUPIED)
