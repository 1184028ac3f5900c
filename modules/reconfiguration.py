"""Firmware of a meta-module reconfiguration: the roles that carry out a max-flow plan Catom by Catom.

Every Catom knows the plan before the run (the centralised half of the hybrid scheme: the flow is
computed from the initial and target shapes, which every Catom is given) and which unit it belongs
to. The distributed half runs in three roles, one :class:`ReconfigurationCatom` per Catom:

* the **light keeper** (one Catom that never moves) serves the MM traffic light of every MM
  (planners.md §4.4, centralised): ``LightRequest`` in, ``LightGrant`` out, ``LightRelease`` when a
  unit has entirely left an MM. It admits a unit into an MM only once the plan's dependencies
  for entering it are met (units cross each MM in planning order, which excludes deadlocks), and
  lets a source empty only if the rest of the structure stays connected;
* the **unit leader** (one Catom of each unit) walks its unit along its MM sequence, hop by hop.
  For each hop it finds, on the occupancy of the moment, which cells the unit's Catoms take and in
  which order (:mod:`catomnav.planner.build_order`: bridges, a dismantle order, a build order),
  tells each Catom its next cell (``Coordinate``) and hears when it got there (``CoordinateBack``);
* every **unit Catom** goes to the cell it was told, one rotation per round, with the learned policy
  (``rl``: its own local view from ``NeighbourQuery``; A* takes over a leg the policy fails) or with
  A* (``astar``), inside the boxes of the two MMs of its hop. Each rotation is asked of the world,
  which carries out the round's rotations together under the Catom-level guard (no two movers in
  one cell or in each other's way, no moving pivot, the structure stays connected).

Sensing: a Catom planning with A* (a leader, or a unit Catom on an ``astar`` leg) reads the current
occupancy of the cells around its hop from the :class:`Sensing` it is given, as the A* baselines
do; faults it learns only from the world's denials. Messages are handled once per round, sorted
by sender, so a run gives the same result whatever order a transport delivers a round's messages in.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field
from functools import cached_property
from typing import Protocol

from ..messaging import (
    WORLD_ID,
    Coordinate,
    CoordinateBack,
    DenyReason,
    Level,
    LightGrant,
    LightRelease,
    LightRequest,
    Message,
    MotionDeny,
    MotionDone,
    MotionRequest,
    RunCommand,
    RunControl,
    Transport,
)
from ..planner.build_order import Check, Lookahead, PlanCache, StreamPlan, StreamTask, Upstream, shortest_path
from ..planner.maxflow import MoveKind, ReconfigurationPlan, UnitMove, keeps_connected, mm_neighbours
from ..planner.traffic_light import LightCoordinator, WaitLink
from ..sim.faults import NO_FAULTS
from ..sim.lattice import Cell, world_position
from ..sim.motion_rules import DEFAULT_RULE, EMPTY, motion_rules
from ..sim.scaffold import MM_DIRECTIONS, MMCoord, Scaffold, Tiling
from ..sim.world import Motion, World, feasible_motions
from .firmware import REPLY_TIMEOUT_S, Catom, Clock
from .navigator import Navigator, Policy

METHODS = ("rl", "astar")
STRIDE = 64  # step code of an order: hop * STRIDE + slot
BOX = (range(-1, 3), range(-1, 2), range(0, 4))  # the 48-cell box an MM owns, as offsets from its seed
RL_SLACK = 2  # a policy leg may take this many times the A* length (plus RL_EXTRA) before A* takes over
RL_EXTRA = 4
MAX_BACKOFF = 32  # a hop whose plan was not found is searched again after at most this many rounds with motions

_DIRECTION_NAMES = {d: name for name, d in MM_DIRECTIONS.items()}


def box_cells(tiling: Tiling, mm: MMCoord) -> frozenset[Cell]:
    """The cells whose box is ``mm``'s (what ``Tiling.coord_of`` maps to ``mm``)."""
    x, y, z = tiling.seed(mm)
    return frozenset((x + dx, y + dy, z + dz) for dx in BOX[0] for dy in BOX[1] for dz in BOX[2])


def direction_name(a: MMCoord, b: MMCoord) -> str:
    return _DIRECTION_NAMES[(b[0] - a[0], b[1] - a[1], b[2] - a[2])]


