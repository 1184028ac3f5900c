"""The comparison harness: the learned firmware against the gather-graph A* baselines, on the same episodes.

For each scenario and fault level, :func:`compare_episodes` draws the episodes once: start and goal
(the scenario's start and its goals in turn for ``paper-3mm``, the paper's protocol; random pairs of
a generated scaffold's goals otherwise, or pairs of nearest goals, so that the navigation keeps its
length as the structure grows), the faults present at the start and those appearing on the
way. Every method then runs every episode through the firmware (``catomnav.runners.launch``: the world
authority and one firmware actor per Catom, in memory or over Zenoh), so that all of them meet the
same goals and the same faults, and every message is counted by the transport.

Per method and fault level a row gives the success rate, the mean motions of the successful runs,
and per navigation (successful or not) the module-to-module messages and their bytes and, in
memory, the message rounds from START to the mover's STOP (latency; Zenoh has no rounds, the column
is then None). Episodes whose goal cannot be reached once every fault of their schedule is present
are counted apart (``unreachable``) and left out of every mean: no method could be sure to succeed.

The same seed gives the same episodes, and the same table on both transports except for two things
the order of arrival decides over Zenoh: the bytes of a gather (each record travels up its depth in
the echo tree, see ``catomnav.modules.gather_navigator``) and the rounds (not measured there).
Message counts do not depend on it, unless the gather's records travel one by one
(``gather_replies="per-record"``: one message per record and hop, so the tree decides the count).

With ``route="mm"`` the learned firmware navigates hop by hop along the planner's meta-module route
(handed over before the run; see ``catomnav.modules.route_repair``), and episodes whose start and goal
no route of lone-Catom hops joins (on the structure as built) are counted apart as unreachable; the
baselines plan as without a route (each row says its ``route``).

With ``loss``/``world_loss`` every run loses messages on purpose, episode ``k`` of a fault level with
the loss seed drawn from ``(seed, k)``; the rows then also give the messages dropped (by reason) and
sent again (by kind), summed over the row's runs. The gather baselines' retries are timed, so under
loss their counts, too, depend on the order of arrival over Zenoh (see docs/message-loss.md).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..messaging import TRANSPORTS, LossModel
from ..modules.gather_navigator import GATHER_REGIONS, METHODS, PilotSettings
from ..modules.route_repair import hop_graph_of
from ..planner.mm_route import HopGraph, NoRouteError
from ..planner.route_plan import ROUTES
from ..policies.evaluation import episode_options
from ..policies.numpy_policy import DEFAULT_POLICY, NumpyPolicy, load_policy
from ..sim.fault_model import PROTOCOLS, FaultModel, FaultSchedule
from ..sim.faults import FAULT_KINDS
from ..sim.lattice import Cell
from ..sim.navigation_env import NavigationEnv
from ..sim.scenarios import get_scenario
from .episode import Episode
from .launch import Launcher
from .launch_config import LaunchConfig
from .launch_result import LaunchResult
from .trace_runs import NavigationTracer

STARTS = ("auto", "fixed", "goals", "near")
GATHERING = ("gather-astar", "local-repair")  # the methods that gather, once per gather region
Progress = Callable[[int, int, str], None]  # (runs done, runs in all, what runs now)


@dataclass(frozen=True)
class CompareConfig:
    """What to compare. ``episodes`` per scenario and fault level (None: one per goal of the scenario);
    ``start``: ``fixed`` (the scenario's start), ``goals`` (random start among the goals), ``near`` (a
    random start among the goals nearest the goal: a navigation of the same length whatever the size
    of the structure), or ``auto`` (fixed for ``paper-3mm``, goals for the generated scaffolds)."""

    scenarios: tuple[str, ...] = ("paper-3mm",)
    faults: tuple[int, ...] = (0, 1, 2, 3)
    kind: str = "connector"
    protocol: str = "on-path"
    mid_episode: float = 0.0
    episodes: int | None = None
    methods: tuple[str, ...] = METHODS
    start: str = "auto"
    transport: str = "memory"
    processes: int | None = None
    seed: int = 0
    policy: str = DEFAULT_POLICY
    max_steps: int = 50
    gather_radius: int | None = None
    repair_radius: int = 1
    gather_replies: str = "aggregated"
    timeout: float = 120.0
    loss: float = 0.0  # fraction of module-to-module messages lost
    world_loss: float = 0.0  # ... of messages between the world and the Catoms
    route: str = "direct"  # how the learned firmware is guided (``ROUTES``)
    gather_regions: tuple[str, ...] = ("whole",)  # what the gather baselines' gathers cover; "section" needs route "mm"

    def __post_init__(self) -> None:
        checks = [
            (bool(self.scenarios), "give at least one scenario"),
            (bool(self.faults) and min(self.faults) >= 0, "fault counts must be >= 0"),
            (self.kind in (*FAULT_KINDS, "mixed"), f"fault kind must be one of {', '.join(FAULT_KINDS)} or mixed"),
            (self.protocol in PROTOCOLS, f"fault protocol must be one of {', '.join(PROTOCOLS)}"),
            (bool(self.methods) and set(self.methods) <= set(METHODS), f"methods must be among {', '.join(METHODS)}"),
            (self.start in STARTS, f"start must be one of {', '.join(STARTS)}"),
            (self.episodes is None or self.episodes >= 1, "episodes must be at least 1"),
            (self.transport in TRANSPORTS, f"transport must be one of {', '.join(TRANSPORTS)}"),
            (self.processes is None or self.transport == "zenoh", "processes go with the zenoh transport"),
            (self.route in ROUTES, f"route must be one of {', '.join(ROUTES)}"),
            (
                bool(self.gather_regions) and set(self.gather_regions) <= set(GATHER_REGIONS),
                f"gather regions must be among {', '.join(GATHER_REGIONS)}",
            ),
            ("section" not in self.gather_regions or self.route == "mm", "a gather per section goes with route mm"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(message)
        self.launch_config(self.methods[0], self.scenarios[0])  # the launcher's and the pilot's own checks

    def variants(self) -> list[tuple[str, str | None]]:
        """Every method to run, with its gather region (the gather baselines once per region, the others once)."""
        return [(m, r) for m in self.methods for r in (self.gather_regions if m in GATHERING else (None,))]

    def launch_config(self, method: str, scenario: str, region: str | None = None) -> LaunchConfig:
        return LaunchConfig(
            scenario=scenario,
            policy=self.policy,
            transport=self.transport,
            processes=self.processes,
            kind=self.kind,
            protocol=self.protocol,
            mid_episode=self.mid_episode,
            seed=self.seed,
            max_steps=self.max_steps,
            timeout=self.timeout,
            pilot=PilotSettings(
                method,
                self.gather_radius,
                self.repair_radius,
                gather_replies=self.gather_replies,
                gather_region=region or "whole",
            ),
            loss=LossModel(self.loss, self.world_loss, self.seed),
            route=self.route_of(method, region),
        )

    def route_of(self, method: str, region: str | None = None) -> str:
        """The route ``method`` follows: the learned firmware's is ``route``, a gather per section's too; the other
        baselines plan the whole way."""
        return self.route if method == "rl" or region == "section" else "direct"

    def loss_for(self, episode: int) -> LossModel:
        """The loss model of episode number ``episode`` (its own seed, so episodes do not lose alike)."""
        seed = int(np.random.SeedSequence([self.seed, episode]).generate_state(1, np.uint64)[0] >> np.uint64(1))
        return LossModel(self.loss, self.world_loss, seed)

    def start_mode(self, scenario: str) -> str:
        """The environment's start mode (``near`` draws among the goals too)."""
        if self.start == "auto":
            return "fixed" if scenario == "paper-3mm" else "goals"
        return "goals" if self.start == "near" else self.start


