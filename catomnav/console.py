"""What every command shares: parsing cells, errors that exit 2, JSON and CSV, tables, progress, atomic writes."""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NoReturn

from rich.console import Console
from rich.progress import Progress, ProgressColumn
from rich.table import Table

from .runners.progress import ProgressConfig, ProgressLines
from .sim.output_files import atomic_output as atomic_output
from .sim.output_files import write_csv as write_csv
from .sim.output_files import write_json as write_json

EXIT_OK = 0
EXIT_FAILED = 1  # the run finished, but did not succeed (goal not reached, target shape not built)
EXIT_USAGE = 2  # bad input: nothing was run or written
EXIT_RUNTIME = 3  # the run could not complete (a process died, a deadlock, a time-out)

# Tables keep their columns when the output is a file or a pipe (rich assumes 80 columns there).
stdout = Console(highlight=False, width=None if sys.stdout.isatty() else 160)
stderr = Console(stderr=True, highlight=False)


_progress_config = [ProgressConfig()]  # the process's setting: `catomnav --progress-every S` replaces it


def configure_progress(config: ProgressConfig) -> None:
    _progress_config[0] = config


def progress(*columns: str | ProgressColumn, quiet: bool = False) -> Progress:
    """Progress on stderr: a transient bar on a terminal; elsewhere a line every ``ProgressConfig.interval_s``.

    ``quiet`` (for short work) shows nothing.
    """
    if stderr.is_terminal or quiet:
        return Progress(*columns, console=stderr, transient=True, disable=quiet)
    return ProgressLines(*columns, interval_s=_progress_config[0].interval_s, console=stderr)


class UsageError(Exception):
    """Bad input from the user: reported on one line, exit code 2, nothing written."""


def error_line(command: str, message: str, kind: str = "error") -> None:
    """One unwrapped line on stderr, whatever the terminal width; ``command`` empty for the top level."""
    prog = f"catomnav {command}" if command else "catomnav"
    print(f"{prog}: {kind}: {' '.join(str(message).split())}", file=sys.stderr)


class ArgumentParser(argparse.ArgumentParser):
    """argparse with one-line errors (and a pointer to --help) instead of the usage block."""

    def error(self, message: str) -> NoReturn:
        command = self.prog.split(maxsplit=1)[1] if " " in self.prog else ""
        error_line(command, f"{message} (see {self.prog} --help)")
        sys.exit(EXIT_USAGE)

    def parse_args(self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None) -> Any:
        """As argparse's, but arguments the sub-command does not know are reported as that sub-command's error."""
        parsed, extras = self.parse_known_args(args, namespace)
        if extras:
            command = " ".join(
                str(part) for part in (getattr(parsed, "command", None), getattr(parsed, "action", None)) if part
            )
            prog = f"{self.prog} {command}" if command else self.prog
            error_line(command, f"unrecognized arguments: {' '.join(extras)} (see {prog} --help)")
            sys.exit(EXIT_USAGE)
        return parsed


def probability(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a probability in [0, 1]")
    return value


def int_range(lo: int, hi: int) -> Callable[[str], int]:
    """An argparse ``type=`` for an integer in ``lo..hi``; anything else is argparse's one-line error."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text[:40]!r} is not an integer") from None
        if value < lo:
            raise argparse.ArgumentTypeError(f"must be at least {lo:,}, got {text[:40]}")
        if value > hi:
            raise argparse.ArgumentTypeError(f"must be at most {hi:,}, got {text[:40]}")
        return value

    parse.__name__ = f"integer in {lo}..{hi}"
    return parse


def float_range(lo: float, hi: float, *, above: bool = False) -> Callable[[str], float]:
    """An argparse ``type=`` for a finite number in ``[lo, hi]`` (``(lo, hi]`` if ``above``): no nan, no inf."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text[:40]!r} is not a number") from None
        if not (lo < value <= hi if above else lo <= value <= hi):
            raise argparse.ArgumentTypeError(f"{text[:40]} is not a number in {'(' if above else '['}{lo:g}, {hi:g}]")
        return value

    parse.__name__ = f"number in {lo}..{hi}"
    return parse


def _writable_place(path: Path) -> None:
    """Refuse ``path`` unless it can be created: its nearest existing ancestor is a writable directory."""
    ancestor = path.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise argparse.ArgumentTypeError(f"{path}: {ancestor} is not a directory")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{path}: the directory {ancestor} is not writable")


def output_file(text: str) -> str:
    """An argparse ``type=`` for a file a command will write: refused before any work if it cannot be."""
    path = Path(text)
    if not text or path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a directory, not a file to write")
    if path.exists() and not os.access(path, os.W_OK):
        raise argparse.ArgumentTypeError(f"{text}: the file is not writable")
    _writable_place(path)
    return text


