"""The gather-graph A* baselines as firmware: gather the structure hop by hop, plan with A*, replan on denial.

Every Catom runs a :class:`GatherRelay` (the static side of the protocol, next to its answers to
``NeighbourQuery``). The mobile Catom of a baseline runs a pilot in place of the learned navigator
(``Catom(pilot=...)``; :func:`pilot_factory` makes one per method):

* ``gather-astar`` (:class:`GatherPilot`): gather the structure (all of it, or ``gather_radius``
  hops), build the motion graph from the records (``planner.gather_graph``), plan with A*, request
  the planned motions one by one; when the world denies one (a fault it did not know), gather
  everything again and replan.
* ``local-repair``: the same, but after a denial it gathers only ``repair_radius`` hops around itself
  (the fault is there: the pivot of the denied motion touches the mover), repairs its picture (fresh
  records replace old ones, a neighbour that stayed silent has died) and replans, in the spirit of
  D* Lite. What costs here is messages, not search, so the repaired picture is searched again from
  scratch; the plan is the shortest one on the repaired picture, which is what D* Lite would return.
* ``oracle`` (:class:`OraclePilot`): global knowledge, no messages. It plans on a replica of the world
  (every fault included as soon as it exists) before each motion: the lower bound on motions.

The gather is an echo wave (Segall's propagation of information with feedback), over the contacts:

1. the origin sends ``GatherRequest(origin, id, ttl, relay)`` to every module it touches;
2. a Catom that gets a request of a gather it has not joined joins it: the sender becomes its parent;
   if ``ttl > 1`` it forwards the request with ``ttl - 1`` to every module it touches but its parent,
   and waits for an answer from each of them that runs (the transport says who is alive; a dead
   module runs no firmware, and one that goes away meanwhile is not waited for);
3. an answer is a ``GatherReply``, or the same gather's request coming the other way: two Catoms
   that forwarded to each other take each other's request as the answer, so nothing more crosses
   that link; a request from a Catom it did not forward to (its ttl ran out) it answers at once
   with an empty reply;
4. how the records travel back is the origin's choice (``GatherRequest.relay``):

   * aggregated (the default): once every awaited answer is in, a Catom sends its parent one
     ``GatherReply`` holding its own record and every record its answers brought: one reply per
     link of the tree, carrying that subtree's records;
   * per record (the baseline read word for word: every answer relayed on its own): a relay passes
     each record from below to its parent as it comes, and sends its own once every awaited answer
     is in (its last reply says how many records it sent in all, so its parent knows when it is
     complete whatever the order of arrival). More messages, and more bytes (an envelope per
     record and hop): a weaker baseline.

Each of these sends is one module-to-module hop, counted by the transport. With no radius, the
requests cost ``2 |E_live| + |E_live,dead| - (N_live - 1)`` messages whatever the order of arrival
(every Catom sends one to each module it touches but its parent). Aggregated, the replies add one
per link of the tree, so that every link between two live Catoms carries exactly two messages
(request and reply along the tree, or two crossing requests) and every link from a live Catom into
a dead one carries one request. Per record, the replies add each record's depth in the tree, so
their count (like the bytes in both modes) depends on the tree, hence on the order of arrival
(deterministic in memory, not over Zenoh); with a radius, so does who is reached. A Catom keeps
the state of the newest gather of each origin only, so duplicates are recognised by request id and
older gathers are dropped.

A relay never gives up on a silent live neighbour (its parent could not tell a slow subtree from a
lost one); the origin does: a gather not complete after ``gather_timeout`` seconds ends the run with
the outcome ``gather-timeout``.

Lost messages (a transport whose loss model can lose some): a Catom still waiting for answers of an
aggregated gather ``reply_timeout`` seconds after it joined asks those neighbours again (the same
request, up to ``gather_attempts`` sends); a Catom asked again by its parent sends its reply again
if it has sent it (else it is still gathering: a duplicate), and one asked again by a neighbour it
forwarded to and heard from sends its own request again (that was the answer). Replies that come
twice are dropped as duplicates. Gathers whose records travel one by one have no retries (a relay
cannot tell which of its records were lost). Without a loss model nothing is retried: every count
stays what it was. The pilots' motion requests and STOP are sent again like the learned firmware's
(``modules.retry``), with the same duplicate and contradiction checks; a motion never answered ends
the run with the outcome ``no-answer``.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from ..messaging import (
    WORLD_ID,
    DenyReason,
    DropReason,
    GatherReply,
    GatherRequest,
    MotionDeny,
    MotionDone,
    MotionRequest,
    RegionGatherRequest,
    Relay,
)
from ..messaging.wire import MAX_U16, Record
from ..planner.astar import MoverSuccessors, astar
from ..planner.gather_graph import GatheredGraph
from ..planner.route_plan import RouteProgress
from ..sim.faults import Fault, fault_from_json, fault_to_json
from ..sim.lattice import Cell, Grid, neighbour
from ..sim.scaffold import MMCoord, Tiling
from ..sim.world import Module, Motion, World
from .retry import Awaited

if TYPE_CHECKING:
    from .firmware import Catom, PilotFactory

METHODS = ("rl", "gather-astar", "local-repair", "oracle")
WHOLE_STRUCTURE = MAX_U16  # the ttl of a gather without radius: more hops than any structure is deep
GATHER_TIMEOUT_S = 30.0
GATHER_REPLIES = {"per-record": Relay.PER_RECORD, "aggregated": Relay.AGGREGATED}
GATHER_REGIONS = ("whole", "section")  # a gather through the whole structure, or per hop through the hop's section
Region = tuple[Cell, tuple[MMCoord, ...]]  # a region gather's tiling (its first seed) and MMs


# --- the static side: every Catom ------------------------------------------------------------------


@dataclass
class _Wave:
    """One Catom's part in one gather."""

    request_id: int
    relay: Relay
    parent: int | None  # None at the origin
    forwarded: frozenset[int]
    awaiting: set[int]
    records: list[Record]  # to send up at the end (kept whole at the origin, and when aggregating)
    done: Callable[[list[Record]], None] | None = None  # the origin's continuation
    finished: bool = False
    sent: int = 0  # records relayed up one by one so far (per record)
    received: Counter[int] = field(default_factory=Counter)  # records from each awaited neighbour
    expected: dict[int, int] = field(default_factory=dict)  # ... and how many each said it sent in all
    ttl: int = 0  # of the requests it forwarded
    reply: GatherReply | None = None  # the aggregated reply it sent its parent (sent again if asked again)
    retry: Awaited | None = None  # asks the awaited neighbours again (when messages can be lost)
    region: Region | None = None  # a region gather's: relayed only into these MMs

    @property
    def keeps(self) -> bool:
        """Whether records wait here for the end (else each goes up as it comes)."""
        return self.parent is None or self.relay is Relay.AGGREGATED