def nearest_start(env: NavigationEnv, goal: Cell, rng: np.random.Generator) -> Cell:
    """A random one of the goals at the smallest motion distance from ``goal`` (the scenario's start if none)."""
    distances = {g: env.graph.distance(g, goal) for g in env.goals if g != goal}
    reachable = {g: d for g, d in distances.items() if d is not None}
    if not reachable:
        return env.scenario.start
    least = min(reachable.values())
    nearest = sorted(g for g, d in reachable.items() if d == least)
    return nearest[int(rng.integers(len(nearest)))]


def compare_episodes(env: NavigationEnv, config: CompareConfig, count: int) -> tuple[list[Episode], int]:
    """The episodes of one scenario (``env``) and fault count, and how many of them were unreachable (dropped).

    Starts and goals come from the seed alone, so every fault level has the same ones; the faults
    from the seed and the count.
    """
    pairs = np.random.default_rng(config.seed)
    draws = np.random.default_rng([config.seed, count])
    model = FaultModel(count, config.kind, config.protocol, config.mid_episode) if count else None
    episodes, unreachable = [], 0
    hops = hop_graph_of(env.scenario.name) if config.route == "mm" else None
    for k in range(config.episodes or len(env.goals)):
        goal = env.goals[k % len(env.goals)]
        if config.start == "near":
            start = nearest_start(env, goal, pairs)
        else:
            start = tuple(episode_options(env, goal, pairs).get("start", env.scenario.start))
        schedule = model.sample(draws, env.graph, start, goal) if model else FaultSchedule()  # type: ignore[arg-type]
        if env.graph.distance(start, goal, schedule.all) is None or (hops is not None and not _routed(hops, start, goal)):  # type: ignore[arg-type]
            unreachable += 1
            continue
        episodes.append(Episode(env.scenario, goal, schedule.initial, schedule.appearing, start))  # type: ignore[arg-type]
    return episodes, unreachable


