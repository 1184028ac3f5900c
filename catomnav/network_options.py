"""The command-line options of a run whose Catom hosts may be on several machines (``launch``, ``reconfigure``; see
docs/security.md)."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from .console import UsageError, float_range, int_range, output_file

if TYPE_CHECKING:
    from .runners.remote_hosts import HubNetwork


def endpoint(text: str) -> str:
    """An argparse ``type=`` for a Zenoh endpoint (``tcp/HOST:PORT``)."""
    from .runners.remote_hosts import check_endpoint

    try:
        return check_endpoint(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def add_network_arguments(p: argparse.ArgumentParser, needs: str = "") -> None:
    g = p.add_argument_group(f"several hosts (zenoh only{', ' + needs if needs else ''}; see docs/security.md)")
    g.add_argument("--listen", type=endpoint, action="append", metavar="ENDPOINT", help="where the run's hub listens, e.g."
                   " tcp/192.168.1.10:7447 (repeatable; default: tcp/127.0.0.1 on a free port)")  # fmt: skip
    g.add_argument("--connect", type=endpoint, action="append", metavar="ENDPOINT",
                   help="a relay the hub connects to (`catomnav relay`, if the other host cannot reach this one)")  # fmt: skip
    g.add_argument("--zenoh-config", metavar="FILE", help="a Zenoh JSON5 config file laid under the hub's own settings"
                   " (TLS, interfaces...; catomnav's keys win: mode, listen, connect, logins, access control)")  # fmt: skip
    g.add_argument("--remote", type=int_range(1, 1024), metavar="N",
                   help="leave N Catom processes to other hosts (they join with `catomnav join FILE`)")  # fmt: skip
    g.add_argument("--join-file", type=output_file, metavar="FILE",
                   help="with --remote: where to write what the other hosts need (0600: it holds logins)")  # fmt: skip
    g.add_argument("--join-timeout", type=float_range(0.0, 86_400.0, above=True), default=600.0,
                   metavar="S", help="seconds to wait for the other hosts' Catoms to come up (default: 600)")  # fmt: skip


def network_of(args: argparse.Namespace) -> HubNetwork | None:
    """The hub's network settings of ``args`` (None: the default, a hub on loopback for this host alone)."""
    from .runners.remote_hosts import HubNetwork, read_zenoh_config

    given = args.listen or args.connect or args.zenoh_config or args.remote or args.join_file
    if not given:
        return None
    if args.transport != "zenoh":
        raise UsageError("--listen, --connect, --zenoh-config, --remote and --join-file go with --transport zenoh")
    if (args.remote is None) != (args.join_file is None):
        raise UsageError("--remote N and --join-file FILE go together")
    base = read_zenoh_config(args.zenoh_config) if args.zenoh_config else None
    listen = tuple(args.listen) if args.listen else HubNetwork().listen
    return HubNetwork(listen, tuple(args.connect or ()), base, args.remote or 0, args.join_file, args.join_timeout)