def step_code(hop: int, slot: int) -> int:
    """Slot ``slot`` of hop ``hop``: the slot-th Catom to start the hop, or ``count + i`` for the i-th bridge to leave."""
    return hop * STRIDE + slot


def decode_step(step: int) -> tuple[int, int]:
    return divmod(step, STRIDE)


@dataclass(frozen=True)
class Unit:
    """One unit move and the Catoms that make it (``cells``: where they stand at the start, same order)."""

    move: UnitMove
    members: tuple[int, ...]
    cells: tuple[Cell, ...]

    @property
    def leader(self) -> int:
        return self.members[0]


@dataclass(frozen=True, eq=False)
class ReconfigurationSetup:
    """What every Catom knows before the run: the plan, the tiling, the units, the keeper, the method."""

    plan: ReconfigurationPlan
    tiling: Tiling
    units: tuple[Unit, ...]
    keeper: int
    method: str = "astar"
    rule: str = DEFAULT_RULE
    _tasks: dict[tuple[int, int], StreamTask] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")

    @classmethod
    def of(
        cls,
        plan: ReconfigurationPlan,
        scaffold: Scaffold,
        dead: frozenset[int] = frozenset(),
        method: str = "astar",
        rule: str = DEFAULT_RULE,
    ) -> ReconfigurationSetup:
        """The setup of ``plan`` on its initial ``scaffold`` (module ids as in ``scaffold.world()``)."""
        world = scaffold.world()
        carried = plan.catom_moves(scaffold)
        members: dict[int, list[int]] = defaultdict(list)
        for module, move in sorted(carried.items()):
            members[move].append(module)
        units = tuple(
            Unit(move, tuple(members[move.index]), tuple(world.cell_of(m) for m in members[move.index])) for move in plan.moves
        )
        owner = {c: coord for coord, mm in scaffold.meta_modules.items() for c in mm.cells}
        staying = sorted(m.id for m in world if m.id not in carried and m.id not in dead and owner[m.cell] in plan.target)
        keeper = staying[0] if staying else units[0].leader
        return cls(plan, scaffold.tiling, units, keeper, method, rule)

    @cached_property
    def unit_of(self) -> dict[int, int]:
        """Catom id -> index of the unit move it belongs to."""
        return {m: u.move.index for u in self.units for m in u.members}

    def entry(self, path: tuple[MMCoord, ...], hop: int) -> Cell:
        """Where the unit's Catoms enter ``path[hop]`` (coming from ``path[hop - 1]``)."""
        return self.tiling.meta_module(path[hop]).entry_cell(direction_name(path[hop - 1], path[hop]))

    def hop_task(self, index: int, hop: int) -> StreamTask:
        """Hop ``hop`` of unit ``index``: from ``path[hop]`` into ``path[hop + 1]``, inside the boxes of both."""
        found = self._tasks.get((index, hop))
        if found is not None:
            return found
        unit = self.units[index]
        path, tiling = unit.move.path, self.tiling
        last = hop == len(path) - 2
        finals: tuple[Cell, ...] = ()
        if last:
            target = tiling.meta_module(path[-1], filled=unit.move.kind is MoveKind.FILL)
            finals = target.frame_cells if unit.move.kind is MoveKind.BUILD else target.filling_cells
        found = self._tasks[(index, hop)] = StreamTask(
            tiling.seed(path[hop]),
            box_cells(tiling, path[hop]) | box_cells(tiling, path[hop + 1]),
            sources=unit.cells if hop == 0 else (),
            entry=None if hop == 0 else self.entry(path, hop),
            exit=None if last else self.entry(path, hop + 1),
            finals=finals,
            count=len(unit.members),
        )
        return found

    def n_hops(self, index: int) -> int:
        return len(self.units[index].move.path) - 1


class Sensing(Protocol):
    """The occupancy a Catom planning with A* reads; ``version`` changes whenever a motion happened."""

    world: World
    version: int


# --- the light keeper ---------------------------------------------------------------------------------