def _routed(hops: HopGraph, start: Cell, goal: Cell) -> bool:
    """Whether a route of lone-Catom hops joins ``start`` to ``goal`` on the structure as built."""
    try:
        hops.local_goals(start, goal)
    except NoRouteError:
        return False
    return True


def _mean(values: Sequence[float]) -> float | None:
    return round(float(np.mean(values)), 4) if len(values) else None


def summarise(
    scenario: str, catoms: int, method: str, faults: int, results: Sequence[LaunchResult], unreachable: int
) -> dict[str, Any]:
    """One row of the table (see the module docstring); ``messages_per_motion`` is over all motions made."""
    m2m = [r.messages["module_to_module"] for r in results]
    motions = sum(r.motions for r in results)
    rounds = [r.rounds for r in results]
    return {
        "scenario": scenario,
        "catoms": catoms,
        "method": method,
        "faults": faults,
        "episodes": len(results),
        "unreachable": unreachable,
        "success_rate": _mean([float(r.success) for r in results]),
        "mean_length": _mean([r.motions for r in results if r.success]),
        "mean_messages": _mean(m2m),
        "mean_bytes": _mean([r.messages["bytes_module_to_module"] for r in results]),
        "mean_rounds": None if None in rounds else _mean(rounds),  # type: ignore[arg-type]
        "messages_per_motion": round(sum(m2m) / motions, 4) if motions else None,
        "outcomes": dict(sorted(Counter(r.reason for r in results).items())),
        "route_repairs": sum(r.messages["by_kind"].get("HopClosed", 0) for r in results),
        "dropped": _sum_tables(r.messages["dropped"] for r in results),
        "retries": _sum_tables(r.messages["retries"] for r in results),
    }


def row_label(row: Mapping[str, Any]) -> str:
    """A row's method, with its route and gather region when they are not the default (``rl (route mm)``)."""
    extra = [f"route {row['route']}"] if row.get("route", "direct") != "direct" else []
    extra += [f"{row['gather_region']} gather"] if row.get("gather_region") not in (None, "whole") else []
    return f"{row['method']} ({', '.join(extra)})" if extra else str(row["method"])


def _sum_tables(tables: Iterable[dict[str, int]]) -> dict[str, int]:
    total: Counter[str] = Counter()
    for table in tables:
        total.update(table)
    return dict(sorted(total.items()))


def run_compare(
    config: CompareConfig,
    progress: Progress | None = None,
    policy: NumpyPolicy | None = None,
    tracer: NavigationTracer | None = None,
) -> dict[str, Any]:
    """Run every method on the same episodes; the JSON of ``catomnav compare`` (``rows`` and what was run).

    ``progress(done, total, what)`` is called before each run; ``policy``: ``config.policy`` already loaded;
    ``tracer`` traces every run, one episode after the other.
    Raises ``LaunchError`` if a run cannot complete.
    """
    policy = policy or load_policy(config.policy, config.route)
    plan = []
    for name in config.scenarios:
        scenario = get_scenario(name)
        env = NavigationEnv(scenario, start=config.start_mode(name), max_steps=config.max_steps)
        plan.append((scenario, {count: compare_episodes(env, config, count) for count in config.faults}))
    total = sum(len(episodes) for _, by_count in plan for episodes, _ in by_count.values()) * len(config.variants())
    rows, done = [], 0
    for scenario, by_count in plan:  # over Zenoh, each run opens its own hub, closed to the others
        for count, (episodes, unreachable) in by_count.items():
            for method, region in config.variants():
                launch = config.launch_config(method, scenario.name, region)
                results = []
                for k, episode in enumerate(episodes):
                    if progress:
                        progress(done, total, f"{scenario.name}, {count} fault(s), {method}{f' ({region})' if region else ''}")
                    run = replace(launch, loss=config.loss_for(k)) if launch.loss.active else launch
                    results.append(Launcher(run, episode=episode, policy=policy, tracer=tracer).run())
                    done += 1
                row = summarise(scenario.name, len(scenario.base_world), method, count, results, unreachable)
                rows.append({**row, "route": config.route_of(method, region), "gather_region": region})
    return {
        "scenarios": list(config.scenarios),
        "methods": list(config.methods),
        "kind": config.kind,
        "protocol": config.protocol,
        "mid_episode": config.mid_episode,
        "transport": config.transport,
        "seed": config.seed,
        "gather_replies": config.gather_replies,
        "route": config.route,
        "gather_regions": list(config.gather_regions),
        "loss": config.loss,
        "world_loss": config.world_loss,
        "rows": rows,
    }
