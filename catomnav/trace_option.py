"""The ``--trace FILE`` option of the commands that run something (``launch``, ``compare``, ``reconfigure``)."""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from contextlib import contextmanager

from .console import output_file
from .runners.trace import PARTIAL_SUFFIX, TraceWriter


def add_trace_argument(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument(
        "--trace",
        type=output_file,
        metavar="FILE",
        help=f"write {what} step by step as JSON lines (docs/traces.md), streamed to FILE{PARTIAL_SUFFIX} until it ends;"
        " `catomnav view FILE` plays it",
    )


@contextmanager
def trace_writer(path: str | None) -> Iterator[TraceWriter | None]:
    """The trace of ``--trace`` (None without it): renamed into place at the end, left ``.partial`` on an error."""
    if path is None:
        yield None
        return
    with TraceWriter(path) as writer:
        yield writer
