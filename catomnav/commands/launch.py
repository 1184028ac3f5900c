"""``catomnav launch``: a distributed run, one firmware actor per Catom, every message counted."""

from __future__ import annotations

import argparse
import signal
import threading
from types import FrameType

from rich.progress import Progress

from ..console import (
    EXIT_FAILED,
    EXIT_OK,
    EXIT_RUNTIME,
    UsageError,
    add_fault_placement_arguments,
    add_loss_arguments,
    as_usage_error,
    cell_argument,
    cell_key,
    error_line,
    fault_count,
    int_range,
    max_steps,
    print_json,
    schema_id,
    seconds,
    seed,
    table,
)
from ..console import progress as progress_bar
from ..console import stdout as out_console
from ..messaging import TRANSPORTS, LossModel
from ..modules.gather_navigator import METHODS, PilotSettings
from ..network_options import add_network_arguments, network_of
from ..planner.route_plan import ROUTES
from ..policies.numpy_policy import PolicyFileError
from ..runners.launch import Launcher, LaunchError
from ..runners.launch_config import LaunchConfig
from ..runners.launch_result import LaunchResult
from ..runners.progress import FieldsColumn
from ..runners.trace_runs import NavigationTracer
from ..sim.observation import LayoutMismatchError
from ..trace_option import add_trace_argument, trace_writer

MAX_PROCESSES = 1024  # Catom processes of one run


