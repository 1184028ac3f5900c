"""The Catom of a reconfiguration run: its event handlers, and the roles its set-up gives it.

Every Catom runs one :class:`ReconfigurationCatom`; its set-up says which roles it plays: the light
keeper (:mod:`.keeper`), the leader of its unit (:mod:`.leader`), a member of its unit walking the
legs it is told (:mod:`.leg`). The handlers here only pass messages between the roles, and between
a Catom and the world: what each role does is in its own file.
"""

from __future__ import annotations

import math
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
    RunCommand,
    RunControl,
    Transport,
)
from ...planner.placement_search import PlanCache
from ...sim.lattice import Cell, world_position
from ...sim.local_view import LocalView
from ...sim.motion_rules import motion_rules
from ..firmware import REPLY_TIMEOUT_S, Catom, Clock
from ..navigator import Navigator, Policy
from .keeper import LightKeeper
from .leader import Action, ClosedLink, Order, UnitLeader
from .leg import Leg, LegWalker
from .plan_setup import ReconfigurationSetup, Sensing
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
        sensing: Sensing,
        cache: PlanCache,
        reply_timeout: float = REPLY_TIMEOUT_S,
    ) -> None:
        # Catoms move all around it: a neighbour's answer is good for the round it was given in only.
        super().__init__(transport, node_id, policy, clock, reply_timeout, remember_reports=False)  # type: ignore[arg-type]
        self.setup = setup
        self.sensing = sensing
        self.rules = motion_rules(setup.rule)
        self.inbox: list[Message] = []
        self.unit = setup.unit_of.get(node_id)
        self.walker = None if self.unit is None else LegWalker(setup, node_id, self.unit, sensing, self.rules, cache.memo)
        self.keeper = LightKeeper(setup, node_id) if node_id == setup.keeper else None
        leads = self.unit is not None and setup.units[self.unit].leader == node_id
        self.leader = UnitLeader(setup, self.unit, sensing, cache) if leads and self.unit is not None else None
        self.leg: Leg | None = None
        self.moving = False  # a motion request is out
        self.motions = 0
        self.policy_legs = 0  # legs the policy started
        self.fallbacks = 0  # ... and A* had to finish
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
            }
        )

    @property
    def busy(self) -> bool:
        """It has something to do in the coming rounds even without a message."""
        if self.shut_down:
            return False
        return self.leg is not None or bool(self.leader and self.leader.waiting_for_plan)

    def on_message(self, msg: Message) -> None:
        if not self.shut_down:
            self.inbox.append(msg)

    def on_round(self) -> None:
        """Handle the round's messages (by sender, each sender's in order), then act."""
        self.query_budget.refill()  # queries are answered per sender and round
        inbox, self.inbox = self.inbox, []
        inbox.sort(key=lambda m: m.sender)
        for msg in inbox:
            super().on_message(msg)
        if self.shut_down:
            return
        if self.leader is not None and self.leader.waiting_for_plan:
            self._act(self.leader.advance())
        if self.leg is not None and not self.moving and not self._querying:
            self._go()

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
            kind = LightRelease if action.release else LightRequest
            msg = kind(Level.MM, self.unit, self.setup.tiling.seed(action.mm), **self.endpoint.envelope(self.setup.keeper))
            if self.keeper is not None:
                self._keeper_handle(msg)
            else:
                self._send(msg)

    def _keeper_handle(self, msg: LightRequest | LightRelease) -> None:
        assert self.keeper is not None
        grants = self.keeper.on_request(msg) if isinstance(msg, LightRequest) else self.keeper.on_release(msg)
        for grant in grants:
            if grant.receiver == self.node_id:
                self.on_light_grant(grant)
            else:
                self._send(grant)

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
        """Ask the neighbours for a view only when the policy has a choice to make.

        The policy picks among the motions on a shortest way (``_decide``); where the sensed
        occupancy offers one such motion, its answer is known before it is asked, and where it
        offers none the leg goes to A* whatever the view says. Asking then would only cost messages.
        A motion the world refused from here is not offered again, so after a denial the Catom asks.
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
        if len(ways) > 1 or navigator.memory.denied:
            super()._query()
        elif ways:
            self.forced += 1
            motion = next(m for m in sensed if m.target in ways)
            self._request(motion.target, motion.pivot)
        else:
            self._stop()

    def _decide(self, view: LocalView) -> None:
        """The policy picks among the motions its view offers, masked to those on a shortest way to the goal."""
        if self.leg is not None and self.navigator is not None and self.cell is not None:
            self.decisions += 1
            targets = [m.target for m in view.believed_motions(self.rules)]
            self.navigator.allowed = self._walker.shortest_way(self.leg, self.cell, targets)
        super()._decide(view)

    def _stop(self) -> None:
        """The policy's leg is over: at the goal, or A* takes over from here."""
        leg = self.leg
        self.navigator = None
        self.moving = False
        if leg is None:
            return
        if self.cell == leg.goal:
            self._arrive()
        else:
            leg.policy = False
            self.fallbacks += 1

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
        leg.moved(msg.cell)
        if not leg.cleared and msg.cell != leg.goal:
            assert leg.clear_of is not None
            if math.dist(world_position(msg.cell, 1.0), world_position(leg.clear_of, 1.0)) >= self.setup.tuning.clear_distance:
                leg.cleared = True
                self._tell_leader(replace(leg.step, clear=True))
        if leg.policy and self.navigator is not None:
            self.moving = True  # the navigator's next decision is under way: ``_go`` must not make another
            super().on_motion_done(msg)  # the navigator moves on, or stops (``_stop``) at its goal or budget
            return
        if leg.path and len(leg.path) > 1 and leg.path[1] == msg.cell:
            leg.path = leg.path[1:]
        if msg.cell == leg.goal:
            self._arrive()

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
