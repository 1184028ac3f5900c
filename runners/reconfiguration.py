"""A meta-module reconfiguration run: the plan, the firmware on every Catom, the world, in rounds.

One round is the original code's time unit: every Catom performs at most one rotation. A message
takes far less time than a rotation, so the messages Catoms send each other during a round are
answered within it (up to ``MESSAGE_HOPS`` hops: a query and its replies, a report to the leader
and its next order, a light request and its grant); the world's answers to the round's motions
come at the start of the next. A round goes:

1. deliver every message sent in the previous round (the world's answers included);
2. every Catom that got messages handles them without acting yet, and what they tell each other
   about the motions of the last round (reports to the leaders, passed on to the Catoms on their
   way) is delivered and handled, until nothing is left (or ``MESSAGE_HOPS`` times): a Catom acts
   on what it can know of the last round's motions;
3. every Catom that got messages, or has something under way, handles them and acts
   (``ReconfigurationCatom.on_round``) -- the motion requests it sends are for this round; what
   the Catoms send each other meanwhile is delivered, and those that got something act on it,
   until nothing is left (or ``MESSAGE_HOPS`` times);
4. the world carries out the round's motions together (``RoundAuthority.end_round``).

The plan is G3's two-stage max-flow (``planner.maxflow.plan_two_stage``), its global flow the one
that spreads units over the MMs (``flow="spread"``, the default) or the original's Edmonds-Karp
flow (``flow="edmonds-karp"``); the firmware carries it out (``modules.reconfiguration``). When no
Catom has moved for ``stall_rounds`` rounds while units are still pending, the run stops and
reports who waits for whom (``Stall``) instead of hanging.

Transports (``messaging.rounds``): ``memory`` keeps every message in this process; ``zenoh`` sends
every one through Zenoh sessions on loopback (the world on a hub, the Catoms on client sessions) and
ends a round only when all that was sent has arrived. Messages are handled per round and sorted by
sender, so the outcome, the counts included, is the same on both. With ``loss``, the links send a
lost message again at once (``messaging.rounds``): the rounds are those of the run without loss,
and the repeated sends are counted (in the totals and in ``retries``), the same on both transports.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..messaging import NO_LOSS, TRANSPORTS, WORLD_ID, CounterSnapshot, LossModel, result_messages
from ..messaging.rounds import BARRIER_TIMEOUT_S, MemoryRounds, RoundDelivery, ZenohRounds
from ..modules.reconfiguration import (
    METHODS,
    LightKeeper,
    ReconfigurationCatom,
    ReconfigurationSetup,
    ReconfigurationTuning,
    Replan,
)
from ..modules.reconfiguration.crew import Crew
from ..modules.reconfiguration.tuning import DEFAULT_TUNING
from ..modules.runtime import VirtualClock, format_ids
from ..planner.maxflow import plan_two_stage
from ..planner.placement_search import PlanCache
from ..planner.plan import ReconfigurationPlan
from ..policies.numpy_policy import DEFAULT_POLICY, load_policy
from ..sim.cell_guard import CellGuard
from ..sim.faults import FAULT_KINDS, ConnectorFault, DeadModule, Fault, FaultyCell, describe
from ..sim.lattice import Cell, neighbours
from ..sim.reconfiguration_scenarios import (
    ReconfigurationError,
    ReconfigurationScenario,
    get_reconfiguration,
    reconfiguration_from,
)
from ..sim.scaffold import MMCoord, Scaffold
from ..sim.world import World
from ..sim.world_authority import RoundAuthority, is_connected
from .reconfiguration_processes import ProcessCrew
from .remote_hosts import HubNetwork
from .run_id import run_id
from .trace_runs import ReconfigurationTracer

FLOWS = ("spread", "edmonds-karp")  # the global flow of the plan (see ``plan_two_stage``)
FAULT_WHERE = ("crossed", "ends", "anywhere")  # where ``draw_faults`` puts the faults
STALL_ROUNDS = 150
LIVELOCK_ROUNDS = 5 * STALL_ROUNDS  # Catoms moving all that time without one reaching its cell: going round in circles
MESSAGE_HOPS = 8  # a round's module-to-module messages are answered within it, up to this many hops deep
PROGRESS_EVERY = 10  # rounds

RoundProgress = Callable[[int, int, int], None]  # (rounds so far, units moved, units in all)


@dataclass(frozen=True)
class ReconfigureConfig:
    """What to run: a built-in ``scenario``, or ``initial`` and ``target`` MM sets (names or files).

    ``loss``: messages lost on purpose (sent again by the links); ``barrier_timeout``: seconds a Zenoh
    round waits for a message before it counts it late and goes on.
    """

    scenario: str | None = None
    initial: str | None = None
    target: str | None = None
    method: str = "astar"
    transport: str = "memory"
    flow: str = "spread"
    faults: int = 0
    kind: str = "connector"
    fault_where: str = "crossed"  # the MMs the faults are drawn on (``draw_faults``)
    fault_round: int | None = None  # the round the faults appear in (None: before the run starts)
    seed: int = 0
    policy: str = DEFAULT_POLICY
    sessions: int = 2  # zenoh: client sessions the Catoms are spread over
    processes: int | None = None  # zenoh: OS processes hosting the Catoms (None: the Catoms in this process)
    network: HubNetwork | None = None  # with processes: where the hub listens, and the processes other hosts run
    max_rounds: int = 50_000
    stall_rounds: int = STALL_ROUNDS
    verify: bool = False  # check connectivity and collisions after every round (slow on large runs)
    loss: LossModel = NO_LOSS
    barrier_timeout: float = BARRIER_TIMEOUT_S
    tuning: ReconfigurationTuning = DEFAULT_TUNING  # the firmware's and the placement search's tunables

    def __post_init__(self) -> None:
        if (self.scenario is None) == (self.initial is None or self.target is None):
            raise ValueError("give either a scenario or both an initial and a target MM set")
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.flow not in FLOWS:
            raise ValueError(f"flow must be one of {', '.join(FLOWS)}, got {self.flow!r}")
        if self.transport not in TRANSPORTS:
            raise ValueError(f"transport must be one of {', '.join(TRANSPORTS)}, got {self.transport!r}")
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"fault kind must be one of {', '.join(FAULT_KINDS)}, got {self.kind!r}")
        if self.faults < 0:
            raise ValueError("faults must be >= 0")
        if self.fault_where not in FAULT_WHERE:
            raise ValueError(f"fault placement must be one of {', '.join(FAULT_WHERE)}, got {self.fault_where!r}")
        if self.fault_round is not None and not 1 <= self.fault_round <= self.max_rounds:
            raise ValueError(f"the fault round must be in 1..{self.max_rounds}, got {self.fault_round}")
        if self.sessions < 1:
            raise ValueError("sessions must be at least 1")
        if self.processes is not None:
            if self.transport != "zenoh" or self.processes < 1:
                raise ValueError("processes go with the zenoh transport and must be at least 1")
            if self.tuning != DEFAULT_TUNING or self.loss != NO_LOSS:
                raise ValueError("Catoms in their own processes run with the default tuning and no loss")
        if self.network is not None and self.processes is None:
            raise ValueError("--listen, --connect, --zenoh-config and --remote go with --processes N")
        if self.network is not None and self.processes is not None and self.network.remote > self.processes:
            raise ValueError(f"--remote {self.network.remote}: only {self.processes} Catom process(es) in the run")
        if not 0 < self.barrier_timeout <= 3600:
            raise ValueError("the barrier timeout must be in (0, 3600] seconds")

    def scenario_of(self) -> ReconfigurationScenario:
        if self.scenario is not None:
            return get_reconfiguration(self.scenario)
        assert self.initial is not None and self.target is not None
        return reconfiguration_from(self.initial, self.target)


@dataclass(frozen=True)
class Stall:
    """Why a run stopped early: the MM-level waiting cycle if there is one, and what every pending unit waits for."""

    round: int
    deadlock: str | None  # the MM-level waiting cycle, in words
    waiting: tuple[str, ...]
    livelock: bool = False  # Catoms kept moving, but none reached the cell it was sent to

    def __str__(self) -> str:
        if self.livelock:
            head = f"Catoms kept moving, none reaching its cell, for {LIVELOCK_ROUNDS} rounds (stopped at round {self.round})"
        else:
            head = f"no Catom moved for the last rounds (stopped at round {self.round})"
        body = [self.deadlock] if self.deadlock else []
        return "; ".join([head, *body, *self.waiting[:8]])


@dataclass
class ReconfigureResult:
    """The outcome of one run; ``to_json`` is what ``catomnav reconfigure --json`` prints."""

    scenario: str
    method: str
    transport: str
    flow: str
    catoms: int
    units: int
    units_moved: int
    target_reached: bool
    connected: bool
    collisions: int
    iterations: int
    time_steps: int
    motions: int
    messages: CounterSnapshot
    denials: dict[str, int]
    faults: list[str]
    policy_legs: int = 0
    fallbacks: int = 0
    fallback_reasons: dict[str, int] = field(default_factory=dict)  # why the policy handed legs to A*
    fallback_mms: dict[str, int] = field(default_factory=dict)  # ... and in which MM ("x,y,z")
    decisions: int = 0  # views the policy chose on
    forced: int = 0  # motions of policy legs with a single way on (no view asked, no policy needed)
    plans: dict[str, int] = field(default_factory=dict)  # placement searches: solved, cache hits
    stall: Stall | None = None
    target_reachable: bool = True  # no re-plan proved the target out of reach
    replans: list[dict[str, Any]] = field(default_factory=list)  # each re-plan after a closed hop (``replan_json``)
    fault_log: list[dict[str, Any]] = field(default_factory=list)  # per fault: the round it appeared, the round first met
    wall_s: float = 0.0
    loss: float = 0.0  # share of module-to-module messages lost on purpose
    world_loss: float = 0.0  # share of world messages lost on purpose

    @property
    def deadlock(self) -> bool:
        return self.stall is not None

    @property
    def success(self) -> bool:
        return self.target_reached and self.connected and not self.collisions and self.stall is None

    def to_json(self) -> dict[str, Any]:
        m = self.messages
        return {
            "success": self.success,
            "target_reached": self.target_reached,
            "target_reachable": self.target_reachable,
            "replans": len(self.replans),
            "closed_links": self.replans[-1]["closed_links"] if self.replans else [],
            "replan_log": self.replans,
            "collisions": self.collisions,
            "deadlock": self.deadlock,
            "iterations": self.iterations,
            "rounds": self.time_steps,
            "time_steps": self.time_steps,  # the same as rounds, kept for existing readers
            "motions": self.motions,
            "messages": result_messages(m),
            "units_moved": self.units_moved,
            "units": self.units,
            "catoms": self.catoms,
            "scenario": self.scenario,
            "method": self.method,
            "transport": self.transport,
            "flow": self.flow,
            "connected": self.connected,
            "denied": self.denials,
            "faults": self.faults,
            "fault_log": self.fault_log,
            "policy_legs": self.policy_legs,
            "policy_fallbacks": self.fallbacks,
            "policy_fallback_reasons": self.fallback_reasons,
            "policy_fallback_mms": self.fallback_mms,
            "policy_decisions": self.decisions,
            "policy_forced_motions": self.forced,
            "placement_searches": self.plans,
            "stall": None if self.stall is None else str(self.stall),
            "loss": self.loss,
            "world_loss": self.world_loss,
            "wall_s": round(self.wall_s, 3),
        }


class FaultLog:
    """When each fault of a run appeared (round 0: before the start) and when a motion first met it.

    A fault is met by a motion the world refused for a fault that it acts on: a faulty cell the motion
    leaves or enters, a broken connector facing either cell, a dead module next to both (a pivot).
    """

    def __init__(self, faults: list[Fault], world: World) -> None:
        self.faults, self.world = faults, world
        self.appeared: dict[Fault, int] = {}
        self.met: dict[Fault, int] = {}

    def appear(self, at: int) -> None:
        """Every fault appears in round ``at`` (0: before the start)."""
        self.appeared.update(dict.fromkeys(self.faults, at))

    def meet(self, at: int, refused: list[tuple[Cell, Cell]]) -> None:
        """The motions (source, target) refused for a fault in round ``at``."""
        for source, target in refused:
            for fault in self.faults:
                if fault in self.appeared and fault not in self.met and self._acts_on(fault, source, target):
                    self.met[fault] = at

    def _acts_on(self, fault: Fault, source: Cell, target: Cell) -> bool:
        if isinstance(fault, FaultyCell):
            return fault.cell in (source, target)
        cell = self.world.cell_of(fault.module)
        if isinstance(fault, ConnectorFault):
            return neighbours(cell)[fault.direction] in (source, target)
        return cell in neighbours(source) and cell in neighbours(target)

    def to_json(self) -> list[dict[str, Any]]:
        return [{"fault": describe(f), "appeared": self.appeared.get(f), "met": self.met.get(f)} for f in self.faults]


#: Draws with repeats allowed per fault asked for, before the rest is drawn without replacement.
DRAWS_PER_FAULT = 64


def fault_mms(plan: ReconfigurationPlan, where: str) -> list[MMCoord]:
    """The MMs faults are drawn on, all of them MMs that stay (in the initial and the target shape).

    ``crossed``: those the units cross (their frames are the units' pivots); ``ends``: those where
    the units' ways start and end, the first MM each unit enters after its source and the MM that
    builds or fills its target; ``anywhere``: every MM that stays.
    """
    stays = set(plan.target) & set(plan.initial)
    if where == "crossed":
        mms = {m for move in plan.moves for m in move.path[1:-1]}
    elif where == "ends":
        mms = {m for move in plan.moves for m in (move.path[1], move.destination, move.target)}
    else:
        mms = stays
    return sorted(mms & stays)


def draw_faults(
    scaffold: Scaffold,
    plan: ReconfigurationPlan,
    count: int,
    kind: str,
    seed: int,
    where: str = "crossed",
    spare: frozenset[int] = frozenset(),
) -> list[Fault]:
    """``count`` faults of ``kind`` on the MMs ``where`` says (:func:`fault_mms`).

    Connector faults break a connector of such a frame Catom that faces a free cell; dead modules
    are frame Catoms of such MMs; faulty cells are free cells of their pores. A unit's own Catoms
    and the cells it builds are never hit: a fault there would make the target impossible, not
    harder; nor are the ``spare`` modules (the keeper, for faults that appear during the run).
    Each draw picks an MM, then a cell or Catom of it, then a connector; a repeat is drawn
    again. Past ``DRAWS_PER_FAULT * count`` draws the faults still missing are drawn without
    replacement from those not yet drawn, so the draw always ends. More faults than there are
    distinct ones is a :class:`ReconfigurationError`.
    """
    if count == 0:
        return []
    crossed = fault_mms(plan, where)
    if not crossed:
        return []
    choices = _fault_choices(scaffold, plan, crossed, kind, spare)
    candidates = list(dict.fromkeys(f for options, fallback in choices for f in _flatten(options, fallback)))
    if count > len(candidates):
        raise ReconfigurationError(
            f"--faults {count}: only {len(candidates)} distinct {kind} faults lie on the MMs --fault-where {where} names"
        )
    rng = np.random.default_rng(seed)
    faults: dict[Fault, None] = {}
    for _ in range(DRAWS_PER_FAULT * count):
        if len(faults) == count:
            break
        options, fallback = choices[int(rng.integers(len(choices)))]
        fault = _pick(rng, options, fallback)
        faults[fault if isinstance(fault, Fault) else _pick(rng, *fault)] = None
    rest = [f for f in candidates if f not in faults]
    for k in rng.choice(len(rest), size=count - len(faults), replace=False) if len(faults) < count else ():
        faults[rest[int(k)]] = None
    return list(faults)


#: One level of a draw: pick one of the options with a draw, or take the fallback (no draw) if there are none.
_Choice = tuple[list[Any], Any]


def _pick(rng: np.random.Generator, options: list[Any], fallback: Any) -> Any:
    return options[int(rng.integers(len(options)))] if options else fallback


def _flatten(options: list[Any], fallback: Any) -> list[Fault]:
    """Every fault a choice can end in."""
    out: list[Fault] = []
    for option in options or [fallback]:
        out.extend([option] if isinstance(option, Fault) else _flatten(*option))
    return out


def _fault_choices(
    scaffold: Scaffold, plan: ReconfigurationPlan, crossed: list[MMCoord], kind: str, spare: frozenset[int]
) -> list[_Choice]:
    """Per crossed MM, what a draw may pick in it: a free cell of its pores, a frame Catom, then a free connector."""
    world = scaffold.world()
    finals = {c for move in plan.moves for c in scaffold.tiling.meta_module(move.target, True).cells}
    choices: list[_Choice] = []
    for coord in crossed:
        mm = scaffold.meta_modules[coord]
        frame = mm.frame_cells
        if kind == "cell":
            free = sorted(
                c
                for c in {n for f in frame for n in neighbours(f)}
                if not world.is_occupied(c) and c not in finals and scaffold.mm_of_cell(c) == mm.coord
            )
            choices.append(([FaultyCell(c) for c in free], FaultyCell(mm.seed)))
            continue
        modules = [world.module_at(cell) for cell in frame]
        assert all(m is not None for m in modules)
        if kind == "module":
            choices.append(([DeadModule(m) for m in modules if m not in spare], None))
            continue
        per_catom = []
        for cell, module in zip(frame, modules, strict=True):
            free_dirs = [d for d, n in enumerate(neighbours(cell)) if not world.is_occupied(n)]
            per_catom.append(([ConnectorFault(module, d) for d in free_dirs], ConnectorFault(module, 0)))
        choices.append((per_catom, None))
    return choices


def replan_json(replan: Replan, at: int) -> dict[str, Any]:
    """One re-plan as JSON: when, the closed MM links (from, to, why), the stranded units, the flows against the demand.

    ``proven``: even with every undelivered unit back on its source (``free_flow``) the open links cannot deliver the target.
    """
    return {
        "round": at,
        "closed_links": [{"from": list(a), "to": list(b), "reason": reason.name.lower()} for a, b, reason in replan.closed],
        "stranded_units": list(replan.stranded),
        "flow": replan.flow,
        "demand": replan.demand,
        "free_flow": replan.free_flow,
        "proven": replan.proven,
        "target_reachable": replan.reachable,
    }


def target_cells(scaffold: Scaffold, plan: ReconfigurationPlan) -> set[tuple[int, int, int]]:
    """The cells the final shape occupies (the plan's final MMs, filled ones with their filling)."""
    return {c for coord, filled in plan.final.items() for c in scaffold.tiling.meta_module(coord, filled).cells}


class Reconfiguration:
    """One run of ``config``: ``prepare`` (plan, faults, policy: bad input fails here), then ``run``."""

    def __init__(self, config: ReconfigureConfig) -> None:
        self.config = config
        self.scenario: ReconfigurationScenario | None = None
        self.plan: ReconfigurationPlan | None = None
        self.scaffold: Scaffold | None = None
        self.faults: list[Fault] = []
        self.catoms: list[ReconfigurationCatom] = []
        self.authority: RoundAuthority | None = None
        self.processes: ProcessCrew | None = None  # with ``config.processes``: the Catom processes of the run
        self.world: World | None = None
        self.initial_world: World | None = None

    def prepare(self) -> None:
        config = self.config
        self.scenario = config.scenario_of()
        self.plan = plan_two_stage(self.scenario.initial, self.scenario.target, spread=config.flow == "spread")
        self.scaffold = self.scenario.initial_scaffold()
        # faults that appear during the run spare the keeper (the one Catom every unit talks to)
        spare = frozenset({ReconfigurationSetup.of(self.plan, self.scaffold).keeper}) if config.fault_round else frozenset()
        self.faults = draw_faults(self.scaffold, self.plan, config.faults, config.kind, config.seed, config.fault_where, spare)
        self.policy = load_policy(config.policy) if config.method == "rl" else None

    def run(self, progress: RoundProgress | None = None, tracer: ReconfigurationTracer | None = None) -> ReconfigureResult:
        """Carry the plan out; ``progress`` hears how it goes every ``PROGRESS_EVERY`` rounds, ``tracer`` every round."""
        if self.plan is None:
            self.prepare()
        scenario, plan, config = self.scenario, self.plan, self.config
        assert scenario is not None and plan is not None
        began = time.perf_counter()
        scaffold = self.scaffold
        assert scaffold is not None
        world = scaffold.world()
        at_start = self.faults if config.fault_round is None else []
        world.set_faults(at_start)
        self.world = world
        self.initial_world = world.copy()
        dead = frozenset(f.module for f in at_start if isinstance(f, DeadModule))
        setup = ReconfigurationSetup.of(plan, scaffold, dead, config.method, tuning=config.tuning)
        run = run_id()  # the same length on every transport, so byte counts agree
        if config.processes is not None:
            result = self._in_processes(run, world, setup, dead, began, progress, tracer)
            if tracer is not None:
                tracer.end(result.to_json())
            return result
        delivery: RoundDelivery = (
            ZenohRounds(run, config.sessions, config.loss, config.barrier_timeout)
            if config.transport == "zenoh"
            else MemoryRounds(run, config.loss)
        )
        try:
            authority = self.authority = RoundAuthority(
                delivery.transport_for(WORLD_ID), world, CellGuard(), verify=config.verify
            )
            cache = PlanCache(setup.rule, setup.tuning.search)
            clock = VirtualClock()
            self.catoms = [
                ReconfigurationCatom(delivery.transport_for(node), node, self.policy, clock, setup, cache)
                for node in sorted(authority.live)
            ]
            result = self._run(LocalCrew(delivery, self.catoms, cache), authority, setup, began, progress, tracer)
        finally:
            delivery.close()
        if tracer is not None:
            tracer.end(result.to_json())
        return result

    def _in_processes(
        self,
        run: str,
        world: World,
        setup: ReconfigurationSetup,
        dead: frozenset[int],
        began: float,
        progress: RoundProgress | None,
        tracer: ReconfigurationTracer | None,
    ) -> ReconfigureResult:
        config = self.config
        live = sorted(frozenset(world.ids) - dead)
        assert config.processes is not None
        crew = self.processes = ProcessCrew(run, live, config.processes, config.network)
        try:
            authority = self.authority = RoundAuthority(crew.transport, world, CellGuard(), verify=config.verify)
            crew.spawn(self._host_args(dead))
            return self._run(crew, authority, setup, began, progress, tracer)
        finally:
            crew.close()

    def _host_args(self, dead: frozenset[int]) -> list[str]:
        """What a Catom process is given to compute the same set-up: the shapes, the flow, the method, the policy."""
        config = self.config
        if config.scenario:
            shapes = ["--scenario", config.scenario]
        else:
            shapes = ["--initial", str(config.initial), "--target", str(config.target)]
        policy = config.policy if config.policy == DEFAULT_POLICY else str(Path(config.policy).resolve())
        args = [*shapes, "--flow", config.flow, "--method", config.method, "--policy", policy]
        return args + (["--dead", format_ids(sorted(dead))] if dead else [])

    def _run(
        self,
        crew: Crew_,
        authority: RoundAuthority,
        setup: ReconfigurationSetup,
        began: float,
        progress: RoundProgress | None,
        tracer: ReconfigurationTracer | None,
    ) -> ReconfigureResult:
        scenario, plan, config, scaffold = self.scenario, self.plan, self.config, self.scaffold
        assert scenario is not None and plan is not None and scaffold is not None
        world = authority.world
        if tracer is not None:
            tracer.begin(scenario.name, config.method, config.transport, world, setup, self.faults)
        crew.start()
        crew.deliver_world()
        authority.start()
        units = len(plan.moves)
        keeper = crew.keeper  # the keeper's light, when it is hosted in this process
        replanned: list[int] = []  # the round of each re-plan
        stall: Stall | None = None
        quiet = 0
        rounds = 0
        arrivals, arrived_at = 0, 0  # legs ended so far, and the round the last one did
        log = FaultLog(self.faults, world)
        if config.fault_round is None:
            log.appear(0)
        while crew.finished < units and rounds < config.max_rounds:
            rounds += 1
            if rounds == config.fault_round:
                for fault in self.faults:
                    authority.strike(fault)
                log.appear(rounds)
            for act in (False, True):  # first hear what the last round changed, then act on it
                crew.wave(deliver=not act, busy=True, act=act)
                for _ in range(MESSAGE_HOPS):
                    if not crew.wave(deliver=True, busy=False, act=act):
                        break
            crew.deliver_world()
            crew.bury(authority)
            if keeper is not None:
                replanned += [rounds] * (len(keeper.replans) - len(replanned))
                if keeper.unreachable:
                    break  # an honest end: the keeper proved the target out of reach
            moved = authority.end_round()
            log.meet(rounds, authority.tally.faulted)
            if tracer is not None:
                tracer.round(rounds, moved, crew.snapshot, authority.tally.denials, crew.finished)
            authority.tally.faulted.clear()
            if moved:
                quiet = 0
            else:
                quiet += 1
            if quiet >= config.stall_rounds:
                stall = self._stall(crew, rounds - quiet)
                break
            ended = crew.arrivals
            if ended != arrivals:
                arrivals, arrived_at = ended, rounds
            elif rounds - arrived_at >= LIVELOCK_ROUNDS:
                stall = self._stall(crew, rounds, livelock=True)
                break
            if progress is not None and rounds % PROGRESS_EVERY == 0:
                progress(rounds, crew.finished, units)
        else:
            if crew.finished < units and not (keeper is not None and keeper.unreachable):
                stall = self._stall(crew, rounds - quiet)
        time_steps = stall.round if stall else rounds
        tally = authority.tally
        finished = crew.finished
        tallies, counts, plans = crew.end()
        return ReconfigureResult(
            scenario=scenario.name,
            method=config.method,
            transport=config.transport,
            flow=config.flow,
            catoms=len(world),
            units=units,
            units_moved=finished,
            target_reached=set(world.cells) == target_cells(scaffold, plan),
            connected=is_connected(world),
            collisions=tally.collisions,
            iterations=len(plan.iterations),
            time_steps=time_steps,
            motions=tally.motions,
            messages=counts,
            denials=dict(tally.denials),
            faults=[describe(f) for f in self.faults]
            + [f"dead: {format_ids(crew.buried)} (their process ended)"] * bool(crew.buried),
            policy_legs=tallies["policy_legs"],
            fallbacks=tallies["fallbacks"],
            fallback_reasons=dict(sorted(tallies["fallback_reasons"].items())),
            fallback_mms=dict(sorted(tallies["fallback_mms"].items(), key=lambda kv: tuple(map(int, kv[0].split(","))))),
            decisions=tallies["decisions"],
            forced=tallies["forced"],
            fault_log=log.to_json(),
            plans={"searched": plans[0], "cached": plans[1]},
            stall=stall,
            target_reachable=not (keeper is not None and keeper.unreachable),
            replans=[] if keeper is None else [replan_json(r, at) for r, at in zip(keeper.replans, replanned, strict=True)],
            wall_s=time.perf_counter() - began,
            loss=config.loss.module,
            world_loss=config.loss.world,
        )

    def _stall(self, crew: Crew_, at: int, livelock: bool = False) -> Stall:
        told = crew.waiting()
        causes = told["under_way"] + told["stuck"] + told["for_light"]  # the cause first, then who waits
        return Stall(at, told["deadlock"], tuple(causes), livelock)


class LocalCrew:
    """The Catoms of a run in this process, on ``delivery`` (in memory, or on Zenoh sessions of this process)."""

    def __init__(self, delivery: RoundDelivery, catoms: list[ReconfigurationCatom], cache: PlanCache) -> None:
        self.delivery = delivery
        self.crew = Crew(catoms)
        self.cache = cache
        self.buried: list[int] = []

    def start(self) -> None:
        self.delivery.wait_ready()
        for catom in self.crew.catoms:
            catom.startup()

    def wave(self, deliver: bool, busy: bool, act: bool) -> int:
        handed = self.delivery.deliver_modules() if deliver else 0
        self.crew.wave(busy, act)
        return handed

    def deliver_world(self) -> int:
        return self.delivery.deliver_world()

    def bury(self, authority: RoundAuthority) -> list[int]:
        return []  # Catoms in this process end with it

    @property
    def arrivals(self) -> int:
        return self.crew.arrivals

    @property
    def finished(self) -> int:
        return self.crew.finished

    def waiting(self) -> dict[str, Any]:
        return self.crew.waiting()

    def end(self) -> tuple[dict[str, Any], CounterSnapshot, list[int]]:
        return self.crew.tallies(), self.delivery.snapshot(), [self.cache.misses, self.cache.hits]

    def snapshot(self) -> CounterSnapshot:
        """The counts so far (a trace's per-round messages)."""
        return self.delivery.snapshot()

    @property
    def keeper(self) -> LightKeeper | None:
        return next((c.keeper for c in self.crew.catoms if c.keeper is not None), None)


Crew_ = LocalCrew | ProcessCrew  # the Catoms of a run, wherever they run


def run_reconfiguration(config: ReconfigureConfig) -> ReconfigureResult:
    return Reconfiguration(config).run()
