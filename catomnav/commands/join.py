"""``catomnav join``: run this host's share of a run's Catoms, as a ``launch --remote N --join-file FILE`` asked."""

from __future__ import annotations

import argparse

from ..console import EXIT_OK, EXIT_RUNTIME, error_line, stdout
from ..network_options import endpoint
from ..runners.remote_hosts import join_run, read_ticket

DESCRIPTION = """Start the Catom processes a launcher left to other hosts (`catomnav launch --remote N --join-file FILE`,
or `catomnav reconfigure --transport zenoh --processes P --remote N --join-file FILE`): each logs in to the run with
its own password from FILE (which must be private: chmod 600), runs its Catoms' firmware
until the run ends, and sends its report back to the launcher over Zenoh. They connect to the hub FILE names, or to
--connect (a relay on this host: `catomnav relay FILE`)."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("join", help="run this host's Catom processes of a launch on another host", description=DESCRIPTION)
    p.add_argument("file", metavar="FILE", help="the join file the launcher wrote (copy it here with its mode 0600)")
    p.add_argument("--connect", type=endpoint, metavar="ENDPOINT", help="connect through this router (default: the hub)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    ticket = read_ticket(args.file)
    ended = join_run(ticket, args.connect, status=lambda text: stdout.print(text))
    failed = [(k, code, tail) for k, (code, tail) in enumerate(ended) if code != 0]
    if failed:
        k, code, tail = failed[0]
        error_line(
            "join",
            f"{len(failed)} of {len(ended)} Catom processes failed; process {k}: exit code {code}: {tail or 'no output'}",
        )
        return EXIT_RUNTIME
    stdout.print(f"run {ticket.run}: {len(ended)} Catom process(es) ended cleanly")
    return EXIT_OK
