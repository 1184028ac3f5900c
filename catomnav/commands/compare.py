"""``catomnav compare``: the learned firmware against gather-graph A*, local repair and oracle A*, by messages."""

from __future__ import annotations

import argparse
from typing import Any

from ..console import (
    EXIT_OK,
    EXIT_RUNTIME,
    add_csv_argument,
    add_fault_placement_arguments,
    add_loss_arguments,
    as_usage_error,
    episodes,
    error_line,
    fault_count,
    int_range,
    max_steps,
    output_file,
    print_json,
    schema_id,
    seconds,
    seed,
    stdout,
    table,
    write_csv,
)
from ..console import progress as progress_bar
from ..messaging import TRANSPORTS
from ..modules.gather_navigator import GATHER_REGIONS, GATHER_REPLIES, METHODS, WHOLE_STRUCTURE
from ..planner.route_plan import ROUTES
from ..policies.numpy_policy import PolicyFileError, load_policy
from ..runners.compare import STARTS, CompareConfig, row_label, run_compare
from ..runners.launch import LaunchError
from ..runners.trace_runs import NavigationTracer
from ..sim.observation import LayoutMismatchError
from ..sim.scenarios import get_scenario
from ..trace_option import add_trace_argument, trace_writer
from .launch import processes_argument

RADIUS = int_range(1, WHOLE_STRUCTURE - 1)  # hops of a gather


def _names(text: str) -> list[str]:
    return [t for t in text.split(",") if t]


def _counts(text: str) -> list[int]:
    values = [fault_count(v) for v in _names(text)]
    if not values:
        raise argparse.ArgumentTypeError("give at least one fault count")
    return values


def _methods(text: str) -> list[str]:
    methods = _names(text)
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        raise argparse.ArgumentTypeError(f"unknown method(s) {', '.join(unknown) or text!r}; known: {', '.join(METHODS)}")
    return methods


