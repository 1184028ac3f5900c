"""The Catom of a reconfiguration run: its event handlers, and the roles its set-up gives it.

Every Catom runs one :class:`ReconfigurationCatom`; its set-up says which roles it plays: the light
keeper (:mod:`.keeper`), the leader of its unit (:mod:`.leader`), a member of its unit walking the
legs it is told (:mod:`.leg`). The handlers here only pass messages between the roles, and between
a Catom and the world: what each role does is in its own file. What a Catom knows of where the
others are it learns from its body and from counted messages (:mod:`.knowledge`); the handlers
here keep that knowledge and pass it on: a unit Catom reports each of its motions to its leader
(``MotionReport``), a leader tells its Catoms on their way what they have not heard yet and the
light keeper where its Catoms went, and the keeper tells each unit's leader where other units'
Catoms went in and next to the MMs it holds (``Positions``, :mod:`.relay`).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import replace

from ...messaging import (
    WORLD_ID,
    ClosedReason,
    Coordinate,
    CoordinateBack,
    DenyReason,
    DropReason,
    HopBlocked,
    Level,
    LightGrant,
    LightRelease,
    LightRequest,
    LinkClosed,
    Message,
    MotionDeny,
    MotionDone,
    MotionReport,
    NeighbourChanged,
    Positions,
    RunCommand,
    RunControl,
    Transport,
)
from ...planner.placement_search import PlanCache
from ...sim.lattice import N_DIRECTIONS, Cell, neighbour, neighbours, world_position
from ...sim.local_view import LocalView, NeighbourReport, mask_of
from ...sim.motion_rules import motion_rules
from ...sim.scaffold import MMCoord
from ..firmware import REPLY_TIMEOUT_S, Catom, Clock
from ..navigator import Navigator, Policy
from .keeper import LightKeeper
from .knowledge import Knowledge, Position
from .leader import Action, ClosedLink, Order, UnitLeader
from .leg import Leg, LegWalker
from .plan_setup import ReconfigurationSetup
from .relay import PositionRelay
from .step import Step


class ReconfigurationCatom(Catom):
    """One Catom of a reconfiguration run: keeper, leader and unit member as its setup says.

    The harness calls ``on_round`` at the start of each round and again whenever messages reach it
    during the round (``on_message`` only queues them); the Catom handles them sorted by sender,
    then acts: a unit Catom with a leg asks the world for its next rotation (one per round: it
    waits for the world's answer, which comes at the next).
    """

    def __init__(
        self,
        transport: Transport,
        node_id: int,
        policy: Policy | None,
        clock: Clock,
        setup: ReconfigurationSetup,
        cache: PlanCache,
        reply_timeout: float = REPLY_TIMEOUT_S,
    ) -> None:
        # Catoms move all around it: a neighbour's answer is good for the round it was given in only.
        super().__init__(transport, node_id, policy, clock, reply_timeout, remember_reports=False)  # type: ignore[arg-type]
        self.setup = setup
        self.rules = motion_rules(setup.rule)
        self.inbox: list[Message] = []
        self.unit = setup.unit_of.get(node_id)
        self.keeper = LightKeeper(setup, node_id) if node_id == setup.keeper else None
        self.relay = PositionRelay(setup) if self.keeper is not None else None
        # Only a Catom that moves, leads or keeps the lights needs to know where the others are.
        self.knowledge = Knowledge(setup) if self.unit is not None or self.keeper is not None else None
        knows = self.knowledge
        walks = self.unit is not None and knows is not None
        self.walker = LegWalker(setup, node_id, self.unit, knows, self.rules, cache.memo) if walks else None  # type: ignore[arg-type]
        leads = self.unit is not None and setup.units[self.unit].leader == node_id
        self.leader = UnitLeader(setup, self.unit, knows, cache) if leads and self.unit is not None and knows else None
        self._told: dict[int, int] = {}  # receiver -> how much of its knowledge this Catom has passed on to it
        self._on_legs: set[int] = set()  # a leader's Catoms sent somewhere that have not got there yet
        self._sent_to: dict[int, Cell] = {}  # ... and where to (the report of its arrival says it is there)
        self._acting = True  # False while it only hears what the last round's motions changed
        self.leg: Leg | None = None
        self.moving = False  # a motion request is out
        self.motions = 0
        self.policy_legs = 0  # legs the policy started
        self.fallbacks = 0  # ... and A* had to finish
        self.fallback_reasons: Counter[str] = Counter()  # ... by why: no way on what it knew ("no-way"), or "budget"
        self.fallback_mms: Counter[MMCoord] = Counter()  # ... by the MM it stood in
        self.decisions = 0  # views the policy chose on
        self.forced = 0  # motions of policy legs with one way on, made without asking the neighbours or the policy
        self.arrivals = 0  # legs ended at their cell (a run whose Catoms move without any arriving is going in circles)
        self._handlers.update(
            {
                Coordinate: self.on_coordinate,
                CoordinateBack: self.on_coordinate_back,
                LightRequest: self.on_light_request,
                LightGrant: self.on_light_grant,
                LightRelease: self.on_light_release,
                HopBlocked: self.on_hop_blocked,
                LinkClosed: self.on_link_closed,
                MotionReport: self.on_motion_report,
                Positions: self.on_positions,
            }
        )

    @property
    def busy(self) -> bool:
        """It has something to do in the coming rounds even without a message."""
        if self.shut_down:
            return False
        return self.leg is not None or bool(self.leader and (self.leader.waiting_for_plan or self._unpassed))

    def on_message(self, msg: Message) -> None:
        if not self.shut_down:
            self.inbox.append(msg)

    def on_round(self, act: bool = True) -> None:
        """Handle the round's messages (by sender, each sender's in order), then act (unless ``act`` is False).

        The harness first lets every Catom hear what the last round's motions changed (its body,
        its unit-mates' reports passed on by its leader) without acting, then lets them act on it.
        """
        self.query_budget.refill()  # queries are answered per sender and round
        inbox, self.inbox = self.inbox, []
        inbox.sort(key=lambda m: m.sender)
        self._acting = act
        for msg in inbox:
            super().on_message(msg)
        if self.shut_down:
            return
        if act and self.leader is not None and self.leader.waiting_for_plan:
            self._act(self.leader.advance())
        if act and self.leg is not None and not self.moving and not self._querying:
            self._go()
        if not act:
            self._pass_on()
            if self.relay is not None:
                for unit in self.relay.in_play:
                    self._relay(unit)

    # --- what it knows -----------------------------------------------------------------------
    def on_neighbour_changed(self, msg: NeighbourChanged) -> None:
        super().on_neighbour_changed(msg)
        knows = self.knowledge
        if knows is None or msg.sender != WORLD_ID or self.cell != msg.cell:
            return
        if self.unit is not None:
            knows.moved(self.node_id, msg.cell)
        for d in range(N_DIRECTIONS):
            cell = neighbour(msg.cell, d)
            other = self.neighbours.get(d)
            if other is None:
                knows.felt_empty(cell)
            elif other in self.setup.unit_of:
                knows.moved(other, cell)
            else:
                knows.felt_staying(cell)

    def on_motion_report(self, msg: MotionReport) -> None:
        """A unit-mate tells its leader it moved."""
        if self.leader is None or self.setup.unit_of.get(msg.sender) != self.unit or not self.setup.grid.contains(msg.cell):
            self.drop(DropReason.CONTRADICTS)
            return
        assert self.knowledge is not None
        self.knowledge.moved(msg.sender, msg.cell)

    def on_positions(self, msg: Positions) -> None:
        """Where unit Catoms stand: from its leader (a unit Catom), or from a leader giving an MM back (the keeper)."""
        knows, unit_of, setup = self.knowledge, self.setup.unit_of, self.setup
        from_leader = self.unit is not None and msg.sender == setup.units[self.unit].leader
        from_keeper = self.leader is not None and msg.sender == setup.keeper
        to_keeper = self.keeper is not None and any(u.leader == msg.sender for u in setup.units)
        valid = all(m in unit_of and setup.grid.contains(c) for m, c in msg.entries)
        if knows is None or not valid or not (from_leader or from_keeper or to_keeper):
            self.drop(DropReason.CONTRADICTS)
            return
        knows.learn((m, c) for m, c in msg.entries if m != self.node_id)

    def _tell(self, receiver: int, about: list[int] | None = None) -> None:
        """Send ``receiver`` the positions it has not heard from this Catom yet (of ``about``, if given)."""
        knows = self.knowledge
        assert knows is not None
        entries: list[Position] = [(m, c) for m, c in knows.since(self._told.get(receiver, 0), about) if m != receiver]
        self._told[receiver] = knows.heard
        if entries:
            self._send(Positions(tuple(entries), **self.endpoint.envelope(receiver)))

    @property
    def _unpassed(self) -> bool:
        """A leader has learnt something it has not passed on to one of its Catoms on the way."""
        assert self.knowledge is not None
        heard = self.knowledge.heard
        return any(self._told.get(c, 0) < heard for c in self._on_legs)

    def _pass_on(self) -> None:
        """A leader tells each of its Catoms on the way what it has learnt since it last told it.

        It does so while the Catoms hear what the last round changed (before they act on it); what
        it learns while they act goes with the next round's news.
        """
        if self.leader is None:
            return
        for catom in sorted(self._on_legs):
            self._tell(catom)
        if self.keeper is None:
            assert self.unit is not None
            self._tell(self.setup.keeper, about=list(self.setup.units[self.unit].members))

    # --- roles talking ---------------------------------------------------------------------
    def on_run_control(self, msg: RunControl) -> None:
        super().on_run_control(msg)
        started = msg.sender == WORLD_ID and msg.command is RunCommand.START
        if started and self.leader is not None and not self.leader.started:
            self._act(self.leader.start())

    def _act(self, actions: list[Action]) -> None:
        for action in actions:
            if isinstance(action, Order):
                if action.catom == self.node_id:
                    self._start_leg(action.step, action.cell)
                else:
                    self._on_legs.add(action.catom)
                    self._sent_to[action.catom] = action.cell
                    self._tell(action.catom)
                    self._send(Coordinate(action.step, action.cell, **self.endpoint.envelope(action.catom)))
                continue
            assert self.unit is not None
            if isinstance(action, ClosedLink):
                tiling = self.setup.tiling
                closed = LinkClosed(
                    self.unit,
                    tiling.seed(action.source),
                    tiling.seed(action.target),
                    ClosedReason.NO_WAY,
                    **self.endpoint.envelope(self.setup.keeper),
                )
                if self.keeper is not None:
                    self.keeper.on_link_closed(closed)
                else:
                    self._send(closed)
                continue
            if action.release and self.keeper is None:
                self._tell(self.setup.keeper, about=list(self.setup.units[self.unit].members))
            kind = LightRelease if action.release else LightRequest
            msg = kind(Level.MM, self.unit, self.setup.tiling.seed(action.mm), **self.endpoint.envelope(self.setup.keeper))
            if self.keeper is not None:
                self._keeper_handle(msg)
            else:
                self._send(msg)

    def _keeper_handle(self, msg: LightRequest | LightRelease) -> None:
        assert self.keeper is not None and self.relay is not None
        if isinstance(msg, LightRequest):
            self.relay.asked(msg.unit, msg.target)
            grants = self.keeper.on_request(msg)
        else:
            self.relay.released(msg.unit, msg.target)
            grants = self.keeper.on_release(msg)
        for grant in grants:
            self.relay.granted(grant.unit)
            if grant.receiver == self.node_id:
                self.on_light_grant(grant)
            else:
                self._relay(grant.unit)  # what it has not heard of, in and beside the MM it may now enter
                self._send(grant)

    def _relay(self, unit: int) -> None:
        """The keeper tells ``unit``'s leader where other units' Catoms went in and next to the MMs it holds."""
        assert self.relay is not None and self.knowledge is not None
        leader = self.setup.units[unit].leader
        entries = self.relay.news_for(unit, self.knowledge)
        if entries and leader != self.node_id:
            self._send(Positions(tuple(entries), **self.endpoint.envelope(leader)))

    def on_light_request(self, msg: LightRequest) -> None:
        if self.keeper is not None and msg.level == Level.MM and self._from_its_leader(msg):
            self._keeper_handle(msg)

    def on_light_release(self, msg: LightRelease) -> None:
        if self.keeper is not None and msg.level == Level.MM and self._from_its_leader(msg):
            self._keeper_handle(msg)

    def on_link_closed(self, msg: LinkClosed) -> None:
        if self.keeper is None or not self._from_its_leader(msg):
            return
        path, tiling = self.setup.units[msg.unit].move.path, self.setup.tiling
        link = (tiling.coord_of(msg.source), tiling.coord_of(msg.target))
        hops = set(zip(path, path[1:], strict=False))
        if msg.source != tiling.seed(link[0]) or msg.target != tiling.seed(link[1]) or link not in hops:
            self.drop(DropReason.CONTRADICTS)  # not a hop of that unit's path
            return
        self.keeper.on_link_closed(msg)

    def on_hop_blocked(self, msg: HopBlocked) -> None:
        if self.leader is None or self.setup.unit_of.get(msg.sender) != self.unit:
            return
        self._hop_closed(msg.step)

    def _hop_closed(self, step: Step) -> None:
        assert self.leader is not None
        segment, n_hops = step.segment, len(self.leader.hops)
        if not 0 <= segment.a < segment.b <= n_hops:
            self.drop(DropReason.CONTRADICTS)
            return
        self._act(self.leader.on_hop_blocked(step))

    def _close_hop(self, leg: Leg) -> None:
        """Refused for a fault and still short of its cell ``closed_looks`` looks later: the hop is closed to it."""
        assert self.unit is not None
        self.leg = None
        self.navigator = None
        self.moving = False
        leader = self.setup.units[self.unit].leader
        if leader == self.node_id:
            self._hop_closed(leg.step)
        else:
            self._send(HopBlocked(leg.step, ClosedReason.NO_WAY, **self.endpoint.envelope(leader)))

    def _from_its_leader(self, msg: LightRequest | LightRelease | LinkClosed) -> bool:
        """A light message names a unit of the plan and comes from that unit's leader; others are dropped."""
        units = self.setup.units
        if 0 <= msg.unit < len(units) and units[msg.unit].leader == msg.sender:
            return True
        self.drop(DropReason.CONTRADICTS)
        return False

    def on_light_grant(self, msg: LightGrant) -> None:
        if self.leader is not None and msg.unit == self.unit and self.leader.asked is not None:
            self._act(self.leader.on_grant())

    def on_coordinate(self, msg: Coordinate) -> None:
        if self.unit is not None and msg.sender == self.setup.units[self.unit].leader:
            self._start_leg(msg.step, msg.cell)

    def on_coordinate_back(self, msg: CoordinateBack) -> None:
        if self.leader is not None and self.setup.unit_of.get(msg.sender) == self.unit:
            if not msg.step.clear:
                self._on_legs.discard(msg.sender)
                goal = self._sent_to.pop(msg.sender, None)
                if goal is not None:  # it is where it was sent
                    assert self.knowledge is not None
                    self.knowledge.moved(msg.sender, goal)
            self._report(msg.sender, msg.step)

    def _report(self, catom: int, step: Step) -> None:
        assert self.leader is not None
        self._act(self.leader.on_reached(catom, step))

    def _tell_leader(self, step: Step) -> None:
        assert self.unit is not None
        leader = self.setup.units[self.unit].leader
        if leader == self.node_id:
            self._report(self.node_id, step)
        else:
            self._send(CoordinateBack(step, **self.endpoint.envelope(leader)))

    # --- going somewhere -------------------------------------------------------------------
    def _start_leg(self, step: Step, goal: Cell) -> None:
        """Go to ``goal``; or, told again the step it holds on, go on to it."""
        assert self.unit is not None and self.cell is not None
        if self.leg is not None and self.leg.step == replace(step, hold=False):
            self.leg.held = False
            return
        self.leg = Leg.start(self.setup, self.unit, step, self.cell, goal)
        if self.cell == goal:
            self._arrive()
        elif self.setup.method == "rl" and self.policy is not None:
            self.leg.policy = True
            self.policy_legs += 1

    def _arrive(self) -> None:
        leg = self.leg
        assert leg is not None
        self.leg = None
        self.navigator = None
        self.arrivals += 1
        self._tell_leader(leg.step)

    def _holding(self) -> bool:
        """Held short of its goal, and near it or a unit-mate on its way (:meth:`LegWalker.holding`)."""
        leg = self.leg
        return leg is not None and self.cell is not None and self._walker.holding(leg, self.cell)

    @property
    def _walker(self) -> LegWalker:
        assert self.walker is not None  # a Catom with a leg belongs to a unit
        return self.walker

    def _next_decision(self) -> None:
        if self._holding():
            self.moving = False  # ``_go`` asks again every round until the leader says go on
            return
        super()._next_decision()

    def _go(self) -> None:
        leg = self.leg
        assert leg is not None and self.cell is not None
        walker = self._walker
        if self._holding():
            aside = walker.make_room(leg, self.cell)
            if aside is not None:
                self._request(aside.target, aside.pivot)
            return
        if leg.faulted:
            leg.since_fault += 1
            if leg.since_fault >= self.setup.tuning.closed_looks:
                self._close_hop(leg)
                return
        walker.movers(leg)  # keeps watching who moves, for when it holds
        if leg.policy and self.navigator is None:
            tuning = self.setup.tuning
            distance = math.dist(world_position(self.cell, 1.0), world_position(leg.goal, 1.0))
            budget = tuning.rl_slack * math.ceil(distance) + tuning.rl_extra
            self.navigator = Navigator(self.policy, self.cell, leg.goal, budget, self.setup.rule, allowed=leg.region)
        if leg.policy:
            self.moving = True  # until the decision is made; ``_stop`` clears it if no motion comes of it
            self._next_decision()
            if self.moving or self.leg is not leg:
                return  # a motion or a view was asked for, or the leg is over; else A* takes over now
        if leg.pause:
            leg.pause -= 1
            return
        found = walker.astar_step(leg, self.cell)
        if found is None:
            leg.stuck += 1
            found = walker.give_way(leg, self.cell) if leg.stuck >= self.setup.tuning.yield_after else None
        if found is not None:
            self._request(found.target, found.pivot)

    def _query(self) -> None:
        """Give the policy a view only when it has a choice to make; ask the neighbours for it only after a denial.

        The policy picks among the motions on a shortest way (``_decide``); where the known
        occupancy offers one such motion, its answer is known before it is asked, and where it
        offers none the leg goes to A* whatever the view says. Where it offers several, the view
        is built from what the Catom knows (:meth:`_known_view`): asking would cost two messages a
        neighbour for what it was told already. A motion the world refused from here, or refused
        for a fault on this leg, says that knowledge is wrong or short (neighbours' broken
        connectors are not in it), so then the Catom asks.
        """
        leg, navigator = self.leg, self.navigator
        if leg is None or navigator is None or self.cell is None:
            super()._query()
            return
        walker = self._walker
        sensed = [
            m
            for m in walker.motions(self.cell)
            if m.target not in navigator.memory.denied and (self.cell, m.target) not in leg.blocked
        ]
        ways = walker.shortest_way(leg, self.cell, [m.target for m in sensed])
        if navigator.memory.denied or leg.faulted:
            super()._query()
        elif len(ways) > 1:
            self._view = self._known_view()
            self._decide(self._view)
        elif ways:
            self.forced += 1
            motion = next(m for m in sensed if m.target in ways)
            self._request(motion.target, motion.pivot)
        else:
            self._stop()

    def _known_view(self) -> LocalView:
        """The view its neighbours would report, read from what it knows (their connectors taken as whole)."""
        assert self.cell is not None and self.grid is not None and self.knowledge is not None
        knows, reports = self.knowledge, {}
        for d in self.neighbours:
            around = neighbours(neighbour(self.cell, d))
            reports[d] = NeighbourReport(mask_of(k for k, c in enumerate(around) if knows.is_occupied(c)), 0)
        return LocalView(self.cell, self.grid, self.contacts, reports)

    def _decide(self, view: LocalView) -> None:
        """The policy picks among the motions its view offers, masked to those on a shortest way to the goal."""
        if self.leg is not None and self.navigator is not None and self.cell is not None:
            self.decisions += 1
            targets = [m.target for m in view.believed_motions(self.rules)]
            self.navigator.allowed = self._walker.shortest_way(self.leg, self.cell, targets)
        super()._decide(view)

    def _stop(self) -> None:
        """The policy's leg is over: at the goal, or A* takes over from here (counted by why and where)."""
        leg, navigator = self.leg, self.navigator
        self.navigator = None
        self.moving = False
        if leg is None:
            return
        if self.cell == leg.goal:
            self._arrive()
        else:
            leg.policy = False
            self.fallbacks += 1
            reason = "budget" if navigator is not None and navigator.outcome == "step-limit" else "no-way"
            self.fallback_reasons[reason] += 1
            assert self.cell is not None
            self.fallback_mms[self.setup.tiling.coord_of(self.cell)] += 1

    def _request(self, target: Cell, pivot: Cell) -> None:
        self.moving = True
        self.request_motion(target, pivot)

    def on_motion_done(self, msg: MotionDone) -> None:
        leg = self.leg
        if msg.sender != WORLD_ID or msg.seq != self._seq or leg is None:
            return
        self.moving = False
        self.motions += 1
        self.cell = msg.cell
        origin = leg.trail[-1]
        leg.moved(msg.cell)
        self._moved(origin, msg.cell, arrived=msg.cell == leg.goal)
        if not leg.cleared and msg.cell != leg.goal:
            assert leg.clear_of is not None
            if math.dist(world_position(msg.cell, 1.0), world_position(leg.clear_of, 1.0)) >= self.setup.tuning.clear_distance:
                leg.cleared = True
                self._tell_leader(replace(leg.step, clear=True))
        if leg.policy and self.navigator is not None:
            if not self._acting:  # it decides once it has heard what else moved (``_go``)
                if self.fresh_verdict(msg):
                    self._view = None
                    self.navigator.moved(msg.cell)
                return
            self.moving = True  # the navigator's next decision is under way: ``_go`` must not make another
            super().on_motion_done(msg)  # the navigator moves on, or stops (``_stop``) at its goal or budget
            return
        if leg.path and len(leg.path) > 1 and leg.path[1] == msg.cell:
            leg.path = leg.path[1:]
        if msg.cell == leg.goal:
            self._arrive()

    def _moved(self, origin: Cell, cell: Cell, arrived: bool) -> None:
        """It rotated from ``origin`` to ``cell``: it knows it, and its leader hears it (an arrival says it already)."""
        assert self.knowledge is not None and self.unit is not None
        self.knowledge.moved(self.node_id, cell)
        leader = self.setup.units[self.unit].leader
        if leader != self.node_id and not arrived:
            self._send(MotionReport(origin, cell, **self.endpoint.envelope(leader)))

    def on_motion_deny(self, msg: MotionDeny) -> None:
        leg = self.leg
        if msg.sender != WORLD_ID or msg.seq != self._seq or leg is None or self.cell is None or self._requested is None:
            return
        self.moving = False
        if msg.reason is DenyReason.FAULT:
            leg.blocked.add((self.cell, self._requested))  # a broken connector stays broken
            leg.faulted += 1
        if msg.reason in (DenyReason.FAULT, DenyReason.RULES, DenyReason.BAD_PIVOT):
            leg.path = None
            if self.navigator is not None:
                self.navigator.refused(self._requested)
        # The world carries out a round's motions one after the other, so a motion the rules refuse may only have
        # been closed by another one of the same round: A* plans again on the occupancy of the next round, which
        # is what the world judged. BUSY, DISCONNECTS, TARGET_OCCUPIED: another Catom is in the way for now.
