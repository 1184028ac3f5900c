"""``catomnav evaluate``: success and path length of a policy (and the A* baselines), with or without faults."""

from __future__ import annotations

import argparse
from typing import Any

from ..console import (
    UsageError,
    add_csv_argument,
    add_fault_placement_arguments,
    as_usage_error,
    cell_key,
    episodes,
    fault_count,
    int_range,
    max_steps,
    print_json,
    schema_id,
    seed,
    stdout,
    table,
    write_csv,
)
from ..console import progress as progress_bar
from ..planner.mm_route import HopGraph, NoRouteError
from ..policies.evaluation import BlindAStarAgent, EvaluationReport, OracleAStarAgent, PolicyAgent, evaluate
from ..policies.multi_evaluation import DEFAULT_EPISODES, IndependentAStarAgents, SharedPolicyAgent, evaluate_multi
from ..policies.numpy_policy import load_policy
from ..sim.fault_model import FaultModel
from ..sim.multi_navigation_env import MultiNavigationEnv
from ..sim.navigation_env import NavigationEnv


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "evaluate",
        help="evaluate a policy greedily on a scenario's goals, optionally with random faults",
        description="Run the policy (the numpy firmware form; no torch needed) deterministically on the scenario's"
        " goals. With --faults, faults are drawn per episode (the paper's protocol: on the path the policy takes"
        " without faults); episodes whose faults make the goal unreachable are counted apart.",
    )
    p.add_argument("--scenario", default="paper-3mm", help="scenario (default: paper-3mm)")
    p.add_argument(
        "--policy",
        default="default",
        help="policy.npz, a training run directory, or 'default' (shipped; with --route mm the hop-trained one)",
    )
    p.add_argument("--episodes", type=episodes, help="number of episodes, cycling over the goals (default: one per goal)")
    p.add_argument("--seed", type=seed, default=0, help="seed of starts and fault draws (default: 0)")
    p.add_argument("--start", choices=("fixed", "goals"), default="fixed", help="the scenario's start, or random goals")
    p.add_argument("--max-steps", type=max_steps, default=50, help="step limit of an episode (default: 50)")
    p.add_argument("--faults", type=fault_count, default=0, metavar="K", help="faults per episode (default: 0)")
    add_fault_placement_arguments(p)
    p.add_argument(
        "--route",
        choices=("direct", "mm"),
        default="direct",
        help="direct: towards the goal (default); mm: hop by hop along the planner's meta-module route (scaffolds only)",
    )
    p.add_argument("--baselines", action="store_true", help="also evaluate blind A* and oracle A* on the same episodes")
    p.add_argument("--json", action="store_true", help="print JSON instead of tables")
    add_csv_argument(p, "one row per agent and goal (with --multi-agent: one row per agent)")
    p.add_argument(
        "--multi-agent",
        action="store_true",
        help="PettingZoo form: --agents Catoms at once, the policy shared by all, against independent A* agents"
        " (--start goals: agents placed at random)",
    )
    p.add_argument(
        "--agents", type=int_range(1, 1_000), metavar="N", help="Catoms navigating at once, with --multi-agent (default: 4)"
    )
    p.set_defaults(run=run)


def evaluate_agents(args: argparse.Namespace) -> list[EvaluationReport]:
    policy = PolicyAgent(load_policy(args.policy, args.route))
    env = NavigationEnv(args.scenario, start=args.start, layout=policy.policy.layout.name, max_steps=args.max_steps)
    router = None
    if args.route == "mm":
        if env.scenario.scaffold is None:
            raise UsageError(f"--route mm needs a scenario made of meta-modules; {args.scenario} has none")
        router = HopGraph.build(env.scenario.scaffold, env.graph)
    faults = FaultModel(args.faults, args.kind, args.protocol, args.mid_episode) if args.faults else None
    agents: list[Any] = [policy]
    if args.baselines:
        agents += [BlindAStarAgent(), OracleAStarAgent()]
    n = args.episodes or len(env.goals)
    reports = []
    with progress_bar(quiet=n * len(agents) < 200) as progress, as_usage_error(NoRouteError):
        for agent in agents:
            task = progress.add_task(f"evaluating {agent.name}", total=n)
            reports.append(
                evaluate(
                    agent,
                    env,
                    n,
                    args.seed,
                    faults,
                    path_agent=policy,
                    progress=lambda k, task=task: progress.update(task, completed=k),
                    router=router,
                )
            )
    return reports


