"""``catomnav view``: a trace file as one self-contained HTML page that plays the run in 3D."""

from __future__ import annotations

import argparse

from ..console import EXIT_OK, int_range, output_file, stdout
from ..runners.trace_reader import read_trace
from ..runners.viewer import VIEW_LIMITS, ViewerError, ViewLimits, write_view

DESCRIPTION = """Write one HTML page (plotly.js embedded: nothing is fetched when it is opened) that shows the structure
of a trace in 3D and plays its run: a slider over its rounds (or motion attempts), play/pause, Catoms coloured by unit
(a navigation's mover in red), the Catoms moving in each step ringed, their paths, the meta-module frames (the target's
too), the faults, and the messages and motions of every step. Needs the `view` extra (plotly)."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "view", help="turn a --trace file into a self-contained HTML page that plays the run in 3D", description=DESCRIPTION
    )
    p.add_argument("trace", metavar="TRACE", help="a trace written with --trace (FILE.partial of an interrupted run too)")
    p.add_argument("-o", "--out", type=output_file, required=True, metavar="page.html", help="the HTML page to write")
    p.add_argument(
        "--episode", type=int_range(0, 1_000_000), default=0, metavar="K", help="episode of a compare trace (default: 0)"
    )
    p.add_argument(
        "--max-steps",
        type=int_range(1, 1_000_000),
        default=VIEW_LIMITS.steps,
        metavar="N",
        help=f"slider positions at most: longer runs are shown with consecutive steps merged (default: {VIEW_LIMITS.steps:,})",
    )
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    episodes = read_trace(args.trace)
    if args.episode >= len(episodes):
        raise ViewerError(f"{args.trace}: --episode {args.episode}: the trace holds {len(episodes)} episode(s)")
    limits = ViewLimits(VIEW_LIMITS.catoms, args.max_steps, VIEW_LIMITS.trail_motions)
    data = write_view(episodes[args.episode], args.out, limits)
    merged = f", {data['every']} steps per slider position" if data["every"] > 1 else ""
    stdout.print(f"{args.out}: {len(data['ids'])} Catoms, {len(data['t'])} {data['time_unit']}s{merged}")
    return EXIT_OK
