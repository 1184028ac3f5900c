"""``catomnav reconfigure``: turn one meta-module shape into another, every Catom running its own firmware."""

from __future__ import annotations

import argparse
from typing import Any

from rich.progress import Progress, TextColumn

from ..console import (
    EXIT_FAILED,
    EXIT_OK,
    EXIT_RUNTIME,
    UsageError,
    add_csv_argument,
    add_loss_arguments,
    as_usage_error,
    error_line,
    fault_count,
    int_range,
    output_file,
    print_json,
    schema_id,
    seed,
    table,
    write_csv,
)
from ..console import progress as progress_bar
from ..console import stdout as out_console
from ..messaging import TRANSPORTS, LossModel
from ..modules.reconfiguration import METHODS
from ..network_options import add_network_arguments, network_of
from ..policies.numpy_policy import PolicyFileError
from ..render import ReconfigurationPicture, render_reconfiguration
from ..runners.reconfiguration import FAULT_WHERE, FLOWS, Reconfiguration, ReconfigureConfig, ReconfigureResult
from ..runners.trace_runs import ReconfigurationTracer
from ..sim.faults import FAULT_KINDS
from ..sim.observation import LayoutMismatchError
from ..sim.reconfiguration_scenarios import reconfiguration_names
from ..trace_option import add_trace_argument, trace_writer

DESCRIPTION = """Plan a reconfiguration with the two-stage max-flow over meta-modules (G3 of the RePoSt/ASAPs code;
by default its global flow is the maximum flow that spreads the units over the MMs, see --flow),
then carry it out: every Catom runs its firmware, units of 10 Catoms stream from MM to MM under the MM traffic light,
each rotation guarded against the others, and the last MM of each stream builds the new MM. Time is counted in rounds
(every Catom performs at most one rotation per round; the Catoms' messages to each other are answered within the
round, the world's answers to the round's motions come at the next).
MM sets: a built-in scenario name (its initial resp. target set) or a JSON file
{"first_seed": [x,y,z], "grid": [X,Y,Z], "mms": [[X,Y,Z], [X,Y,Z,filled], ...]} (first_seed and grid optional)."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "reconfigure",
        help="carry out a meta-module reconfiguration with the distributed firmware (max-flow plan, traffic lights)",
        description=DESCRIPTION,
    )
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--list", action="store_true", help="print the built-in scenario names, smallest first, and exit")
    what.add_argument("--scenario", metavar="NAME", help="a built-in scenario (see --list)")
    what.add_argument("--initial", metavar="A", help="initial MM set: a built-in name or an MM-set file (with --target)")
    p.add_argument("--target", metavar="B", help="target MM set: a built-in name or an MM-set file (with --initial)")
    p.add_argument("--method", choices=METHODS, default="astar", help="how a Catom finds its way: rl (policy) or astar")
    p.add_argument("--transport", choices=TRANSPORTS, default="memory", help="memory (default) or zenoh")
    p.add_argument(
        "--flow",
        choices=FLOWS,
        default="spread",
        help="the plan's global flow: spread (default: the shortest max-flow, then the one where units queue least"
        " at the MMs) or edmonds-karp (the original code's, which may send many units through one MM)",
    )
    p.add_argument(
        "--sessions",
        type=int_range(1, 64),
        metavar="N",
        help="zenoh only: client sessions the Catoms are spread over (default: 2)",
    )
    p.add_argument(
        "--processes",
        type=int_range(1, 1024),
        metavar="N",
        help="zenoh only: host the Catoms in N OS processes of their own (the world and the keeper's light stay here)",
    )
    p.add_argument(
        "--faults", type=fault_count, default=0, metavar="K", help="faults on the MMs --fault-where names (default: 0)"
    )
    p.add_argument("--kind", choices=FAULT_KINDS, default="connector", help="fault kind (default: connector)")
    p.add_argument(
        "--fault-where",
        choices=FAULT_WHERE,
        default="crossed",
        help="the MMs that stay the faults are drawn on: crossed (default: those the units cross), ends (the first MM"
        " each unit enters and the MM that builds or fills its target) or anywhere",
    )
    p.add_argument(
        "--fault-round",
        type=int_range(1, 50_000),
        metavar="R",
        help="the faults appear at round R, while units move (default: before the run starts)",
    )
    p.add_argument("--seed", type=seed, default=0, help="seed of the fault draw (default: 0)")
    p.add_argument("--policy", default="default", help="policy for --method rl: policy.npz, a run directory, or 'default'")
    p.add_argument("--verify", action="store_true", help="check collisions and connectivity after every round (slower)")
    add_loss_arguments(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    add_csv_argument(p, "the run as one row (nested counts as messages.total, messages.by_kind.X, ...)")
    p.add_argument(
        "--render", type=output_file, metavar="out.png", help="also draw the initial and the final shape side by side"
    )
    add_trace_argument(p, "the run")
    add_network_arguments(p, "with --processes N")
    p.set_defaults(run=run)


def config_of(args: argparse.Namespace) -> ReconfigureConfig:
    if args.initial is not None and args.target is None:
        raise UsageError("--initial needs --target")
    if args.target is not None and args.initial is None:
        raise UsageError("--target goes with --initial (a --scenario has its own target)")
    if args.fault_round is not None and not args.faults:
        raise UsageError("--fault-round goes with --faults K")
    if args.sessions is not None and args.transport != "zenoh":
        raise UsageError("--sessions goes with --transport zenoh")
    if args.processes is not None and args.transport != "zenoh":
        raise UsageError("--processes goes with --transport zenoh")
    if args.processes is not None and args.sessions is not None:
        raise UsageError("--processes and --sessions do not go together (each process has one session)")
    if args.processes is not None and (args.loss or args.world_loss):
        raise UsageError("--processes goes without --loss and --world-loss")
    if args.processes is not None and (args.fault_round is not None or args.trace is not None):
        raise UsageError(
            "--processes goes without --fault-round and --trace (not yet: their counts come from the Catoms' processes)"
        )
    network = network_of(args)
    if network is not None and args.processes is None:
        raise UsageError("--listen, --connect, --zenoh-config and --remote go with --processes N")
    with as_usage_error():
        return ReconfigureConfig(
            scenario=args.scenario,
            initial=args.initial,
            target=args.target,
            method=args.method,
            transport=args.transport,
            flow=args.flow,
            sessions=2 if args.sessions is None else args.sessions,
            processes=args.processes,
            network=network,
            faults=args.faults,
            kind=args.kind,
            fault_where=args.fault_where,
            fault_round=args.fault_round,
            seed=args.seed,
            policy=args.policy,
            verify=args.verify,
            loss=LossModel(args.loss, args.world_loss, args.seed),
        )


def run(args: argparse.Namespace) -> int:
    if args.list:
        for name in reconfiguration_names():
            print(name)
        return EXIT_OK
    run_ = Reconfiguration(config_of(args))
    with as_usage_error(PolicyFileError, LayoutMismatchError):
        run_.prepare()
    if run_.config.network is not None and run_.config.network.remote:
        error_line("reconfigure", f"at start-up, on the other host(s): catomnav join {run_.config.network.join_file}", "note")
    columns = (*Progress.get_default_columns(), TextColumn("{task.fields[rounds]} rounds"))
    with progress_bar(*columns) as bar:
        task = bar.add_task("units moved", total=None, rounds=0)

        def show(rounds: int, moved: int, units: int) -> None:
            bar.update(task, completed=moved, total=units, rounds=rounds)

        with trace_writer(args.trace) as writer:
            keep_paths = args.render is not None
            tracer = ReconfigurationTracer(writer, args.seed, keep_paths) if writer is not None or keep_paths else None
            result = run_.run(show, tracer)
    if args.render:
        render_reconfiguration(args.render, picture_of(run_, tracer), title=f"{result.scenario} ({result.method})")
    if args.csv:
        write_csv(args.csv, [result.to_json()])
    if args.json:
        print_json(result.to_json(), schema=schema_id("reconfigure"))
    else:
        print_table(result)
    if result.stall is not None:
        error_line("reconfigure", str(result.stall))
        return EXIT_RUNTIME
    return EXIT_OK if result.success else EXIT_FAILED


def picture_of(run_: Reconfiguration, tracer: ReconfigurationTracer | None) -> ReconfigurationPicture:
    """What ``--render`` draws of a finished run."""
    setup = tracer.setup if tracer is not None else None
    assert run_.initial_world is not None and run_.world is not None and setup is not None
    tiling, plan = setup.tiling, setup.plan
    return ReconfigurationPicture(
        before=run_.initial_world,
        after=run_.world,
        units=[u.members for u in setup.units],
        initial_frames=[tiling.meta_module(c).frame_cells for c in sorted(plan.initial)],
        target_frames=[tiling.meta_module(c).frame_cells for c in sorted(plan.final)],
        paths=tracer.paths if tracer is not None else {},
        faults=run_.faults,
    )


def _flows(replan: dict[str, Any]) -> str:
    """A re-plan's flows against the demand, and whether the faults alone close the target."""
    proof = "the faults close the target" if replan["proven"] else "a stranded unit stands off the target"
    return f"{replan['flow']} / {replan['free_flow']} / {replan['demand']} ({proof})"


