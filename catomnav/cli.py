"""The ``catomnav`` command: one sub-command per job, one-line errors, exit codes that mean something."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from . import __version__
from .commands import COMMANDS
from .console import EXIT_RUNTIME, EXIT_USAGE, ArgumentParser, UsageError, error_line
from .policies.numpy_policy import PolicyFileError
from .sim.config_xml import ConfigError
from .sim.input_files import InputFileError
from .sim.motion_rules import UnknownRuleError
from .sim.observation import LayoutMismatchError
from .sim.reconfiguration_scenarios import ReconfigurationError
from .sim.scenarios import ScenarioError
from .sim.world import WorldError

#: Errors that mean the user's input is wrong (not a bug): one line on stderr, exit code 2.
INPUT_ERRORS = (
    UsageError,
    ConfigError,
    WorldError,
    UnknownRuleError,
    ScenarioError,
    ReconfigurationError,
    PolicyFileError,
    LayoutMismatchError,
    InputFileError,
)

EPILOG = """exit codes:
  0  success
  1  the run finished but did not succeed (goal not reached, target shape not built)
  2  bad input (malformed config, unknown name, cell off the lattice, ...): nothing was run or written
  3  the run could not complete (a process died, a deadlock, a time-out)
"""


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(
        prog="catomnav",
        description="Simulate 3D Catoms exactly as VisibleSim moves them, navigate them with a learned local policy"
        " or with A*, and count every message their firmware sends.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"catomnav {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in COMMANDS:
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:  # --help, --version, or argparse's one-line usage error
        return stop.code if isinstance(stop.code, int) else EXIT_USAGE
    try:
        return int(args.run(args) or 0)
    except INPUT_ERRORS as error:
        error_line(args.command, str(error))
        return EXIT_USAGE
    except OSError as error:
        if error.filename is None:
            return internal_error(args.command, error)
        error_line(args.command, f"{error.filename}: {error.strerror or error}")  # an output that cannot be written
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"catomnav {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as error:  # noqa: BLE001 -- the last resort: a bug still gets one line, not a traceback
        return internal_error(args.command, error)


def internal_error(command: str, error: Exception) -> int:
    """A bug, not bad input: one line and exit 3, or the traceback with ``CATOMNAV_DEBUG=1``."""
    if os.environ.get("CATOMNAV_DEBUG") == "1":
        raise error
    reason = " ".join(str(error).split())[:300]
    error_line(command, f"{type(error).__name__}: {reason}; set CATOMNAV_DEBUG=1 for the traceback", kind="internal error")
    return EXIT_RUNTIME


if __name__ == "__main__":
    sys.exit(main())
