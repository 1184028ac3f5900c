"""``catomnav fault-curves``: success against the number and kind of faults, for policies and A* baselines.

With ``--route mm`` the policies navigate hop by hop along the planner's meta-module route, as
``evaluate --route mm`` does (the A* baselines plan the whole way, as without it).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..console import (
    UsageError,
    add_csv_argument,
    episodes,
    fault_count,
    max_steps,
    output_dir,
    schema_id,
    seed,
    stdout,
    table,
    write_csv,
    write_json,
)
from ..console import progress as progress_bar
from ..planner.mm_route import HopGraph
from ..planner.route_plan import ROUTES
from ..policies.evaluation import BlindAStarAgent, OracleAStarAgent, PolicyAgent, evaluate
from ..policies.numpy_policy import load_policy
from ..sim.fault_model import PROTOCOLS, FaultModel
from ..sim.faults import FAULT_KINDS
from ..sim.navigation_env import NavigationEnv


def _int_list(text: str) -> list[int]:
    return [fault_count(v) for v in text.split(",")]


def _kinds(text: str) -> list[str]:
    kinds = text.split(",")
    unknown = [k for k in kinds if k not in FAULT_KINDS]
    if unknown:
        raise argparse.ArgumentTypeError(f"unknown fault kind(s) {', '.join(unknown)}; known: {', '.join(FAULT_KINDS)}")
    return kinds


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "fault-curves",
        help="success rate against the number of faults of each kind, for policies and the A* baselines (JSON + PNG)",
        description="For every fault kind and count, evaluate each policy, blind A* (planned without the faults) and"
        " oracle A* (knows them) on the same episodes: faults are drawn on the path the first policy takes without"
        " faults. Writes DIR/fault_curves.json and DIR/fault_curves.png.",
    )
    p.add_argument("--scenario", default="paper-3mm", help="scenario (default: paper-3mm)")
    p.add_argument("--policy", action="append", metavar="PATH", help="policy (repeatable; default: the shipped default)")
    p.add_argument("--faults", type=_int_list, default=[0, 1, 2, 3], help="fault counts (default: 0,1,2,3)")
    p.add_argument("--kinds", type=_kinds, default=list(FAULT_KINDS), help="fault kinds (default: connector,cell,module)")
    p.add_argument("--protocol", choices=PROTOCOLS, default="on-path", help="where faults go (default: on-path)")
    p.add_argument("--episodes", type=episodes, default=1000, help="episodes per point (default: 1,000)")
    p.add_argument("--seed", type=seed, default=0, help="seed of the fault draws (default: 0)")
    p.add_argument(
        "--route",
        choices=ROUTES,
        default="direct",
        help="the policies towards the goal (direct, default) or hop by hop along the planner's meta-module route (mm)",
    )
    p.add_argument("--start", choices=("fixed", "goals"), default="fixed", help="the scenario's start, or random goals")
    p.add_argument("--max-steps", type=max_steps, default=50, help="step limit of an episode (default: 50)")
    p.add_argument("--out", type=output_dir, required=True, metavar="DIR", help="directory for fault_curves.json and .png")
    add_csv_argument(p, "the rows (one per fault kind, fault count and agent)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    paths = args.policy or ["default"]
    policies = [PolicyAgent(load_policy(p, args.route), name=p) for p in paths]
    env = NavigationEnv(args.scenario, start=args.start, layout=policies[0].policy.layout.name, max_steps=args.max_steps)
    router = None
    if args.route == "mm":
        if env.scenario.scaffold is None:
            raise UsageError(f"--route mm needs a scenario made of meta-modules; {args.scenario} has none")
        router = HopGraph.build(env.scenario.scaffold, env.graph)
    agents: list[Any] = [*policies, BlindAStarAgent(), OracleAStarAgent()]
    rows: list[dict[str, Any]] = []
    points = len(args.kinds) * len(args.faults) * len(agents)
    with progress_bar() as progress:
        task = progress.add_task("fault curves", total=points)
        for kind in args.kinds:
            for count in args.faults:
                faults = FaultModel(count, kind, args.protocol) if count else None
                for agent in agents:
                    routed = router if agent in policies else None
                    report = evaluate(
                        agent, env, args.episodes if count else None, args.seed, faults, path_agent=policies[0], router=routed
                    )
                    rows.append(
                        {
                            "agent": agent.name,
                            "route": "direct" if routed is None else args.route,
                            "kind": kind,
                            "faults": count,
                            "episodes": report.episodes,
                            "success_rate": report.success_rate,
                            "mean_length": report.mean_length,
                            "unreachable": report.unreachable,
                        }
                    )
                    progress.advance(task)
    out = Path(args.out)
    data = {
        "schema": schema_id("fault-curves"),
        "scenario": args.scenario,
        "protocol": args.protocol,
        "seed": args.seed,
        "route": args.route,
        "rows": rows,
    }
    write_json(out / "fault_curves.json", data)
    if args.csv:
        write_csv(args.csv, rows)
    from ..runners.plots import plot_fault_curves

    plot_fault_curves(rows, out / "fault_curves.png", title=f"{args.scenario}, faults {args.protocol}")
    shown = [
        (
            r["agent"],
            r["kind"],
            r["faults"],
            f"{r['success_rate']:.1%}" if r["success_rate"] is not None else "-",
            r["unreachable"],
        )
        for r in rows
    ]
    stdout.print(table("success against faults", ["agent", "kind", "faults", "success", "unreachable"], shown))
    stdout.print(f"wrote {out / 'fault_curves.json'} and {out / 'fault_curves.png'}")
    return 0
