"""Evaluation of navigation agents: the numpy policy and the two A* baselines, with or without faults.

Runs on numpy alone (no torch), so any user can evaluate the shipped policy. Episodes whose faults
make the goal unreachable are counted apart and left out of the success rate: no agent could
succeed there. With a :class:`Router` (a planner's route, computed before the run), the Catom
navigates hop by hop: its question is put towards the next local goal of its plan, the final goal
on the last hop, exactly as it is put towards the goal without one.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

import numpy as np

from ..sim.fault_model import FaultModel
from ..sim.faults import ConnectorFault, DeadModule, Fault, FaultyCell
from ..sim.hop_plan import Router
from ..sim.lattice import Cell
from ..sim.navigation_env import NavigationEnv
from .numpy_policy import NumpyPolicy


class Agent(Protocol):
    name: str

    def begin(self, env: NavigationEnv, info: dict[str, Any]) -> None: ...

    def act(self, env: NavigationEnv, obs: dict[str, np.ndarray], info: dict[str, Any]) -> int | None:
        """The next action, or None to give up (the episode then ends as a failure)."""


class PolicyAgent:
    """The learned policy, deterministic: argmax over the valid actions."""

    def __init__(self, policy: NumpyPolicy, name: str = "policy") -> None:
        self.policy = policy
        self.name = name

    def begin(self, env: NavigationEnv, info: dict[str, Any]) -> None:
        self.policy.check_layout(env.observer.layout)

    def act(self, env: NavigationEnv, obs: dict[str, np.ndarray], info: dict[str, Any]) -> int | None:
        return self.policy.act(obs, env.action_masks())


class _PathFollower:
    """Follows a planned cell path; gives up when the next planned motion is not offered."""

    name = "path"

    def begin(self, env: NavigationEnv, info: dict[str, Any]) -> None:
        self.plan: list[Cell] = self.make_plan(env, info) or []

    def make_plan(self, env: NavigationEnv, info: dict[str, Any]) -> list[Cell] | None:
        raise NotImplementedError

    def act(self, env: NavigationEnv, obs: dict[str, np.ndarray], info: dict[str, Any]) -> int | None:
        here = info["path"][-1]
        if here not in self.plan or self.plan.index(here) + 1 >= len(self.plan):
            return None
        nxt = self.plan[self.plan.index(here) + 1]
        targets = env.current_choices.targets
        if nxt not in targets:
            return None
        action = targets.index(nxt)
        return action if env.action_masks()[action] else None


class BlindAStarAgent(_PathFollower):
    """A* planned once on the fault-free graph and executed blindly: fails at the first broken motion."""

    name = "astar-blind"

    def make_plan(self, env: NavigationEnv, info: dict[str, Any]) -> list[Cell] | None:
        return env.graph.shortest_path(info["goal"], [], info["path"][-1])


class OracleAStarAgent(_PathFollower):
    """A* that knows every fault, replanned each step: the best possible success and length."""

    name = "astar-oracle"

    def make_plan(self, env: NavigationEnv, info: dict[str, Any]) -> list[Cell] | None:
        return env.graph.shortest_path(info["goal"], env.current_faults, info["path"][-1])

    def act(self, env: NavigationEnv, obs: dict[str, np.ndarray], info: dict[str, Any]) -> int | None:
        self.plan = self.make_plan(env, info) or []
        return super().act(env, obs, info)


def run_episode(
    agent: Agent,
    env: NavigationEnv,
    options: dict[str, Any],
    seed: int | None = None,
    router: Router | None = None,
) -> dict[str, Any]:
    """One episode; with a ``router`` the agent is aimed at one local goal of the route's plan at a time.

    The environment follows the plan (:class:`~catomnav.sim.hop_plan.HopPlan`): a hop ends when the
    router says the Catom has arrived (towards this local goal or a later one of the plan, never the
    final goal: the episode ends there). ``info["hops"]`` counts the plan's hops (absent without a router).
    """
    obs, info = env.reset(seed=seed, options={**options, "router": router} if router is not None else options)
    if not env.action_masks().any():  # the faults leave no motion from the start: over before it began
        return {**info, "stuck": True}
    agent.begin(env, info)
    while True:
        action = agent.act(env, obs, info)
        if action is None:
            return {**info, "success": False, "gave_up": True}
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return info


def episode_options(env: NavigationEnv, goal: Cell, rng: np.random.Generator) -> dict[str, Any]:
    """Reset options of one evaluation episode: the goal, and a random start among the goals if asked."""
    options: dict[str, Any] = {"goal": goal, "faults": []}
    if env.start_mode == "goals":
        starts = [g for g in env.goals if g != goal and env.graph.distance(g, goal) is not None]
        options["start"] = starts[int(rng.integers(len(starts)))] if starts else env.scenario.start
    return options


def greedy_paths(agent: Agent, env: NavigationEnv, router: Router | None = None) -> dict[tuple[Cell, Cell], list[Cell]]:
    """The fault-free path ``agent`` takes (along ``router``'s routes, if any) for every (start, goal) pair of the env."""
    starts = env.goals if env.start_mode == "goals" else (env.scenario.start,)
    return {
        (start, goal): greedy_path(agent, env, start, goal, router)
        for goal in env.goals
        for start in starts
        if start != goal and env.graph.distance(start, goal) is not None
    }


def greedy_path(agent: Agent, env: NavigationEnv, start: Cell, goal: Cell, router: Router | None = None) -> list[Cell]:
    """The fault-free path ``agent`` takes from ``start`` to ``goal`` (along ``router``'s route, if any)."""
    return run_episode(agent, env, {"goal": goal, "start": start, "faults": []}, router=router)["path"]


@dataclass
class GoalReport:
    goal: list[int]
    episodes: int
    success_rate: float | None
    mean_length: float | None
    astar_length: int | None
    unreachable: int = 0


@dataclass
class EvaluationReport:
    """The JSON shape of ``catomnav evaluate`` (faults and unreachable only when faults are drawn).

    ``route`` names how the Catom was guided (``direct``: towards the goal only); ``mean_hops`` is the
    planned hops per episode (1 when direct); ``length_ratio`` is the successful episodes' motions over
    the cell-level A* optimum of the same episodes on the true world (with its faults at the start).
    """

    agent: str
    episodes: int
    success_rate: float | None
    mean_length: float | None
    per_goal: list[GoalReport]
    astar_mean_length: float | None
    optimal_goals: int
    faults: dict[str, Any] | None = None
    unreachable: int = 0
    route: str = "direct"
    mean_hops: float | None = None
    length_ratio: float | None = None
    fault_samples: list[list[str]] = field(default_factory=list, repr=False)

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out.pop("fault_samples")
        if self.faults is None:
            out.pop("faults")
            out.pop("unreachable")
        return out


def _mean(values: Sequence[float]) -> float | None:
    return float(np.mean(values)) if len(values) else None


def describe_fault(fault: Fault) -> str:
    if isinstance(fault, ConnectorFault):
        return f"connector {fault.module}:{fault.direction}"
    if isinstance(fault, FaultyCell):
        return "cell {},{},{}".format(*fault.cell)
    assert isinstance(fault, DeadModule)
    return f"module {fault.module}"


def evaluate(
    agent: Agent,
    env: NavigationEnv,
    episodes: int | None = None,
    seed: int = 0,
    fault_model: FaultModel | None = None,
    path_agent: Agent | None = None,
    progress: Callable[[int], None] | None = None,
    router: Router | None = None,
) -> EvaluationReport:
    """Run ``episodes`` episodes cycling over the goals (default: one per goal).

    With ``fault_model`` and the ``on-path`` protocol, faults are drawn on the path that
    ``path_agent`` (default: ``agent``) takes without faults, the paper's protocol; the fault
    draws depend only on ``seed``, so every agent evaluated with the same seed meets the same faults.
    With ``router``, every episode follows the route it plans from its start to its goal.
    """
    goals = list(env.goals)
    n = episodes or len(goals)
    rng = np.random.default_rng(seed)
    records: dict[Cell, list[dict[str, Any]]] = {g: [] for g in goals}
    samples: list[list[str]] = []
    on_path = fault_model is not None and fault_model.protocol == "on-path"
    nominal: dict[tuple[Cell, Cell], list[Cell]] = {}  # the fault-free paths, each pair's computed when first drawn
    for k in range(n):
        goal = goals[k % len(goals)]
        options = episode_options(env, goal, rng)
        start: Cell = tuple(options.get("start", env.scenario.start))  # type: ignore[assignment]
        if on_path and (start, goal) not in nominal and start != goal and env.graph.distance(start, goal) is not None:
            nominal[(start, goal)] = greedy_path(path_agent or agent, env, start, goal, router)
        if fault_model is not None:
            schedule = fault_model.sample(rng, env.graph, start, goal, nominal.get((start, goal)))
            options["faults"] = schedule
            samples.append([describe_fault(f) for f in schedule.all])
        info = run_episode(agent, env, options, seed=seed + k, router=router)
        info["fault_free_length"] = env.graph.distance(start, goal, [])
        records[goal].append(info)
        if progress:
            progress(k + 1)
    per_goal = []
    all_reachable, all_lengths = [], []
    for goal in goals:
        infos = records[goal]
        reachable = [i for i in infos if not i["unreachable"]]
        lengths = [i["motions"] for i in reachable if i["success"]]
        all_reachable += reachable
        all_lengths += lengths
        shortest = [i["fault_free_length"] for i in infos if i["fault_free_length"] is not None]
        per_goal.append(
            GoalReport(
                list(goal),
                len(infos),
                _mean([float(i["success"]) for i in reachable]),
                _mean(lengths),
                (shortest[0] if len(set(shortest)) == 1 else _mean(shortest)) if shortest else None,
                len(infos) - len(reachable),
            )
        )
    successes = [i for i in all_reachable if i["success"]]
    optimum = sum(i["astar_length"] for i in successes)
    optimal = sum(1 for g in per_goal if g.success_rate == 1.0 and g.mean_length == g.astar_length)
    astar = [g.astar_length for g in per_goal if g.astar_length is not None]
    return EvaluationReport(
        agent=agent.name,
        episodes=n,
        success_rate=_mean([float(i["success"]) for i in all_reachable]),
        mean_length=_mean(all_lengths),
        per_goal=per_goal,
        astar_mean_length=_mean(astar),
        optimal_goals=optimal,
        faults=None
        if fault_model is None
        else {"count": fault_model.count, "kind": fault_model.kind, "protocol": fault_model.protocol},
        unreachable=sum(g.unreachable for g in per_goal),
        route="direct" if router is None else router.name,
        mean_hops=_mean([float(i.get("hops", 1)) for i in all_reachable]),
        length_ratio=sum(i["motions"] for i in successes) / optimum if optimum else None,
        fault_samples=samples,
    )