class GatherRelay:
    """The gather protocol of one Catom (see the module docstring): it relays others' gathers and runs its own."""

    def __init__(self, catom: Catom) -> None:
        self.catom = catom
        self._waves: dict[int, _Wave] = {}  # by origin: the newest gather of each
        self._last_id = 0

    @property
    def waiting(self) -> bool:
        """Some gather here waits for answers it will ask for again."""
        return any(w.retry is not None and w.retry.active for w in self._waves.values())

    def on_tick(self, now: float) -> None:
        for wave in self._waves.values():
            if wave.retry is not None:
                wave.retry.on_tick(now)

    def _send_again(self, msg: GatherRequest | GatherReply) -> None:
        self.catom.endpoint.transport.counter.count_retry(type(msg).__name__)
        self.catom.endpoint.send(msg)

    def gather(
        self, ttl: int, done: Callable[[list[Record]], None], relay: Relay = Relay.AGGREGATED, region: Region | None = None
    ) -> None:
        """Gather the records of the Catoms up to ``ttl`` hops away (within ``region``'s MMs, if given); ``done`` gets
        them once all are in."""
        self._last_id += 1
        self._join(self.catom.node_id, self._last_id, relay, None, ttl, done, region)

    def _request(self, origin: int, wave: _Wave, receiver: int) -> GatherRequest | RegionGatherRequest:
        """The request of ``origin``'s gather that this Catom sends ``receiver``."""
        envelope = self.catom.endpoint.envelope(receiver)
        if wave.region is None:
            return GatherRequest(origin, wave.request_id, wave.ttl, wave.relay, **envelope)
        first_seed, mms = wave.region
        return RegionGatherRequest(origin, wave.request_id, wave.ttl, wave.relay, first_seed, mms, **envelope)

    def _join(
        self,
        origin: int,
        request_id: int,
        relay: Relay,
        parent: int | None,
        ttl: int,
        done: Callable[[list[Record]], None] | None = None,
        region: Region | None = None,
    ) -> None:
        catom = self.catom
        cell = catom.cell
        assert cell is not None
        out_ttl = ttl if parent is None else ttl - 1
        inside = _inside(region)
        targets = [m for d, m in catom.neighbours.items() if m != parent and inside(neighbour(cell, d))] if out_ttl > 0 else []
        alive = catom.endpoint.transport.alive()
        own = [] if parent is None else [(cell, catom.contacts, catom.broken)]
        wave = _Wave(
            request_id,
            relay,
            parent,
            frozenset(targets),
            {m for m in targets if m in alive},
            own,
            done,
            ttl=out_ttl,
            region=region,
        )
        self._waves[origin] = wave
        requests = [self._request(origin, wave, m) for m in targets]
        if catom.endpoint.transport.loss.active and relay is Relay.AGGREGATED:
            retry = catom.retry
            wave.retry = Awaited(catom.endpoint, catom.clock, retry.reply_timeout, retry.gather_attempts)
            wave.retry.send(requests)
            self._narrow(origin, wave)
        else:
            for msg in requests:
                catom.endpoint.send(msg)
        self._maybe_finish(origin, wave)

    def _narrow(self, origin: int, wave: _Wave) -> None:
        """Ask again only the neighbours still awaited (none: the wait is over)."""
        if wave.retry is None:
            return
        wave.retry.narrow([self._request(origin, wave, m) for m in sorted(wave.awaiting)])
        if not wave.awaiting or wave.finished:
            wave.retry.answered()

    def on_request(self, msg: GatherRequest | RegionGatherRequest) -> None:
        if self.catom.cell is None:
            return  # not started: it knows nothing to tell
        if isinstance(msg, RegionGatherRequest) and msg.first_seed[2] & 1:
            self.catom.drop(DropReason.CONTRADICTS)  # no tiling has its MM (0, 0, 0) seed on an odd layer
            return
        wave = self._waves.get(msg.origin)
        if wave is not None and wave.request_id == msg.request_id:
            if msg.sender == wave.parent:  # asked again: its request or this reply was lost
                if wave.reply is not None:
                    self._send_again(wave.reply)
                else:
                    self.catom.drop(DropReason.DUPLICATE)  # still gathering: the reply comes when it is complete
            elif msg.sender in wave.forwarded and msg.sender not in wave.awaiting:  # it never got the request sent
                self._send_again(self._request(msg.origin, wave, msg.sender))
            elif msg.sender in wave.forwarded:
                self._answered(msg.origin, wave, msg.sender)
            else:
                endpoint = self.catom.endpoint
                endpoint.send(GatherReply(msg.origin, msg.request_id, (), **endpoint.envelope(msg.sender)))
        elif (wave is None or wave.request_id < msg.request_id) and msg.origin != self.catom.node_id:
            region = (msg.first_seed, msg.region) if isinstance(msg, RegionGatherRequest) else None
            self._join(msg.origin, msg.request_id, msg.relay, msg.sender, msg.ttl, region=region)

    def on_reply(self, msg: GatherReply) -> None:
        wave = self._waves.get(msg.origin)
        if wave is not None and wave.request_id == msg.request_id:
            final = msg.total if msg.total or not msg.records else None
            self._answered(msg.origin, wave, msg.sender, msg.records, final)

    def on_departed(self, node: int) -> None:
        """Never wait for a node that went away."""
        for origin, wave in list(self._waves.items()):
            self._answered(origin, wave, node)

    def _answered(
        self, origin: int, wave: _Wave, sender: int, records: tuple[Record, ...] = (), final: int | None = 0
    ) -> None:
        """``records`` from ``sender``; ``final``: how many it sent in all if this is its last reply (else None)."""
        if wave.finished or sender not in wave.awaiting:
            if wave.retry is not None and sender in wave.forwarded:
                self.catom.drop(DropReason.DUPLICATE)  # asked twice, answered twice
            return
        if wave.keeps:
            wave.records.extend(records)
        else:
            for record in records:
                self._send_up(origin, wave, (record,), 0)
        wave.received[sender] += len(records)
        if final is not None:
            wave.expected[sender] = final
        expected = wave.expected.get(sender)
        if expected is not None and wave.received[sender] >= expected:
            wave.awaiting.discard(sender)
            self._narrow(origin, wave)
            self._maybe_finish(origin, wave)

    def _maybe_finish(self, origin: int, wave: _Wave) -> None:
        if wave.awaiting or wave.finished:
            return
        wave.finished = True
        records, wave.records = wave.records, []
        if wave.done is not None:
            wave.done(records)
        else:
            self._send_up(origin, wave, tuple(records), wave.sent + len(records))

    def _send_up(self, origin: int, wave: _Wave, records: tuple[Record, ...], total: int) -> None:
        assert wave.parent is not None
        wave.sent += len(records)
        endpoint = self.catom.endpoint
        reply = GatherReply(origin, wave.request_id, records, total, **endpoint.envelope(wave.parent))
        wave.reply = reply if wave.keeps else None
        endpoint.send(reply)


