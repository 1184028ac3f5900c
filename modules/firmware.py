"""The firmware of one 3D Catom: event handlers in the manner of a VisibleSim BlockCode.

A Catom knows the world only through messages. From the world authority it learns what its body
tells it (``NeighbourChanged``: its cell, which connectors touch a module and who is behind each;
``RunControl`` START: the lattice size, its broken connectors, and a goal if it is to move), and
the fate of its motion requests. Everything else comes from its neighbours:

* every Catom answers a ``NeighbourQuery`` with its cell, its contacts and its broken connectors,
  a bounded number per sender between two changes of its contacts (``query_budget``);
* a Catom that feels a module arrive at one of its connectors (its contacts change, not by its own
  motion, and name a module that did not touch it before) sends that newcomer the same report
  unasked, once (``NewcomerReport``: one message where a query and its reply are two);
* the mobile Catom, before each decision at a new cell, waits for the reports of the modules that
  came to touch it by its motion, and queries the modules it touches that it has neither heard
  from nor awaits a report from (a :class:`~catomnav.modules.report_memory.ReportMemory` keeps
  all answers, good while the structure stands still); a report that does not come within
  ``reply_timeout`` (it was lost) is asked for with a query, as a retry; it builds its
  :class:`~catomnav.sim.local_view.LocalView` from the answers exactly as ``view_in`` builds it
  from the world, lets its :class:`~catomnav.modules.navigator.Navigator` pick a motion and asks
  the world for it; after a denial it decides again on the same view (and forgets the answers it
  kept: the denial says the structure is not what they told); it sends STOP to the world at the
  goal, at the step limit, or when no choice is left. ``remember_reports=False`` makes it query
  every module it touches at every cell (for Catoms that move among other moving Catoms), and
  such a Catom sends no report unasked, nor does one of an ensemble of pilots (the gather
  baselines): the reports are the learned firmware's, every Catom of a run runs the same build.

Silent neighbours: the mover waits only for the neighbours its transport reports alive (a dead
module runs no firmware; a killed process drops its liveliness token), stops waiting for one that
goes away meanwhile (``on_departed``), asks the rest again after ``reply_timeout`` and gives up on
them after ``query_attempts`` (``on_tick``). The same class runs on every transport; nothing here
imports torch.

Lost messages (``modules.retry``): every message a Catom waits on is sent again after its timeout,
the same sequence number each time. Hello until START comes; a neighbour query until the reply
(then the neighbour is taken as silent); a motion request until the world's verdict (the world
answers a repeated request with the verdict it gave, so a motion is never judged twice; after
``motion_attempts`` the mover stops); STOP until SHUTDOWN. A message that contradicts what the
Catom knows is dropped and counted (``DropReason.CONTRADICTS``): a reply to a query it never sent, a
verdict on a motion it never asked for, a ``MotionDone`` naming another cell than the one asked for
or one its body does not report yet (its contacts there were lost: the retry brings them again). A
repeated answer it has already acted on is dropped as ``DUPLICATE``.

Hop by hop (``route``, a :class:`~catomnav.modules.route_repair.RouteSetup` handed over before the
run): the mover's navigator aims at the local goals of its plan, and a hop it finds closed is sent to
the route planner's Catom as a ``HopClosed`` (again after ``reply_timeout``, ``query_attempts`` in
all); the ``RouteUpdate`` that answers it is the plan it follows from there (none: it stops). Once its
``repairs`` are used up it goes on without, towards the next local goal, as the evaluation does. The
planner's Catom answers with its :class:`~catomnav.modules.route_repair.RoutePlanner`.

Every Catom also relays gathers (``GatherRequest``/``GatherReply``, see ``gather_navigator``), and a
Catom built with a ``pilot`` factory moves with that strategy instead of the navigator (the gather-graph
A* baselines): the pilot takes over the world's answers to its motions from START to its STOP. A Catom
told to shut down leaves the run (its endpoint closes): nobody waits for a stopped module, be it at
the end of the run or because the world killed it (a dead-module fault appearing mid-run).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol

from ..messaging import (
    WORLD_ID,
    DropReason,
    GatherReply,
    GatherRequest,
    Hello,
    HopClosed,
    Message,
    MotionDeny,
    MotionDone,
    MotionRequest,
    NeighbourChanged,
    NeighbourQuery,
    NeighbourReply,
    NewcomerReport,
    RegionGatherRequest,
    Role,
    RouteUpdate,
    RunCommand,
    RunControl,
    Transport,
)
from ..planner.mm_route import HopGraph
from ..sim.lattice import N_DIRECTIONS, Cell, Grid, direction_to, neighbour
from ..sim.local_view import LocalView, NeighbourReport
from ..sim.planned_distance import PlannedDistance
from .gather_navigator import GatherRelay
from .navigator import Navigator, Policy
from .query_budget import DEFAULT_LIMITS, QueryBudget, QueryLimits
from .report_memory import ReportMemory
from .retry import REPLY_TIMEOUT_S, Awaited, RetrySettings
from .route_repair import RoutePlanner, RouteSetup, plan_of_entries

Clock = Callable[[], float]


class Pilot(Protocol):
    """A mobile Catom's strategy in place of the learned navigator; ``outcome`` says why it stopped."""

    outcome: str | None

    @property
    def waiting(self) -> bool: ...

    def start(self) -> None: ...

    def on_motion_deny(self, msg: MotionDeny) -> None: ...

    def on_motion_done(self, msg: MotionDone) -> None: ...

    def on_departed(self, node: int) -> None: ...

    def on_tick(self, now: float) -> None: ...