def run(args: argparse.Namespace) -> int:
    if args.multi_agent:
        return run_multi_agent(args)
    if args.agents is not None:
        raise UsageError("--agents needs --multi-agent")
    reports = evaluate_agents(args)
    main = reports[0]
    if args.csv:
        write_csv(args.csv, [{"agent": r.agent, **goal} for r in reports for goal in r.to_json()["per_goal"]])
    if args.json:
        out = main.to_json()
        if len(reports) > 1:
            out["baselines"] = {r.agent: r.to_json() for r in reports[1:]}
        print_json(out, schema=schema_id("evaluate"))
        return 0
    rows = [
        (cell_key(g.goal), g.episodes, _pct(g.success_rate), _num(g.mean_length), g.astar_length, g.unreachable)
        for g in main.per_goal
    ]
    stdout.print(
        table(f"{args.policy} on {args.scenario}", ["goal", "episodes", "success", "mean length", "A*", "unreachable"], rows)
    )
    summary = [
        (
            r.agent,
            r.episodes,
            _pct(r.success_rate),
            _num(r.mean_length),
            _num(r.astar_mean_length),
            r.optimal_goals,
            r.unreachable,
        )
        for r in reports
    ]
    title = "summary" + (f" ({args.faults} {args.kind} fault(s), {args.protocol})" if args.faults else "")
    columns = ["agent", "episodes", "success", "mean length", "A* mean", "optimal goals", "unreachable"]
    if args.route != "direct":
        title += f", route {args.route}"
        columns += ["mean hops", "vs A*"]
        summary = [(*row, _num(r.mean_hops), _num(r.length_ratio)) for row, r in zip(summary, reports, strict=True)]
    stdout.print(table(title, columns, summary))
    return 0


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{value:.1%}"


def _num(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def run_multi_agent(args: argparse.Namespace) -> int:
    """``evaluate --multi-agent``: the shared policy and independent A* agents on the same seeded episodes."""
    agents = 4 if args.agents is None else args.agents
    if args.route != "direct":
        raise UsageError("--route mm does not apply to --multi-agent")
    if args.faults or args.baselines:
        raise UsageError("--faults and --baselines do not apply to --multi-agent (the A* baseline is always run)")
    policy = load_policy(args.policy)
    start = "fixed" if args.start == "fixed" else "random"
    with as_usage_error():  # no room for that many Catoms
        env = MultiNavigationEnv(args.scenario, agents, start=start, max_steps=args.max_steps, layout=policy.layout.name)
    n = args.episodes or DEFAULT_EPISODES
    reports = []
    with progress_bar(quiet=n < 20) as progress:
        for agent in (SharedPolicyAgent(policy), IndependentAStarAgents()):
            task = progress.add_task(f"evaluating {agent.name}", total=n)
            reports.append(evaluate_multi(agent, env, n, args.seed, lambda k, task=task: progress.update(task, completed=k)))
    shared, baseline = reports
    if args.csv:
        write_csv(args.csv, [{"agent": r.agent, **r.to_json()} for r in reports])
    if args.json:
        print_json({**shared.to_json(), "baseline": baseline.to_json()}, schema=schema_id("evaluate-multi-agent"))
        return 0
    rows = [
        (
            f"{args.policy} (shared)" if r is shared else "independent A*",
            r.episodes,
            _pct(r.success_rate),
            _pct(r.all_arrived),
            _num(r.makespan),
            _num(r.sum_of_motions),
            _num(r.conflicts),
        )
        for r in reports
    ]
    columns = ["agent", "episodes", "success", "all arrived", "makespan", "motions", "conflicts"]
    stdout.print(table(f"{agents} Catoms at once on {args.scenario}", columns, rows))
    return 0
