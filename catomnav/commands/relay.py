"""``catomnav relay``: a router on this host through which the Catom processes it joins reach a run's hub."""

from __future__ import annotations

import argparse

from ..console import EXIT_OK, EXIT_RUNTIME, error_line, seconds, stdout
from ..network_options import endpoint
from ..runners.remote_hosts import read_ticket, read_zenoh_config, relay_run

DESCRIPTION = """Open a Zenoh router for the Catom processes of this host that join a run (`catomnav join FILE --connect
ENDPOINT`): it admits only them, each with its own password, lets each speak only for its own Catoms, and logs in to
the launcher's hub (named in FILE) as the run's relay. It ends when the run's world goes away."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("relay", help="a router on this host for the Catom processes that join a run", description=DESCRIPTION)
    p.add_argument("file", metavar="FILE", help="the join file the launcher wrote (mode 0600)")
    p.add_argument(
        "--listen", type=endpoint, action="append", required=True, metavar="ENDPOINT", help="where to listen (repeatable)"
    )
    p.add_argument("--zenoh-config", metavar="FILE", help="a Zenoh JSON5 config file laid under the relay's own settings")
    p.add_argument("--timeout", type=seconds, default=3600.0, metavar="S", help="seconds to wait for the run (default: 3600)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    ticket = read_ticket(args.file)
    base = read_zenoh_config(args.zenoh_config) if args.zenoh_config else None
    if not relay_run(ticket, args.listen, base, args.timeout, status=lambda text: stdout.print(text)):
        error_line("relay", f"the run's world did not come and go within {args.timeout:.0f} s")
        return EXIT_RUNTIME
    return EXIT_OK