PilotFactory = Callable[["Catom", Cell, int], Pilot]  # (the Catom, its goal, its step budget)


class Catom:
    """Node ``node_id`` of ``transport``: handlers ``startup``, ``on_message``, ``on_departed``, ``on_tick``.

    ``clock`` gives seconds for reply timeouts (monotonic, or virtual on the in-memory transport);
    ``decision_times`` collects, per decision, the wall-clock seconds from the event that called for
    it (start, motion done, denial) to the motion request. ``pilot`` (None: the learned navigator)
    makes the strategy of this Catom if it is told to move; ``remember_reports``, see the module docstring;
    ``query_limits`` bound the queries it answers (see ``query_budget``); ``retry`` (default:
    ``RetrySettings(reply_timeout=reply_timeout)``): its timeouts and attempts. ``route``: the run's route
    setup, if it has one (the mover follows its plan, reading planned distances on the graph of
    ``route_hops`` for a policy of layout hop-v1; the planner's Catom plays the route planner over ``route_hops``,
    the hop graph of the structure as built, which the mover holds too as its plan's model).
    """

    def __init__(
        self,
        transport: Transport,
        node_id: int,
        policy: Policy,
        clock: Clock,
        reply_timeout: float = REPLY_TIMEOUT_S,
        pilot: PilotFactory | None = None,
        remember_reports: bool = True,
        query_limits: QueryLimits = DEFAULT_LIMITS,
        retry: RetrySettings | None = None,
        route: RouteSetup | None = None,
        route_hops: HopGraph | None = None,
    ) -> None:
        self.retry = retry or RetrySettings(reply_timeout=reply_timeout)
        self.route = route
        self.route_hops = route_hops  # the planner's model, held by the route planner and the mover
        self.policy = policy
        self.query_budget = QueryBudget(query_limits)
        self.memory = ReportMemory() if remember_reports else None
        self.push_reports = remember_reports and pilot is None  # tell newcomers unasked, and await their reports
        self.make_pilot = pilot
        self.pilot: Pilot | None = None
        self.relay = GatherRelay(self)
        self.clock = clock
        self.reply_timeout = self.retry.reply_timeout
        self.cell: Cell | None = None
        self.contacts = 0
        self.neighbours: dict[int, int] = {}  # connector direction -> module id
        self.broken = 0
        self.grid: Grid | None = None
        self.navigator: Navigator | None = None
        self.shut_down = False
        self.decision_times: list[float] = []
        self._seq = 0  # of queries and of motion requests
        self._requested: Cell | None = None
        self._motion_seq = 0  # of the last motion request
        self._repair_seq = 0  # of the last HopClosed
        self._answered_seq = 0  # ... whose verdict was acted on
        self._moving = False  # told to move (a START with a goal came)
        self._view: LocalView | None = None
        self._querying = False
        self._asked: set[int] = set()
        self._awaiting: set[int] = set()
        self._replied: set[int] = set()
        self._reports: dict[int, NeighbourReport] = {}
        self._newcomers: set[int] = set()  # modules its last motion brought it to touch: they report unasked
        self._told: dict[int, NewcomerReport] = {}  # the reports unasked since its last motion request, by sender
        self._decision_began = 0.0
        self._handlers: dict[type[Message], Callable] = {
            NeighbourQuery: self.on_neighbour_query,
            NeighbourReply: self.on_neighbour_reply,
            NewcomerReport: self.on_newcomer_report,
            NeighbourChanged: self.on_neighbour_changed,
            RunControl: self.on_run_control,
            MotionDeny: self.on_motion_deny,
            MotionDone: self.on_motion_done,
            GatherRequest: self.relay.on_request,
            GatherReply: self.relay.on_reply,
            RegionGatherRequest: self.relay.on_request,
            HopClosed: self.on_hop_closed,
            RouteUpdate: self.on_route_update,
        }
        self.endpoint = transport.endpoint(node_id, self.on_message)
        self.route_planner = (
            RoutePlanner(self.endpoint, route_hops, route)
            if route is not None and route_hops is not None and node_id == route.planner
            else None
        )
        self._repairs = 0  # hops reported closed
        r = self.retry
        self.hello = Awaited(self.endpoint, clock, r.hello_timeout, r.hello_attempts)
        self.queries = Awaited(self.endpoint, clock, r.reply_timeout, r.query_attempts)
        self.motion = Awaited(self.endpoint, clock, r.motion_timeout, r.motion_attempts)
        self.stopping = Awaited(self.endpoint, clock, r.stop_timeout, r.stop_attempts)
        self.repair = Awaited(self.endpoint, clock, r.reply_timeout, r.query_attempts)

    @property
    def node_id(self) -> int:
        return self.endpoint.node_id

    @property
    def waiting(self) -> bool:
        """Waiting for neighbours' replies (so time passing may change what it does)."""
        return (self._querying or (self.pilot is not None and self.pilot.waiting)) and not self.shut_down

    @property
    def awaiting(self) -> bool:
        """Waiting for any answer it would send again: replies, a gather's answers, or the verdict on its motion."""
        if self.shut_down:
            return False
        return (
            self.waiting or self.relay.waiting or ((self.motion.active or self.repair.active) and self.navigator is not None)
        )

    def _send(self, msg: Message) -> None:
        self.endpoint.send(msg)

    def drop(self, reason: DropReason) -> None:
        """Count a message it received and will not act on."""
        self.endpoint.transport.counter.count_dropped(reason)

    # --- events ----------------------------------------------------------------------------
    def startup(self) -> None:
        """Up and able to reach every other node: say so to the world (again, until START comes)."""
        self.hello.send([Hello(Role.MODULE, **self.endpoint.envelope(WORLD_ID))])

    def on_message(self, msg: Message) -> None:
        handler = self._handlers.get(type(msg))
        if handler is not None and not self.shut_down:
            handler(msg)

    def on_departed(self, node: int) -> None:
        """Node ``node`` went away: never wait for it; a view that counted on it is out of date."""
        if self.shut_down:
            return
        self.relay.on_departed(node)
        if self.memory is not None:
            self.memory.forget(node)
        if self.pilot is not None:
            self.pilot.on_departed(node)
        if node in self.neighbours.values():
            self._view = None
        if self._querying and node in self._awaiting:
            self._awaiting.discard(node)
            self._maybe_decide()

    def on_tick(self, now: float) -> None:
        """Time passes: what is still unanswered after its timeout is sent again, or given up on."""
        if self.shut_down:
            return
        if self.pilot is not None:
            self.pilot.on_tick(now)
        self.relay.on_tick(now)
        self.hello.on_tick(now)
        self.stopping.on_tick(now)
        if self.motion.on_tick(now) is False and self.navigator is not None:
            self._stop()  # the world never answered: an honest end rather than a hang
        if self._querying and self.queries.on_tick(now) is False:
            self._awaiting.clear()  # taken as silent
            self._maybe_decide()
        if self.repair.on_tick(now) is False and self.navigator is not None:
            self._stop()  # the route planner never answered

    # --- every Catom -----------------------------------------------------------------------
    def on_neighbour_changed(self, msg: NeighbourChanged) -> None:
        if msg.sender != WORLD_ID:
            return
        bits = [d for d in range(N_DIRECTIONS) if msg.occupied_mask >> d & 1]
        if len(bits) != len(msg.neighbours) or {WORLD_ID, self.node_id} & set(msg.neighbours):
            return  # malformed: one other module per touching connector
        neighbours = dict(zip(bits, msg.neighbours, strict=True))
        if (msg.cell, msg.occupied_mask, neighbours) == (self.cell, self.contacts, self.neighbours):
            self.drop(DropReason.DUPLICATE)  # told again what it knows (the world repeated a lost answer)
            return
        if self.memory is not None and msg.cell == self.cell:
            self.memory.forget()  # its contacts changed, and not by its own motion: something moved or died
        before = set(self.neighbours.values())
        moved = self.cell is not None and msg.cell != self.cell
        still = msg.cell == self.cell
        self.query_budget.refill()
        self.cell = msg.cell
        self.contacts = msg.occupied_mask
        self.neighbours = neighbours
        self._view = None
        self._newcomers = set(neighbours.values()) - before if moved and self.push_reports else set()
        if still and self.push_reports:
            self._tell_newcomers(before)
        if self._querying:
            self._query()

    def _tell_newcomers(self, before: set[int]) -> None:
        """Send its report to every module touching it now that did not before (it just arrived)."""
        assert self.cell is not None
        for d, module in self.neighbours.items():
            if module not in before:
                felt = neighbour(self.cell, d)
                self._send(NewcomerReport(self.cell, self.contacts, self.broken, felt, **self.endpoint.envelope(module)))

    def on_neighbour_query(self, msg: NeighbourQuery) -> None:
        if self.cell is None:
            return  # not started: it knows nothing to tell
        if not self.query_budget.allow(msg.sender):
            self.endpoint.transport.counter.count_dropped(DropReason.FLOOD)
            return
        self._send(NeighbourReply(msg.seq, self.cell, self.contacts, self.broken, **self.endpoint.envelope(msg.sender)))

    def on_run_control(self, msg: RunControl) -> None:
        if msg.sender != WORLD_ID:
            return
        if msg.command is RunCommand.SHUTDOWN:
            self.shut_down = True
            self.endpoint.close()
        elif msg.command is RunCommand.START and self.cell is not None and msg.grid is not None and min(msg.grid) > 0:
            self.hello.answered()
            if msg.goal is not None and self._moving:
                self.drop(DropReason.DUPLICATE)  # told again (its Hello was repeated): it is under way already
                return
            self.grid = Grid(msg.grid)
            self.broken = msg.broken_mask
            self._moving = self._moving or msg.goal is not None
            if msg.goal is not None and self.make_pilot is not None:
                self.pilot = self.make_pilot(self, msg.goal, msg.max_steps)
                self._handlers.update({MotionDeny: self.pilot.on_motion_deny, MotionDone: self.pilot.on_motion_done})
                self.pilot.start()
            elif msg.goal is not None:
                route = self.route
                plan = (
                    route.plan if route is not None and route.mover == self.node_id and route.plan.goal == msg.goal else None
                )
                settings = None if route is None else route.settings
                designed = None if plan is None or self.route_hops is None else PlannedDistance(self.route_hops.graph)
                self.navigator = Navigator(
                    self.policy,
                    self.cell,
                    msg.goal,
                    msg.max_steps,
                    route=plan,
                    route_settings=settings,
                    hops=self.route_hops,
                    planned=designed,
                )
                self._next_decision()

    # --- the mobile Catom ------------------------------------------------------------------
    def _next_decision(self) -> None:
        nav = self.navigator
        if nav is None:
            return
        self._decision_began = time.perf_counter()
        if nav.outcome is not None:
            self._stop()
        elif self._view is None:
            self._query()
        else:
            self._decide(self._view)

    def _query(self) -> None:
        """Await the reports of the newcomers, ask every other touching module it has no answer from;
        wait for those that can answer."""
        assert self.cell is not None
        self._seq += 1
        self._querying = True
        self._reports = {} if self.memory is None else self.memory.recall(self.cell, self.neighbours)
        coming: set[int] = set()  # newcomers whose report is on its way
        for d, module in self.neighbours.items():
            if module in self._newcomers:
                told = self._told.get(module)
                if told is not None and (told.newcomer, told.cell) == (self.cell, neighbour(self.cell, d)):
                    self._reports[d] = NeighbourReport(told.occupied_mask, told.broken_mask)
                else:
                    self._reports.pop(d, None)
                    coming.add(module)
        missing = [m for d, m in self.neighbours.items() if d not in self._reports]
        asked = [m for m in missing if m not in coming]
        alive = self.endpoint.transport.alive()
        self._asked = set(missing)
        self._awaiting = {m for m in missing if m in alive}
        self._replied = set()
        self.queries.send([NeighbourQuery(self._seq, **self.endpoint.envelope(module)) for module in asked])
        self._wait_for(self._awaiting)
        self._maybe_decide()

    def _wait_for(self, modules: set[int]) -> None:
        """Ask only ``modules`` again when the replies' timeout passes."""
        self.queries.narrow([NeighbourQuery(self._seq, **self.endpoint.envelope(m)) for m in sorted(modules)])

    def on_neighbour_reply(self, msg: NeighbourReply) -> None:
        if self.cell is None:
            return
        if msg.seq > self._seq or (msg.seq == self._seq and msg.sender not in self._asked):
            self.drop(DropReason.CONTRADICTS)  # a reply to a question it never asked
            return
        if msg.seq == self._seq and msg.sender in self._replied:
            self.drop(DropReason.DUPLICATE)  # the question was repeated, and both answers came
            return
        if not self._querying or msg.seq != self._seq or msg.sender not in self._awaiting:
            return  # an earlier question's, or from a neighbour it had given up on
        d = direction_to(self.cell, msg.cell)
        if d is None or self.neighbours.get(d) != msg.sender:
            return  # not the module behind that connector
        report = NeighbourReport(msg.occupied_mask, msg.broken_mask)
        self._reports[d] = report
        if self.memory is not None:
            self.memory.remember(msg.sender, msg.cell, self.cell, report)
        self._replied.add(msg.sender)
        self._awaiting.discard(msg.sender)
        self._wait_for(self._awaiting)
        self._maybe_decide()

    def on_newcomer_report(self, msg: NewcomerReport) -> None:
        """A report unasked: kept as the answer it would have had at ``msg.newcomer``; used now if awaited."""
        if msg.sender == WORLD_ID or direction_to(msg.newcomer, msg.cell) is None:
            self.drop(DropReason.CONTRADICTS)  # it cannot have felt the receiver at a cell it does not touch
            return
        if msg.sender not in self._told and len(self._told) >= N_DIRECTIONS:
            self.drop(DropReason.FLOOD)  # one arrival brings at most one newcomer report per connector
            return
        report = NeighbourReport(msg.occupied_mask, msg.broken_mask)
        self._told[msg.sender] = msg
        if self.memory is not None:
            self.memory.remember(msg.sender, msg.cell, msg.newcomer, report)
        if not self._querying or msg.newcomer != self.cell or msg.sender not in self._awaiting:
            return
        d = direction_to(msg.newcomer, msg.cell)
        if d is None or self.neighbours.get(d) != msg.sender:
            return  # not the module behind that connector
        self._reports[d] = report
        self._replied.add(msg.sender)
        self._awaiting.discard(msg.sender)
        self._wait_for(self._awaiting)
        self._maybe_decide()

    def _maybe_decide(self) -> None:
        if self._querying and not self._awaiting:
            self.queries.answered()
            self._querying = False
            assert self.cell is not None and self.grid is not None
            self._view = LocalView(self.cell, self.grid, self.contacts, dict(self._reports))
            self._decide(self._view)

    def _decide(self, view: LocalView) -> None:
        assert self.navigator is not None
        motion = self.navigator.decide(view)
        if motion is None and self.navigator.closed is not None:
            if self._report_closed(self.navigator.closed):
                return
            self.navigator.carry_on()  # no repair to ask for: on to the next local goal, as the evaluation goes
            motion = self.navigator.decide(view)
        if motion is None:
            self._stop()
            return
        self.request_motion(motion.target, motion.pivot)
        self.decision_times.append(time.perf_counter() - self._decision_began)

    def request_motion(self, target: Cell, pivot: Cell) -> None:
        """Ask the world for a motion (again after ``motion_timeout``, the same seq, until its verdict comes)."""
        self._seq += 1
        self._motion_seq = self._seq
        self._requested = target
        self._told.clear()  # the reports to come are on this motion's arrival
        self.motion.send([MotionRequest(self._seq, target, pivot, **self.endpoint.envelope(WORLD_ID))])

    def fresh_verdict(self, msg: MotionDeny | MotionDone) -> bool:
        """Whether ``msg`` is the awaited verdict on the last motion request; drops (and counts) it if not."""
        if msg.seq == self._motion_seq and msg.seq != self._answered_seq:
            if isinstance(msg, MotionDone) and (msg.cell != self._requested or msg.cell != self.cell):
                self.drop(DropReason.CONTRADICTS)  # not the cell asked for, or not where its body says it is
                return False
            self._answered_seq = msg.seq
            self.motion.answered()
            return True
        self.drop(DropReason.DUPLICATE if msg.seq <= self._motion_seq else DropReason.CONTRADICTS)
        return False

    def on_motion_deny(self, msg: MotionDeny) -> None:
        if self.navigator is None or self._requested is None or msg.sender != WORLD_ID or not self.fresh_verdict(msg):
            return
        self.navigator.refused(self._requested)
        if self.memory is not None:
            self.memory.forget()
        self._next_decision()

    def on_motion_done(self, msg: MotionDone) -> None:
        if self.navigator is None or msg.sender != WORLD_ID or not self.fresh_verdict(msg):
            return
        self._view = None  # its NeighbourChanged came first and gave the new contacts
        self.navigator.moved(msg.cell)
        self._next_decision()

    # --- hop by hop: the route repair ----------------------------------------------------
    def _report_closed(self, link: tuple[Cell, Cell]) -> bool:
        """Ask the route planner for a route avoiding ``link``; False if it may not (no planner, repairs used up)."""
        route = self.route
        if route is None or self._repairs >= route.settings.repairs:
            return False
        self._repairs += 1
        self._seq += 1
        self._repair_seq = self._seq
        self.repair.send([HopClosed(self._seq, *link, **self.endpoint.envelope(route.planner))])
        return True

    def on_route_update(self, msg: RouteUpdate) -> None:
        nav, route = self.navigator, self.route
        if nav is None or route is None or msg.sender != route.planner or not self.repair.active:
            self.drop(DropReason.DUPLICATE if route is not None and msg.sender == route.planner else DropReason.CONTRADICTS)
            return
        if msg.seq != self._repair_seq:
            self.drop(DropReason.DUPLICATE if msg.seq < self._repair_seq else DropReason.CONTRADICTS)
            return
        try:
            plan = plan_of_entries(msg.origin, msg.entries, route.plan.first_seed) if msg.entries else None
        except ValueError:
            plan = None
        if msg.entries and (plan is None or plan.goal != nav.goal):
            self.drop(DropReason.CONTRADICTS)  # no plan, or a plan to somewhere else
            return
        self.repair.answered()
        if plan is None:
            self._stop()  # no route is left
            return
        nav.follow(plan)
        self._next_decision()

    def on_hop_closed(self, msg: HopClosed) -> None:
        if self.route_planner is None:
            self.drop(DropReason.CONTRADICTS)  # it plans no route
            return
        self.route_planner.on_hop_closed(msg, self.drop)

    def send_stop(self) -> None:
        """Tell the world it stopped (again after ``stop_timeout``, until SHUTDOWN comes)."""
        self.stopping.send([RunControl(RunCommand.STOP, **self.endpoint.envelope(WORLD_ID))])

    def _stop(self) -> None:
        self.navigator = None
        self.motion.answered()
        self.send_stop()