class LightKeeper:
    """The MM light of every MM, admitting units in the plan's order (a :class:`LightCoordinator` behind a gate).

    A request to enter MM ``m`` is passed to the light only when every dependency of the move for
    entering ``m`` is met (the units before it in ``m`` have left it, or built it); a request for
    the move's own source also waits for the plan's start dependencies, for the rest of the
    structure to stay connected without the source, and until no adjacent MM is being emptied: a
    dismantle order is found on the frames around the source, which must not fall apart meanwhile.
    """

    def __init__(self, setup: ReconfigurationSetup, node_id: int) -> None:
        self.setup = setup
        self.coordinator = LightCoordinator(setup.tiling, node_id)
        plan = setup.plan
        self.structure: set[MMCoord] = set(plan.initial)
        self.left: dict[int, set[MMCoord]] = defaultdict(set)
        self.done: set[int] = set()
        self.emptying: set[MMCoord] = set()  # sources whose unit has started leaving them
        self.held: list[LightRequest] = []

    def _pending(self, unit: int, mm: MMCoord) -> list[WaitLink]:
        move = self.setup.plan.moves[unit]
        before = None if mm == move.source else mm
        return [
            WaitLink(unit, d.move, d.left, light=False)
            for d in move.after
            if d.before == before and not (d.move in self.done or (d.left is not None and d.left in self.left[d.move]))
        ]

    def _admissible(self, msg: LightRequest) -> bool:
        mm = self.setup.tiling.coord_of(msg.target)
        move = self.setup.plan.moves[msg.unit]
        if self._pending(msg.unit, mm):
            return False
        if mm != move.source or not move.empties_source:
            return True
        return (
            self.coordinator.light.is_green(mm)
            and keeps_connected(self.structure, mm)
            and not any(n in self.emptying for n in mm_neighbours(mm))
        )

    def on_request(self, msg: LightRequest) -> list[LightGrant]:
        if not self._admissible(msg):
            self.held.append(msg)
            return []
        move = self.setup.plan.moves[msg.unit]
        if self.setup.tiling.coord_of(msg.target) == move.source and move.empties_source:
            self.emptying.add(move.source)
        return self.coordinator.handle(msg)

    def on_release(self, msg: LightRelease) -> list[LightGrant]:
        mm = self.setup.tiling.coord_of(msg.target)
        move = self.setup.plan.moves[msg.unit]
        grants = self.coordinator.release(msg.unit, mm)
        self.left[msg.unit].add(mm)
        if mm == move.source and move.empties_source:
            self.structure.discard(mm)
            self.emptying.discard(mm)
        if mm == move.target:
            self.done.add(msg.unit)
            self.structure.add(mm)
        waiting, self.held = self.held, []
        for held in waiting:
            grants += self.on_request(held)
        return grants

    def wait_links(self) -> list[WaitLink]:
        """Who waits for whom at MM level: queued at a red light, or held back by a plan dependency."""
        links = self.coordinator.light.wait_links()
        for msg in self.held:
            links += self._pending(msg.unit, self.setup.tiling.coord_of(msg.target))
        return links


# --- the unit leader ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Order:
    """Tell ``catom`` to go to ``cell`` (step ``step``)."""

    catom: int
    step: int
    cell: Cell


@dataclass(frozen=True)
class LightCall:
    """Ask for (or, with ``release``, give back) the light of ``mm``."""

    mm: MMCoord
    release: bool = False


Action = Order | LightCall


@dataclass
class _Hop:
    task: StreamTask
    plan: StreamPlan | None = None
    queue: list[int] = field(default_factory=list)  # Catoms at the entry, in order of arrival
    started: int = 0  # Catoms given their order of this hop
    passed: int = 0  # non-bridge Catoms that reached the demand
    parked: dict[Cell, int] = field(default_factory=dict)  # bridge cell -> Catom parked there
    unwound: int = 0  # bridges told to leave
    done: int = 0  # Catoms that reached the demand (exit or final cell)
    in_flight: bool = False  # a Catom of this hop is on its way (one at a time: the plan was checked so)
    failed: int = -1  # sensing version at which the last search failed
    backoff: int = 1  # versions to wait before searching again (doubles on each failure)

    @property
    def n_bridges(self) -> int:
        return 0 if self.plan is None else len(self.plan.bridges)

    @property
    def through(self) -> bool:
        """Every Catom that is not a bridge has reached the demand, and every bridge is parked."""
        return self.passed == self.task.count - self.n_bridges and len(self.parked) == self.n_bridges