def _regions(text: str) -> list[str]:
    regions = _names(text)
    unknown = [r for r in regions if r not in GATHER_REGIONS]
    if unknown or not regions:
        raise argparse.ArgumentTypeError(
            f"unknown gather region(s) {', '.join(unknown) or text!r}; known: {', '.join(GATHER_REGIONS)}"
        )
    return regions


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "compare",
        help="run the learned firmware and the gather-graph A* baselines on the same episodes; messages, success, latency",
        description="Draw episodes once per scenario and fault level (same goals, same faults for every method) and run"
        " each through the firmware: rl (the learned policy, local views only), gather-astar (flood a gather through"
        " the structure, every Catom answers with its cell and connectors, relayed hop by hop; plan with A*; gather"
        " again after a denial), local-repair (after a denial gather only around the mover and repair the plan) and"
        " oracle (global knowledge, no messages). Prints per method and fault level the success rate, mean motions,"
        " module-to-module messages and bytes per navigation and message rounds (in memory). Several scenarios"
        " (--scenario paper-3mm,scaffold-2x2x2,scaffold-3x3x3) show how each method's cost grows with the scaffold."
        " Episodes whose goal cannot be reached once all their faults are present are counted apart. Over Zenoh,"
        " rounds are not measured and the bytes of a gather depend on the order of arrival (so does its message count"
        " with --gather-replies per-record).",
    )
    p.add_argument(
        "--scenario",
        type=_names,
        default=["paper-3mm"],
        metavar="NAME[,NAME...]",
        help="scenario(s), comma-separated, e.g. paper-3mm,scaffold-2x2x2,scaffold-3x3x3 (default: paper-3mm)",
    )
    p.add_argument("--faults", type=_counts, default=[0, 1, 2, 3], metavar="K,...", help="fault counts (default: 0,1,2,3)")
    add_fault_placement_arguments(p, "faults on the A* path or anywhere")
    p.add_argument(
        "--episodes", type=episodes, metavar="N", help="episodes per scenario and fault level (default: one per goal)"
    )
    p.add_argument(
        "--methods", type=_methods, default=list(METHODS), metavar="M,...", help=f"methods (default: {','.join(METHODS)})"
    )
    p.add_argument(
        "--start",
        choices=STARTS,
        default="auto",
        help="the scenario's start (fixed), random starts among its goals (goals), a random one of the goals nearest"
        " the goal (near: navigations of the same length on every size), or auto: fixed for paper-3mm, goals for"
        " generated scaffolds (default)",
    )
    p.add_argument(
        "--route",
        choices=ROUTES,
        default="direct",
        help="the learned firmware towards the goal (direct, default) or hop by hop along the planner's meta-module"
        " route (mm: scaffolds only; start/goal pairs no route of lone-Catom hops joins count apart)",
    )
    p.add_argument(
        "--gather-region",
        type=_regions,
        default=["whole"],
        metavar="R[,R]",
        help="what the gather baselines gather: the whole structure (whole, default), or per hop the hop's section, its"
        " two meta-modules and their 6-neighbours (section: with --route mm); section,whole runs both",
    )
    p.add_argument("--transport", choices=TRANSPORTS, default="memory", help="memory (default) or zenoh")
    p.add_argument(
        "--processes", type=processes_argument, metavar="per-catom|N", help="Zenoh only: Catom processes (default: per-catom)"
    )
    p.add_argument("--seed", type=seed, default=0, help="seed of the episode and fault draws (default: 0)")
    p.add_argument("--policy", default="default", help="the rl method's policy: policy.npz, a run directory, or 'default'")
    p.add_argument("--max-steps", type=max_steps, default=50, help="motion attempts allowed per navigation (default: 50)")
    p.add_argument("--gather-radius", type=RADIUS, metavar="HOPS", help="hops a gather travels (default: the whole structure)")
    p.add_argument("--repair-radius", type=RADIUS, default=1, metavar="HOPS", help="local-repair's gather radius (default: 1)")
    p.add_argument(
        "--gather-replies",
        choices=GATHER_REPLIES,
        default="aggregated",
        help="aggregated (default): one reply per link of the echo tree carries its whole subtree's answers;"
        " per-record: every Catom's answer travels on its own, one message per hop (more messages, and over Zenoh"
        " their count depends on the order of arrival)",
    )
    p.add_argument("--timeout", type=seconds, default=120.0, metavar="S", help="seconds allowed per run (default: 120)")
    add_loss_arguments(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    add_csv_argument(p, "the rows (one per scenario, fault count and method)")
    p.add_argument(
        "--plot",
        type=output_file,
        metavar="OUT.png",
        help="write messages and success against faults (and against scaffold size)",
    )
    add_trace_argument(p, "every run, one episode after the other,")
    p.set_defaults(run=run)


def config_of(args: argparse.Namespace) -> CompareConfig:
    for name in args.scenario:
        get_scenario(name)  # an unknown name is the user's error (exit 2)
    with as_usage_error():
        return CompareConfig(
            scenarios=tuple(args.scenario),
            faults=tuple(args.faults),
            kind=args.kind,
            protocol=args.protocol,
            mid_episode=args.mid_episode,
            episodes=args.episodes,
            methods=tuple(args.methods),
            start=args.start,
            transport=args.transport,
            processes=args.processes,
            seed=args.seed,
            policy=args.policy,
            max_steps=args.max_steps,
            gather_radius=args.gather_radius,
            repair_radius=args.repair_radius,
            gather_replies=args.gather_replies,
            timeout=args.timeout,
            loss=args.loss,
            world_loss=args.world_loss,
            route=args.route,
            gather_regions=tuple(args.gather_region),
        )


def run(args: argparse.Namespace) -> int:
    config = config_of(args)
    with as_usage_error(PolicyFileError, LayoutMismatchError):
        policy = load_policy(config.policy, config.route)
    try:
        with progress_bar() as progress:
            task = progress.add_task("comparing", total=None)

            def show(done: int, total: int, what: str) -> None:
                progress.update(task, completed=done, total=total, description=what)

            with trace_writer(args.trace) as writer:
                data = run_compare(config, show, policy, None if writer is None else NavigationTracer(writer, "compare"))
    except LaunchError as error:
        error_line("compare", str(error))
        return EXIT_RUNTIME
    if args.plot:
        from ..runners.plots import plot_compare

        plot_compare(data["rows"], args.plot, title=f"{config.kind} faults, {config.protocol}")
    if args.csv:
        write_csv(args.csv, data["rows"])
    if args.json:
        print_json(data, schema=schema_id("compare"))
    else:
        print_table(data["rows"])
        if args.plot:
            stdout.print(f"wrote {args.plot}")
    return EXIT_OK


def _cell(value: Any, digits: int = 1) -> str | None:
    return None if value is None else f"{value:.{digits}f}"


def print_table(rows: list[dict[str, Any]]) -> None:
    """One line per method and fault level, with its messages against the learned firmware's (x rl)."""
    rl = {(r["scenario"], r["faults"]): r["mean_messages"] for r in rows if r["method"] == "rl"}
    shown = []
    for r in rows:
        base = rl.get((r["scenario"], r["faults"]))
        ratio = r["mean_messages"] / base if base and r["mean_messages"] is not None else None
        shown.append(
            (
                r["scenario"],
                r["faults"],
                row_label(r),
                f"{r['episodes']} (+{r['unreachable']})",
                None if r["success_rate"] is None else f"{r['success_rate']:.1%}",
                _cell(r["mean_length"], 2),
                _cell(r["mean_messages"]),
                _cell(r["mean_bytes"], 0),
                _cell(r["mean_rounds"]),
                _cell(ratio, 2),
            )
        )
    columns = ["scenario", "faults", "method", "episodes (unreachable)", "success", "motions", "messages", "bytes", "rounds"]
    stdout.print(table("per navigation (module-to-module messages and bytes)", [*columns, "messages / rl"], shown))