def print_table(result: ReconfigureResult) -> None:
    data = result.to_json()
    messages = data["messages"]
    rows = [
        ("scenario", f"{result.scenario} ({result.catoms} Catoms, {result.units} units)"),
        ("method / transport / flow", f"{result.method} / {result.transport} / {result.flow}"),
        ("success", result.success),
        ("target reached", result.target_reached),
        ("units moved", f"{result.units_moved}/{result.units}"),
        ("time steps (rounds)", result.time_steps),
        ("motions", result.motions),
        ("messages", messages["total"]),
        ("  module to module", messages["module_to_module"]),
        ("  world", messages["world"]),
        *((f"    {kind}", n) for kind, n in messages["by_kind"].items()),
        ("dropped", ", ".join(f"{k} {v}" for k, v in messages["dropped"].items()) or "none"),
        ("retries", ", ".join(f"{k} {v}" for k, v in messages["retries"].items()) or "none"),
        ("collisions", result.collisions),
        ("deadlock", result.deadlock),
        ("connected", result.connected),
        ("target reachable", result.target_reachable),
        ("re-plans", len(result.replans)),
        ("last re-plan: flow / free flow / demand", _flows(result.replans[-1]) if result.replans else None),
        ("closed MM links", ", ".join(f"{c['from']} -> {c['to']}" for c in data["closed_links"]) or "none"),
        ("denied motions", ", ".join(f"{k} {v}" for k, v in sorted(result.denials.items())) or "none"),
        ("faults", ", ".join(result.faults) or "none"),
        ("policy legs / A* took over", f"{result.policy_legs} / {result.fallbacks}" if result.method == "rl" else None),
        ("policy decisions / one-way motions", f"{result.decisions} / {result.forced}" if result.method == "rl" else None),
        ("placement searches / cached", f"{result.plans.get('searched', 0)} / {result.plans.get('cached', 0)}"),
        ("wall time (s)", f"{result.wall_s:.1f}"),
    ]
    out_console.print(table(f"reconfigure {result.scenario}", ["", "value"], rows))