def processes_argument(text: str) -> int | None:
    """``per-catom`` (None) or a positive number of processes."""
    if text == "per-catom":
        return None
    try:
        int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text[:40]!r} is neither 'per-catom' nor a number of processes") from None
    return int_range(1, MAX_PROCESSES)(text)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "launch",
        help="run the navigation task distributed: one firmware actor per Catom, over Zenoh or in memory",
        description="Start the world authority and every Catom's firmware (one OS process per Catom by default,"
        " over Zenoh on 127.0.0.1), let the mobile Catom navigate to the goal with the numpy policy, knowing the"
        " world only through messages, then shut everything down and report the path and the messages sent."
        " The goal and faults are drawn as the training environment's reset(seed) draws them; the same seed gives"
        " the same path and the same message counts on both transports.",
    )
    p.add_argument("--scenario", default="paper-3mm", help="scenario (default: paper-3mm); see `catomnav scenario list`")
    p.add_argument("--goal", type=cell_argument, metavar="x,y,z", help="goal cell (default: drawn from the scenario's goals)")
    p.add_argument("--policy", default="default", help="policy.npz, a training run directory, or 'default' (shipped)")
    p.add_argument("--transport", choices=TRANSPORTS, default="zenoh", help="zenoh (default) or memory (in-process)")
    p.add_argument(
        "--processes",
        type=processes_argument,
        metavar="per-catom|N",
        help="Zenoh only: one process per Catom (default), or N processes hosting several Catoms each",
    )
    p.add_argument("--faults", type=fault_count, default=0, metavar="K", help="faults drawn for the run (default: 0)")
    add_fault_placement_arguments(p, "faults on the A* path or anywhere")
    p.add_argument(
        "--method",
        choices=METHODS,
        default="rl",
        help="the mobile Catom's strategy: the learned policy (default), or a baseline of `catomnav compare`",
    )
    p.add_argument(
        "--route",
        choices=ROUTES,
        default="direct",
        help="direct: towards the goal (default); mm: hop by hop along the planner's meta-module route, handed to the"
        " mobile Catom before the run (scaffolds only)",
    )
    p.add_argument("--seed", type=seed, default=0, help="seed of the goal, fault and loss draws (default: 0)")
    p.add_argument("--max-steps", type=max_steps, default=50, help="motion attempts allowed (default: 50)")
    p.add_argument("--timeout", type=seconds, default=120.0, metavar="S", help="seconds allowed for the run (default: 120)")
    add_loss_arguments(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    add_trace_argument(p, "the run, one step per motion attempt,")
    add_network_arguments(p)
    p.set_defaults(run=run)


def config_of(args: argparse.Namespace) -> LaunchConfig:
    if args.processes is not None and args.transport == "memory":
        raise UsageError("--processes goes with --transport zenoh; in memory every Catom runs in this process")
    with as_usage_error():
        return LaunchConfig(
            scenario=args.scenario,
            goal=args.goal,
            policy=args.policy,
            transport=args.transport,
            processes=args.processes,
            faults=args.faults,
            kind=args.kind,
            protocol=args.protocol,
            mid_episode=args.mid_episode,
            seed=args.seed,
            max_steps=args.max_steps,
            timeout=args.timeout,
            pilot=PilotSettings(args.method),
            loss=LossModel(args.loss, args.world_loss, args.seed),
            route=args.route,
        )


def _terminate(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt  # the launcher's clean-up runs, as on Ctrl-C


def run(args: argparse.Namespace) -> int:
    launcher = Launcher(config_of(args), network=network_of(args))
    with as_usage_error(PolicyFileError, LayoutMismatchError, ValueError):  # ValueError: a goal the episode cannot have
        launcher.prepare()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminate)
    if launcher.network.remote:
        error_line("launch", f"at start-up, on the other host(s): catomnav join {launcher.network.join_file}", "note")
    columns = (*Progress.get_default_columns(), FieldsColumn())
    try:
        with progress_bar(*columns) as bar, trace_writer(args.trace) as writer:
            task = bar.add_task("launching", total=None)
            phase = [""]

            def tick(what: str, done: int, total: int, **counts: int) -> None:
                if what != phase[0]:  # a new phase: its own elapsed time and estimate
                    phase[0] = what
                    bar.reset(task, description=what, total=total, completed=done, **counts)
                else:
                    bar.update(task, total=total, completed=done, **counts)

            launcher.tick = tick
            launcher.tracer = None if writer is None else NavigationTracer(writer, "launch")
            result = launcher.run()
    except LaunchError as error:
        error_line("launch", str(error))
        return EXIT_RUNTIME
    if args.json:
        print_json(result.to_json(), schema=schema_id("launch"))
    else:
        print_table(result)
    return EXIT_OK if result.success else EXIT_FAILED


def print_table(result: LaunchResult) -> None:
    data = result.to_json()
    messages = data["messages"]
    decision = data["decision_ms"]
    rows = [
        ("scenario", result.scenario),
        ("method", result.method),
        ("route", result.route if result.hops is None else f"{result.route}, {result.hops} hop(s) planned"),
        ("transport", f"{result.transport}, {result.processes} process(es)"),
        ("goal", cell_key(result.goal)),
        ("success", f"{result.success} ({result.reason})"),
        ("motions", result.motions),
        ("attempts / denied", f"{result.steps} / {sum(result.denied.values())}"),
        ("faults", ", ".join(result.faults) or "none"),
        ("departed", ", ".join(map(str, result.departed)) or "none"),
        ("messages", messages["total"]),
        ("  module to module", messages["module_to_module"]),
        ("  world", messages["world"]),
        *((f"    {kind}", n) for kind, n in messages["by_kind"].items()),
        ("bytes", messages["bytes"]),
        ("dropped", ", ".join(f"{k} {v}" for k, v in messages["dropped"].items()) or "none"),
        ("retries", ", ".join(f"{k} {v}" for k, v in messages["retries"].items()) or "none"),
        ("message rounds", result.rounds),
        ("start-up (s)", f"{result.startup_s:.2f}"),
        ("decision (ms, mean / max)", f"{decision['mean']} / {decision['max']}" if decision["count"] else None),
        ("wall time (s)", f"{result.wall_s:.2f}"),
    ]
    out_console.print(table(f"launch {result.scenario}", ["", "value"], rows))
    out_console.print("path: " + " > ".join(cell_key(c) for c in result.path))