class UnitLeader:
    """Walks unit ``index`` along its MM path; every method returns the actions to take.

    Lights are asked for one at a time, in path order (a grant then always answers the one request
    out): the two MMs of hop 0 at the start, and the MM after next once a hop has its plan.
    """

    def __init__(self, setup: ReconfigurationSetup, index: int, sensing: Sensing, cache: PlanCache) -> None:
        self.setup = setup
        self.index = index
        self.unit = setup.units[index]
        self.path = self.unit.move.path
        self.sensing = sensing
        self.cache = cache
        self.hops = [_Hop(setup.hop_task(index, h)) for h in range(setup.n_hops(index))]
        self.granted: set[MMCoord] = set()
        self.asked: MMCoord | None = None  # the request out
        self.to_ask: list[MMCoord] = []
        self.settled: set[int] = set()  # members standing still where the plan put them (bridges, final cells)
        self.finished = False

    def _request(self, mm: MMCoord) -> list[Action]:
        if mm in self.granted or mm == self.asked or mm in self.to_ask:
            return []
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
        return self._request(self.path[0]) + self._request(self.path[1])

    def on_grant(self) -> list[Action]:
        """The request out was granted."""
        assert self.asked is not None
        self.granted.add(self.asked)
        self.asked = None
        return self._next_request() + self.advance()

    @property
    def waiting_for_plan(self) -> bool:
        """A hop could start but no plan was found yet: worth trying again once the occupancy changed."""
        return any(hop.plan is None and self._ready(h) for h, hop in enumerate(self.hops))

    def _ready(self, h: int) -> bool:
        hop = self.hops[h]
        lights = self.path[h] in self.granted and self.path[h + 1] in self.granted
        return lights and (h == 0 or bool(hop.queue))

    def _plan(self, h: int) -> StreamPlan | None:
        """Search hop ``h``'s plan on the occupancy of the moment, the unit's moving Catoms taken out."""
        hop, sensing = self.hops[h], self.sensing
        if hop.failed >= 0 and sensing.version < hop.failed + hop.backoff:
            return None
        world = sensing.world
        states = world.states.copy()
        for member in self.unit.members:
            if member not in self.settled:
                states.set(world.cell_of(member), EMPTY)
        upstream = None
        before = self.hops[h - 1] if h else None
        if before is not None and before.plan is not None and before.done < before.task.count:
            parked = before.plan.unwind[before.unwound :]
            for cell in parked:
                states.set(cell, EMPTY)  # the check puts them back where they matter
            passing = before.passed < before.task.count - before.n_bridges
            upstream = Upstream(before.task, parked, passing, hop.task, self.setup.rule)
        check: Check | None = upstream
        if h + 1 < len(self.hops):
            check = Lookahead(hop.task, self.hops[h + 1].task, upstream, self.setup.rule)
        found = self.cache.plan(states, hop.task, check)
        if found is None:
            hop.backoff = 1 if hop.failed < 0 else min(2 * hop.backoff, MAX_BACKOFF)
            hop.failed = sensing.version
        return found

    def advance(self) -> list[Action]:
        """Start what can start: hop plans whose lights are green, then the next Catom of every idle hop."""
        actions: list[Action] = []
        for h, hop in enumerate(self.hops):
            if hop.plan is None and self._ready(h):
                hop.plan = self._plan(h)
                if hop.plan is not None and h + 2 < len(self.path):
                    actions += self._request(self.path[h + 2])
            exit_taken = h + 1 < len(self.hops) and bool(self.hops[h + 1].queue)
            if hop.plan is None or hop.in_flight or exit_taken:
                continue  # one Catom on its way per hop, and only towards a free exit
            if hop.started < hop.task.count and (h == 0 or hop.queue):
                actions.append(self._order_start(h))
            elif hop.through and hop.unwound < hop.n_bridges:
                actions.append(self._order_unwind(h))
        return actions

    def _order_start(self, h: int) -> Order:
        """The order of the next Catom to start hop ``h``: the next source cell of the plan, or the next arrival."""
        hop = self.hops[h]
        assert hop.plan is not None
        slot = hop.started
        hop.started += 1
        hop.in_flight = True
        catom = self.unit.members[self.unit.cells.index(hop.plan.sources[slot])] if h == 0 else hop.queue.pop(0)
        return Order(catom, step_code(h, slot), hop.plan.goal_of(slot, hop.task))

    def _order_unwind(self, h: int) -> Order:
        hop = self.hops[h]
        assert hop.plan is not None
        bridge = hop.plan.unwind[hop.unwound]
        catom = hop.parked[bridge]
        self.settled.discard(catom)
        hop.in_flight = True
        order = Order(catom, step_code(h, hop.task.count + hop.unwound), hop.plan.unwind_goal(bridge, hop.task))
        hop.unwound += 1
        return order

    def on_reached(self, catom: int, step: int) -> list[Action]:
        """``catom`` is where step ``step`` sent it."""
        h, slot = decode_step(step)
        hop = self.hops[h]
        plan, task = hop.plan, hop.task
        assert plan is not None
        hop.in_flight = False
        actions: list[Action] = []
        if slot < hop.n_bridges:
            hop.parked[plan.bridges[slot]] = catom
            self.settled.add(catom)
        elif slot < task.count:
            hop.passed += 1
            actions += self._demand_reached(h, catom, plan.goal_of(slot, task))
        else:
            actions += self._demand_reached(h, catom, plan.unwind_goal(plan.unwind[slot - task.count], task))
        return actions + self.advance()

    def _demand_reached(self, h: int, catom: int, goal: Cell) -> list[Action]:
        hop = self.hops[h]
        hop.done += 1
        actions: list[Action] = []
        if goal == hop.task.exit:
            self.hops[h + 1].queue.append(catom)
        else:
            self.settled.add(catom)
        if hop.done == hop.task.count:
            actions.append(LightCall(self.path[h], release=True))
            if h == len(self.hops) - 1:
                actions.append(LightCall(self.path[h + 1], release=True))
                self.finished = True
        return actions

    def waiting(self) -> list[str]:
        """What this unit waits for, in words (for a deadlock report)."""
        if self.finished:
            return []
        if self.asked is not None:
            return [f"unit {self.index} waits for the light of MM {self.asked}"]
        out = []
        for h, hop in enumerate(self.hops):
            if hop.plan is None and self._ready(h):
                out.append(f"unit {self.index} hop {h} ({self.path[h]} -> {self.path[h + 1]}): no placement found")
            elif hop.plan is not None and hop.done < hop.task.count:
                out.append(
                    f"unit {self.index} hop {h} ({self.path[h]} -> {self.path[h + 1]}): {hop.done}/{hop.task.count} through,"
                    f" {len(hop.parked) - hop.unwound} bridge(s) parked"
                )
        return out