def output_dir(text: str) -> str:
    """An argparse ``type=`` for a directory a command will write into: refused before any work if it cannot be."""
    path = Path(text)
    if path.exists():
        if not path.is_dir():
            raise argparse.ArgumentTypeError(f"{text}: exists and is not a directory")
        if not os.access(path, os.W_OK | os.X_OK):
            raise argparse.ArgumentTypeError(f"{text}: the directory is not writable")
        return text
    _writable_place(path)
    return text


MAX_SEED = 2**31 - 1  # numpy's legacy seeding (used under SB3) takes < 2**32, and seeds get offsets added
#: ``--seed``: the seed of a run's draws.
seed = int_range(0, MAX_SEED)
#: ``--max-steps``: motion attempts or environment steps of one episode.
max_steps = int_range(1, 10_000)
#: ``--faults K``: faults drawn per episode or run.
fault_count = int_range(0, 1_000)
#: ``--episodes``: episodes of an evaluation or comparison.
episodes = int_range(1, 1_000_000)
#: ``--timeout``: seconds, finite and positive, at most a day.
seconds = float_range(0.0, 86_400.0, above=True)


def add_fault_placement_arguments(p: argparse.ArgumentParser, protocol_help: str = "where faults go") -> None:
    """``--kind``, ``--protocol`` and ``--mid-episode``: how every command that draws faults places them."""
    from .sim.fault_model import PROTOCOLS
    from .sim.faults import FAULT_KINDS

    p.add_argument("--kind", choices=(*FAULT_KINDS, "mixed"), default="connector", help="fault kind (default: connector)")
    p.add_argument("--protocol", choices=PROTOCOLS, default="on-path", help=f"{protocol_help} (default: on-path)")
    p.add_argument(
        "--mid-episode",
        type=probability,
        default=0.0,
        metavar="P",
        help="probability that a fault appears on the way instead of at the start (default: 0)",
    )


def loss_probability(text: str) -> float:
    """A ``probability`` below 1: a link that loses every message carries nothing."""
    value = probability(text)
    if value >= 1.0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a loss probability in [0, 1)")
    return value


def add_loss_arguments(p: argparse.ArgumentParser) -> None:
    """``--loss`` and ``--world-loss``: messages the transport loses on purpose (seeded by ``--seed``)."""
    p.add_argument(
        "--loss",
        type=loss_probability,
        default=0.0,
        metavar="P",
        help="fraction of module-to-module messages lost (default: 0)",
    )
    p.add_argument(
        "--world-loss",
        type=loss_probability,
        default=0.0,
        metavar="P",
        help="fraction of messages between the world and the Catoms lost (default: 0)",
    )


def cell_argument(text: str) -> tuple[int, int, int]:
    """``parse_cell`` for argparse ``type=``: a bad cell becomes argparse's own one-line usage error."""
    try:
        return parse_cell(text)
    except UsageError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def parse_cell(text: str) -> tuple[int, int, int]:
    parts = text.replace("(", "").replace(")", "").split(",")
    try:
        if len(parts) != 3:
            raise ValueError
        x, y, z = (int(p) for p in parts)
    except ValueError:
        raise UsageError(f"{text!r} is not a cell: expected three integers x,y,z") from None
    return (x, y, z)


def cell_key(cell: Sequence[int]) -> str:
    return "{},{},{}".format(*cell)


SCHEMA_VERSIONS = {"compare": 2, "reconfigure": 2}  # the others are at 1 (docs/results.md says what changed)


def schema_id(command: str) -> str:
    """The ``schema`` value of a command's JSON: ``catomnav.<command>/<version>`` (docs/results.md)."""
    return f"catomnav.{command}/{SCHEMA_VERSIONS.get(command, 1)}"


def print_json(data: Mapping[str, Any], *, schema: str) -> None:
    """One JSON line on stdout, its ``schema`` key first (the version of the keys that follow)."""
    sys.stdout.write(json.dumps({"schema": schema, **data}, indent=None, separators=(", ", ": ")) + "\n")
    sys.stdout.flush()


def add_csv_argument(p: argparse.ArgumentParser, what: str) -> None:
    """``--csv FILE``: the command's table also written as CSV (checked before any work)."""
    p.add_argument("--csv", type=output_file, metavar="FILE", help=f"also write {what} to FILE as CSV")


def table(title: str | None, columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> Table:
    out = Table(title=title, title_justify="left")
    for i, c in enumerate(columns):
        out.add_column(c, justify="left" if i == 0 else "right")
    for row in rows:
        out.add_row(*("-" if v is None else str(v) for v in row))
    return out


@contextmanager
def as_usage_error(*kinds: type[Exception]) -> Iterator[None]:
    """Report ``kinds`` (``ValueError`` if none) raised inside as bad input: one line on stderr, exit 2."""
    caught = kinds or (ValueError,)
    try:
        yield
    except caught as error:
        raise UsageError(str(error)) from None
