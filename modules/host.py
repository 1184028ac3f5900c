"""One OS process hosting Catoms on Zenoh: ``python -m catomnav.modules.host --connect HUB --run RUN --ids 1-5 ...``.

Started by the launcher with subprocess (never forked after a Zenoh session exists), its stdin a
pipe that carries one line: the login of this process on the run's closed hub (see
``messaging.admission``), so that no secret is on the command line. On a normal end it prints one
JSON line, its report (see ``Host.report``), and exits 0; on SIGTERM or SIGINT it closes its session
and exits; exit code 3 means the run could not go on (see ``runtime.serve``), for instance because
the launcher is gone: a host never outlives the process that started it. That watch is the first
thing it does, before its heavy imports: on Linux the kernel kills it when the launcher dies
(``PR_SET_PDEATHSIG``), elsewhere a thread polls the parent's pid.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from types import FrameType
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..messaging.admission import Credentials

ORPHAN_CHECK_S = 0.2
ORPHAN_GRACE_S = 2.0
EXIT_RUNTIME = 3  # as ``runtime.EXIT_RUNTIME`` (not imported: this module loads nothing heavy before its watch)
PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
PARENT_ENV = "CATOMNAV_LAUNCHER_PID"  # the launcher's pid, set by it: a host whose parent is another is orphaned


def _die_with_parent() -> None:
    """Ask the kernel to SIGKILL this process when the process that started it ends (Linux; a no-op elsewhere)."""
    if not sys.platform.startswith("linux"):
        return
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)


def _exit_on_signal(signum: int, frame: FrameType | None) -> None:
    sys.exit(128 + signum)  # unwinds through the session's ``with``: a process must not exit with it open


def _watch_parent(parent: int) -> None:
    """Never outlive the launcher, even when stuck where signals cannot reach Python (opening a session to a hub
    that is gone): first ask the main thread to exit cleanly, then leave at once."""
    while os.getppid() == parent:
        time.sleep(ORPHAN_CHECK_S)
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(ORPHAN_GRACE_S)
    os._exit(EXIT_RUNTIME)


def watch_parent() -> None:
    """Tie this process's life to its launcher's (``PARENT_ENV``, else the parent): die with it, exit now if it is gone."""
    parent = int(os.environ.get(PARENT_ENV) or os.getppid())
    _die_with_parent()
    if os.getppid() != parent:  # the launcher died before the kernel was asked to watch it
        os._exit(EXIT_RUNTIME)
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True, name="watch-parent").start()


def stdin_login(prog: str) -> Credentials | None:
    """This process's login, which its launcher writes to its stdin; ``None`` (said on stderr) when there is none."""
    from ..messaging.admission import read_credentials

    try:
        return read_credentials(sys.stdin.fileno())
    except ValueError as error:
        print(f"{prog}: stdin: {error} (the launcher passes this process's login)", file=sys.stderr)
        return None


def main(argv: Sequence[str] | None = None) -> int:
    watch_parent()
    signal.signal(signal.SIGTERM, _exit_on_signal)
    signal.signal(signal.SIGINT, _exit_on_signal)
    import argparse
    import json
    from pathlib import Path

    from ..messaging import LossModel
    from ..messaging.zenoh_transport import DEFAULT_LEASE_MS
    from ..policies.numpy_policy import load_policy
    from .gather_navigator import (
        GATHER_REGIONS,
        GATHER_REPLIES,
        GATHER_TIMEOUT_S,
        METHODS,
        OracleWorld,
        PilotSettings,
        pilot_factory,
    )
    from .retry import add_retry_arguments, retry_from_arguments
    from .route_repair import RouteSetup
    from .runtime import parse_ids, serve

    parser = argparse.ArgumentParser(prog="python -m catomnav.modules.host", description=__doc__)
    parser.add_argument("--connect", required=True, help="the hub's locator, e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--run", required=True, help="run id")
    parser.add_argument("--ids", required=True, type=parse_ids, help="Catoms to host, e.g. 1-5,9")
    parser.add_argument("--expect", default="", type=parse_ids, help="other nodes to see alive before saying Hello")
    parser.add_argument("--policy", default="default", help="policy file, or 'default'")
    add_retry_arguments(parser)
    parser.add_argument("--loss", type=float, default=0.0, help="probability a module-to-module message is lost")
    parser.add_argument("--world-loss", type=float, default=0.0, help="probability a world message is lost")
    parser.add_argument("--loss-seed", type=int, default=0, help="seed of the loss decisions")
    parser.add_argument("--startup-timeout", type=float, default=60.0, help="seconds to wait for the whole run to be up")
    parser.add_argument("--lease-ms", type=int, default=DEFAULT_LEASE_MS, help="Zenoh lease: a hung process is gone after it")
    parser.add_argument("--method", choices=METHODS, default="rl", help="the mobile Catom's strategy (default: rl)")
    parser.add_argument("--gather-radius", type=int, help="hops a gather travels (default: the whole structure)")
    parser.add_argument("--repair-radius", type=int, default=1, help="hops of local-repair's gather after a denial")
    parser.add_argument("--gather-timeout", type=float, default=GATHER_TIMEOUT_S, help="seconds a gather may take")
    parser.add_argument(
        "--gather-replies", choices=GATHER_REPLIES, default="aggregated", help="how a gather's records travel back"
    )
    parser.add_argument("--gather-region", choices=GATHER_REGIONS, default="whole", help="what a baseline's gather covers")
    parser.add_argument("--oracle", type=Path, help="the oracle's world (JSON of OracleWorld), for --method oracle")
    parser.add_argument("--route", type=Path, help="the run's route setup (JSON: scenario and RouteSetup), for --route mm")
    parser.add_argument(
        "--send-report",
        action="store_true",
        help="also send the report to the launcher over Zenoh (a host of another machine)",
    )
    args = parser.parse_args(argv)
    credentials = stdin_login("python -m catomnav.modules.host")
    if credentials is None:
        return EXIT_RUNTIME
    policy = load_policy(args.policy, "mm" if args.route else "direct")  # ``default`` is the shipped policy of the task
    settings = PilotSettings(
        args.method, args.gather_radius, args.repair_radius, args.gather_timeout, args.gather_replies, args.gather_region
    )
    oracle = OracleWorld.from_json(json.loads(args.oracle.read_text())) if args.oracle else None
    route = json.loads(args.route.read_text()) if args.route else None
    code, report = serve(
        args.connect,
        args.run,
        args.ids,
        args.expect,
        policy,
        retry_from_arguments(args),
        args.startup_timeout,
        args.lease_ms,
        pilot_factory(settings, oracle),
        credentials,
        LossModel(args.loss, args.world_loss, args.loss_seed),
        RouteSetup.from_json(route["setup"]) if route else None,
        route["scenario"] if route else None,
        args.send_report,
    )
    if report is not None:
        print(json.dumps(report), flush=True)
    return code


if __name__ == "__main__":
    sys.exit(main())