def _inside(region: Region | None) -> Callable[[Cell], bool]:
    """Whether a cell lies in one of ``region``'s MMs (always, without a region)."""
    if region is None:
        return lambda cell: True
    tiling, mms = Tiling(region[0]), frozenset(region[1])
    return lambda cell: tiling.coord_of(cell) in mms


# --- the mobile side: pilots -----------------------------------------------------------------------


@dataclass(frozen=True)
class PilotSettings:
    """Which strategy the mobile Catom runs (``rl``: the learned navigator), and the gather baselines' parameters."""

    method: str = "rl"
    gather_radius: int | None = None  # hops a gather travels; None: the whole connected structure
    repair_radius: int = 1  # hops of local-repair's gather after a denial (1: the Catoms the mover touches)
    gather_timeout: float = GATHER_TIMEOUT_S
    gather_replies: str = "aggregated"  # a name of GATHER_REPLIES
    gather_region: str = "whole"  # a name of GATHER_REGIONS ("section" needs a route plan)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")
        for name in ("gather_radius", "repair_radius"):
            value = getattr(self, name)
            if value is not None and not 1 <= value < WHOLE_STRUCTURE:
                raise ValueError(f"{name.replace('_', ' ')} must be in 1..{WHOLE_STRUCTURE - 1} hops, got {value}")
        if self.gather_timeout <= 0:
            raise ValueError("the gather timeout must be positive")
        if self.gather_replies not in GATHER_REPLIES:
            raise ValueError(f"gather replies must be one of {', '.join(GATHER_REPLIES)}, got {self.gather_replies!r}")
        if self.gather_region not in GATHER_REGIONS:
            raise ValueError(f"gather region must be one of {', '.join(GATHER_REGIONS)}, got {self.gather_region!r}")

    def args(self) -> list[str]:
        """The same settings as options of ``python -m catomnav.modules.host``."""
        out = ["--method", self.method, "--repair-radius", str(self.repair_radius)]
        out += ["--gather-timeout", str(self.gather_timeout), "--gather-replies", self.gather_replies]
        out += ["--gather-region", self.gather_region]
        return out if self.gather_radius is None else [*out, "--gather-radius", str(self.gather_radius)]