# --- every Catom --------------------------------------------------------------------------------------


@dataclass
class _Leg:
    """The way to the cell of one order."""

    step: int
    goal: Cell
    region: frozenset[Cell]
    blocked: set[tuple[Cell, Cell]] = field(default_factory=set)  # motions the world refused (rules or a fault)
    path: list[Cell] | None = None
    tried: int = -1  # sensing version of the last failed path search
    policy: bool = False  # the policy drives this leg (until it fails)


class ReconfigurationCatom(Catom):
    """One Catom of a reconfiguration run: keeper, leader and unit member as its setup says.

    The harness calls ``on_round`` once per round, after delivering the round's messages (which
    ``on_message`` only queues); the Catom handles them sorted by sender, then acts: a unit Catom
    with a leg asks the world for its next rotation.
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
        super().__init__(transport, node_id, policy, clock, reply_timeout)  # type: ignore[arg-type]
        self.setup = setup
        self.sensing = sensing
        self.rules = motion_rules(setup.rule)
        self.inbox: list[Message] = []
        self.unit = setup.unit_of.get(node_id)
        self.keeper = LightKeeper(setup, node_id) if node_id == setup.keeper else None
        leads = self.unit is not None and setup.units[self.unit].leader == node_id
        self.leader = UnitLeader(setup, self.unit, sensing, cache) if leads and self.unit is not None else None
        self.leg: _Leg | None = None
        self.moving = False  # a motion request is out
        self.motions = 0
        self.policy_legs = 0  # legs the policy started
        self.fallbacks = 0  # ... and A* had to finish
        self._handlers.update(
            {
                Coordinate: self.on_coordinate,
                CoordinateBack: self.on_coordinate_back,
                LightRequest: self.on_light_request,
                LightGrant: self.on_light_grant,
                LightRelease: self.on_light_release,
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
        if self.keeper is not None and msg.level == Level.MM:
            self._keeper_handle(msg)

    def on_light_release(self, msg: LightRelease) -> None:
        if self.keeper is not None and msg.level == Level.MM:
            self._keeper_handle(msg)

    def on_light_grant(self, msg: LightGrant) -> None:
        if self.leader is not None and msg.unit == self.unit and self.leader.asked is not None:
            self._act(self.leader.on_grant())

    def on_coordinate(self, msg: Coordinate) -> None:
        if self.unit is not None and msg.sender == self.setup.units[self.unit].leader:
            self._start_leg(msg.step, msg.cell)

    def on_coordinate_back(self, msg: CoordinateBack) -> None:
        if self.leader is not None and self.setup.unit_of.get(msg.sender) == self.unit:
            self._report(msg.sender, msg.step)

    def _report(self, catom: int, step: int) -> None:
        assert self.leader is not None
        self._act(self.leader.on_reached(catom, step))

    def _tell_leader(self, step: int) -> None:
        assert self.unit is not None
        leader = self.setup.units[self.unit].leader
        if leader == self.node_id:
            self._report(self.node_id, step)
        else:
            self._send(CoordinateBack(step, **self.endpoint.envelope(leader)))

    # --- going somewhere -------------------------------------------------------------------
    def _start_leg(self, step: int, goal: Cell) -> None:
        assert self.unit is not None and self.cell is not None
        self.leg = _Leg(step, goal, self.setup.hop_task(self.unit, decode_step(step)[0]).region)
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
        self._tell_leader(leg.step)

    def _go(self) -> None:
        leg = self.leg
        assert leg is not None and self.cell is not None
        if leg.policy and self.navigator is None:
            budget = RL_SLACK * math.ceil(math.dist(world_position(self.cell, 1.0), world_position(leg.goal, 1.0))) + RL_EXTRA
            self.navigator = Navigator(self.policy, self.cell, leg.goal, budget, self.setup.rule, allowed=leg.region)
        if leg.policy:
            self.moving = True  # until the decision is made; ``_stop`` clears it if no motion comes of it
            self._next_decision()
            return
        found = self._astar_step(leg)
        if found is not None:
            self._request(found.target, found.pivot)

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

    def _astar_step(self, leg: _Leg) -> Motion | None:
        """The next rotation towards the goal on the sensed occupancy, or None to wait for a way."""
        assert self.cell is not None
        states = self.sensing.world.states
        motions = feasible_motions(states, self.rules, self.node_id, self.cell, NO_FAULTS)
        path = leg.path
        if path is None or path[0] != self.cell or not any(m.target == path[1] for m in motions):
            if leg.tried == self.sensing.version:
                return None
            path = leg.path = shortest_path(states, self.rules, self.cell, leg.goal, leg.region, frozenset(leg.blocked))
            if path is None:
                leg.tried = self.sensing.version
                return None
        return next(m for m in motions if m.target == path[1])

    def _request(self, target: Cell, pivot: Cell) -> None:
        self._seq += 1
        self._requested = target
        self.moving = True
        self._send(MotionRequest(self._seq, target, pivot, **self.endpoint.envelope(WORLD_ID)))

    def on_motion_done(self, msg: MotionDone) -> None:
        leg = self.leg
        if msg.sender != WORLD_ID or msg.seq != self._seq or leg is None:
            return
        self.moving = False
        self.motions += 1
        self.cell = msg.cell
        if leg.policy and self.navigator is not None:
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
        if msg.reason in (DenyReason.FAULT, DenyReason.RULES, DenyReason.BAD_PIVOT):
            leg.blocked.add((self.cell, self._requested))
            leg.path = None
            if self.navigator is not None:
                self.navigator.refused(self._requested)
        # otherwise (BUSY, DISCONNECTS, TARGET_OCCUPIED) another Catom is in the way for now: try again next round