@dataclass(frozen=True)
class OracleWorld:
    """What the oracle knows: the world at the start (its faults included) and the faults still to appear."""

    world: World
    appearing: tuple[tuple[int, Fault], ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {
            "grid": list(self.world.grid.size),
            "modules": [[m.id, *m.cell] for m in self.world],
            "faults": [fault_to_json(f) for f in self.world.faults],
            "appearing": [[when, fault_to_json(f)] for when, f in self.appearing],
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> OracleWorld:
        modules = [Module(int(i), (int(x), int(y), int(z))) for i, x, y, z in data["modules"]]
        world = World(Grid(tuple(data["grid"])), modules, [fault_from_json(f) for f in data["faults"]])
        return cls(world, tuple((int(when), fault_from_json(f)) for when, f in data["appearing"]))


def pilot_factory(settings: PilotSettings, oracle: OracleWorld | None = None) -> PilotFactory | None:
    """How a Catom told to move builds its pilot; None for ``rl`` (the Catom's own learned navigator)."""
    if settings.method == "rl":
        return None
    if settings.method == "oracle":
        if oracle is None:
            raise ValueError("the oracle method needs the world (an OracleWorld)")
        return lambda catom, goal, max_steps: OraclePilot(catom, goal, max_steps, oracle)
    return lambda catom, goal, max_steps: GatherPilot(catom, goal, max_steps, settings)


class _Pilot:
    """Requests planned motions one at a time; stops at the goal, at the step limit, or without a plan.

    ``steps`` counts attempts (grants and denials), as the world's step budget does; ``outcome`` says
    why it stopped: ``goal``, ``step-limit``, ``no-path`` (its picture has no way to the goal),
    ``gather-timeout``, ``no-answer`` (the world never answered a motion request).
    """

    def __init__(self, catom: Catom, goal: Cell, max_steps: int) -> None:
        self.catom = catom
        self.goal = goal
        self.max_steps = max_steps
        self.steps = 0
        self.outcome: str | None = None
        self._seq = 0
        self._requested: Motion | None = None
        retry = catom.retry
        self.motion = Awaited(catom.endpoint, catom.clock, retry.motion_timeout, retry.motion_attempts)

    @property
    def waiting(self) -> bool:
        return self.motion.active and self.outcome is None

    def on_departed(self, node: int) -> None:
        """Departures matter to the relay, not to the plan."""

    def on_tick(self, now: float) -> None:
        """A motion request unanswered after its timeout is sent again; after the last attempt the run ends."""
        if self.motion.on_tick(now) is False and self.outcome is None:
            self._requested = None
            self._stop("no-answer")

    def _advance(self) -> None:
        if self.catom.cell == self.goal:
            self._stop("goal")
        elif self.max_steps and self.steps >= self.max_steps:
            self._stop("step-limit")
        else:
            self._next()

    def _next(self) -> None:
        raise NotImplementedError

    def _moved(self, cell: Cell) -> None:
        raise NotImplementedError

    def _refused(self, motion: Motion) -> None:
        raise NotImplementedError

    def _request(self, motion: Motion) -> None:
        self._seq += 1
        self._requested = motion
        endpoint = self.catom.endpoint
        self.motion.send([MotionRequest(self._seq, motion.target, motion.pivot, **endpoint.envelope(WORLD_ID))])

    def _answer(self, msg: MotionDone | MotionDeny) -> Motion | None:
        """The motion this reply of the world is about, or None (dropped and counted) if it is not the answer awaited."""
        if msg.sender != WORLD_ID or self.outcome is not None:
            return None
        if msg.seq != self._seq or self._requested is None:
            self.catom.drop(DropReason.DUPLICATE if msg.seq <= self._seq else DropReason.CONTRADICTS)
            return None
        if isinstance(msg, MotionDone) and (msg.cell != self._requested.target or msg.cell != self.catom.cell):
            self.catom.drop(DropReason.CONTRADICTS)  # another cell than asked for, or its contacts there were lost
            return None
        motion, self._requested = self._requested, None
        self.motion.answered()
        self.steps += 1
        return motion

    def on_motion_done(self, msg: MotionDone) -> None:
        if self._answer(msg) is not None:
            self._moved(msg.cell)
            self._advance()

    def on_motion_deny(self, msg: MotionDeny) -> None:
        motion = self._answer(msg)
        if motion is None:
            return
        if msg.reason in (DenyReason.STEP_LIMIT, DenyReason.NOT_RUNNING) or (self.max_steps and self.steps >= self.max_steps):
            self._stop("step-limit")
        else:
            self._refused(motion)

    def _stop(self, outcome: str) -> None:
        self.outcome = outcome
        self.catom.send_stop()


class GatherPilot(_Pilot):
    """``gather-astar`` and ``local-repair`` (``settings.method``): gather, plan, move, gather again on a denial.

    With ``gather_region="section"`` and a route plan handed over before the run (``Catom.route``), it
    goes hop by hop: it gathers the hop's section only (``HopGraph.section``: the two MMs of the hop and
    their 6-neighbours, all the MMs round a box beside the structure; a ``RegionGatherRequest``), plans
    to the hop's local goal on that picture, and on arriving in the next MM of the plan (as the learned
    firmware counts it, ``RouteProgress``) gathers the next section.
    """

    def __init__(self, catom: Catom, goal: Cell, max_steps: int, settings: PilotSettings) -> None:
        super().__init__(catom, goal, max_steps)
        assert catom.grid is not None
        self.settings = settings
        route, hops, cell = catom.route, catom.route_hops, catom.cell
        self.hops: RouteProgress | None = None
        if settings.gather_region == "section" and route is not None and hops is not None and cell is not None:
            if route.mover == catom.node_id and route.plan.goal == goal:
                self.hops = RouteProgress(route.plan, hops, cell)
        complete = settings.gather_radius is None and self.hops is None
        self.graph = GatheredGraph(catom.grid, catom.node_id, complete=complete)
        self.route: list[Motion] = []
        self._gathering = False
        self._deadline = 0.0
        self._new_hop = False

    @property
    def waiting(self) -> bool:
        return (self._gathering or self.motion.active) and self.outcome is None

    def start(self) -> None:
        self._gather(self.settings.gather_radius, replace=True)

    def on_tick(self, now: float) -> None:
        super().on_tick(now)
        if self._gathering and self.outcome is None and now >= self._deadline:
            self._gathering = False
            self._stop("gather-timeout")

    def _gather(self, radius: int | None, replace: bool) -> None:
        catom = self.catom
        assert catom.cell is not None
        asked = [neighbour(catom.cell, d) for d in catom.neighbours]
        self._gathering = True
        self._deadline = catom.clock() + self.settings.gather_timeout
        ttl = WHOLE_STRUCTURE if radius is None else radius
        relay = GATHER_REPLIES[self.settings.gather_replies]
        catom.relay.gather(ttl, lambda got: self._gathered(got, replace, asked), relay, self._section())

    def _section(self) -> Region | None:
        """The region of the hop it makes now (None: the whole structure)."""
        if self.hops is None:
            return None
        return (self.hops.plan.first_seed, self.hops.hops.section(*self.hops.link))

    def _gathered(self, records: list[Record], replace: bool, asked: list[Cell]) -> None:
        if not self._gathering or self.outcome is not None:
            return  # given up on meanwhile
        self._gathering = False
        heard = {tuple(cell) for cell, _, _ in records}
        self.graph.learn(records, replace=replace, silent=[c for c in asked if c not in heard])
        catom = self.catom
        assert catom.cell is not None
        self.graph.visit(catom.cell, catom.contacts)
        plan = self.graph.plan(catom.cell, self.goal if self.hops is None else self.hops.local_goal)
        if plan.path is None:
            self._stop("no-path")
            return
        self.route = list(plan.motions)
        self._advance()

    def _next(self) -> None:
        if self.route:
            self._request(self.route[0])
        else:  # at the frontier of a picture a gather radius or region keeps partial, or a new hop's: look from here
            self._gather(self.settings.gather_radius, replace=self._new_hop)
            self._new_hop = False

    def _moved(self, cell: Cell) -> None:
        self.graph.visit(cell, self.catom.contacts)
        self.route.pop(0)
        if self.hops is not None and self.hops.advance(cell):
            self.route, self._new_hop = [], True  # the next hop: its section's picture

    def _refused(self, motion: Motion) -> None:
        self.graph.refuse(motion.source, motion.target)
        self.route = []
        if self.settings.method == "local-repair":
            self._gather(self.settings.repair_radius, replace=False)
        else:
            self._gather(self.settings.gather_radius, replace=True)


class OraclePilot(_Pilot):
    """Plans on its replica of the world before every motion; the replica's faults appear as the world's do."""

    def __init__(self, catom: Catom, goal: Cell, max_steps: int, oracle: OracleWorld) -> None:
        super().__init__(catom, goal, max_steps)
        self.world = oracle.world.copy()
        self.appearing = oracle.appearing
        self.motions = 0
        self.denied: set[tuple[Cell, Cell]] = set()

    def start(self) -> None:
        self._advance()

    def _next(self) -> None:
        mover = self.catom.node_id
        successors = MoverSuccessors(self.world, mover)
        denied = self.denied
        plan = astar(self.world.cell_of(mover), self.goal, lambda c: [e for e in successors(c) if (c, e[0]) not in denied])
        if plan.path is None:
            self._stop("no-path")
        else:
            self._request(plan.motions[0])

    def _moved(self, cell: Cell) -> None:
        mover = self.world.remove(self.catom.node_id)
        self.world.add(Module(mover.id, cell, mover.orientation))
        self.motions += 1
        for when, fault in self.appearing:
            if when == self.motions:
                self.world.add_fault(fault)

    def _refused(self, motion: Motion) -> None:
        self.denied.add((motion.source, motion.target))
        self._advance()
