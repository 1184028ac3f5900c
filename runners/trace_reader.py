"""Reading a trace file back (``runners.trace``), within stated bounds: a trace is input to ``catomnav view``.

The file is read line by line, never whole: a line longer than ``line_bytes``, a file larger than
``file_bytes``, more than ``steps`` time steps or more than ``catoms`` Catoms in an episode is refused
with a :class:`TraceError` naming the file, the line and what is wrong. Every line is checked for the
shape the viewer needs (types of the header's cells, of each motion); unknown keys are kept as they
are, so a newer minor addition does not break an older viewer. A trace without a ``result`` line
(``FILE.partial`` of an interrupted run) reads as an episode whose ``result`` is None.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

from ..sim.input_files import MIB, InputFileError, load_json
from .trace import FORMAT, TIME_UNITS, VERSION


class TraceError(InputFileError):
    """A trace file refused: unreadable, too large, or not a trace of this format."""


@dataclass(frozen=True)
class TraceLimits:
    """What a trace may hold before the reader refuses it."""

    file_bytes: int = 512 * MIB
    line_bytes: int = 64 * MIB  # a header of 100,000 Catoms with their MMs is about 10 MB
    steps: int = 1_000_000  # time steps of one episode
    catoms: int = 200_000
    episodes: int = 10_000
    json_depth: int = 8


TRACE_LIMITS = TraceLimits()


@dataclass
class TraceEpisode:
    """One episode of a trace: its header, its steps in order, its result (None if the run was interrupted)."""

    header: dict[str, Any]
    steps: list[dict[str, Any]] = field(default_factory=list)
    result: dict[str, Any] | None = None

    @property
    def time_unit(self) -> str:
        return str(self.header["time_unit"])


def _cell(value: Any) -> bool:
    return isinstance(value, list) and len(value) == 3 and all(isinstance(v, int) and not isinstance(v, bool) for v in value)


def _check_header(record: dict[str, Any], limits: TraceLimits) -> str | None:
    """What is wrong with a header line, or None."""
    if record.get("format") != FORMAT:
        return f"not a {FORMAT} file (format {record.get('format')!r})"
    version = record.get("version")
    if not isinstance(version, int) or version > VERSION or version < 1:
        return f"trace version {version!r} is not one this catomnav reads (1..{VERSION})"
    if record.get("time_unit") not in TIME_UNITS:
        return f"unknown time unit {record.get('time_unit')!r}"
    catoms = record.get("catoms")
    if not isinstance(catoms, list):
        return "the header has no list of catoms"
    if len(catoms) > limits.catoms:
        return f"{len(catoms):,} Catoms, more than the limit of {limits.catoms:,}"
    for row in catoms:
        if not (isinstance(row, list) and len(row) == 4 and isinstance(row[0], int) and _cell(row[1:])):
            return "a Catom is not [id, x, y, z]"
    for mm in [m for group in (record.get("mms") or {}).values() for m in group]:
        if not (
            isinstance(mm, dict) and _cell(mm.get("mm")) and all(_cell(c) for c in mm.get("frame", []) + mm.get("filling", []))
        ):
            return "an MM is not {mm: [X,Y,Z], frame: cells, filling: cells}"
    return None


def _check_step(record: dict[str, Any]) -> str | None:
    if not isinstance(record.get("t"), int):
        return "a step without its time t"
    motions = record.get("motions")
    if not isinstance(motions, list):
        return "a step without its list of motions"
    for m in motions:
        if not (
            isinstance(m, dict) and isinstance(m.get("module"), int) and all(_cell(m.get(k)) for k in ("from", "to", "pivot"))
        ):
            return "a motion is not {module, from, to, pivot}"
    for key in ("messages", "counters", "denied"):
        if not isinstance(record.get(key, {}), dict):
            return f"a step whose {key} is not an object"
    return None


def read_trace(path: str | os.PathLike[str], limits: TraceLimits = TRACE_LIMITS) -> list[TraceEpisode]:
    """Every episode of the trace at ``path``, checked against ``limits`` (a :class:`TraceError` if not)."""
    where = os.fspath(path)
    try:
        handle = open(where, "rb")
    except OSError as error:
        raise TraceError(f"{where}: cannot read the file ({error.strerror or error})") from None
    episodes: list[TraceEpisode] = []
    read = 0
    with handle:
        for number, raw in enumerate(iter(lambda: handle.readline(limits.line_bytes + 1), b""), start=1):
            read += len(raw)
            if read > limits.file_bytes:
                raise TraceError(f"{where}: the trace is larger than the limit of {limits.file_bytes:,} bytes")
            if len(raw) > limits.line_bytes:
                raise TraceError(f"{where}: line {number} is longer than the limit of {limits.line_bytes:,} bytes")
            problem = _take(episodes, raw, where, number, limits)
            if problem:
                raise TraceError(f"{where}: line {number}: {problem}")
    if not episodes:
        raise TraceError(f"{where}: an empty trace (no header line)")
    return episodes


def _take(episodes: list[TraceEpisode], raw: bytes, where: str, number: int, limits: TraceLimits) -> str | None:
    """Add one line to ``episodes``; what is wrong with it, or None."""
    if not raw.strip():
        return None
    try:
        record = load_json(raw.decode("utf-8"), f"{where}: line {number}", limits.json_depth)
    except UnicodeDecodeError:
        return "not UTF-8 text"
    except InputFileError as error:  # invalid or too deeply nested JSON: the message names the file and the line
        raise TraceError(str(error)) from None
    if not isinstance(record, dict):
        return "not a JSON object"
    kind = record.get("type")
    if kind == "header":
        if len(episodes) >= limits.episodes:
            return f"more than {limits.episodes:,} episodes"
        problem = _check_header(record, limits)
        if problem is None:
            episodes.append(TraceEpisode(record))
        return problem
    if not episodes:
        return "the first line is not a header"
    episode = episodes[-1]
    if episode.result is not None:
        return f"a {kind!r} line after the episode's result"
    if kind == "step":
        if len(episode.steps) >= limits.steps:
            return f"more than {limits.steps:,} steps in one episode"
        problem = _check_step(record)
        if problem is None:
            episode.steps.append(record)
        return problem
    if kind == "result":
        result = record.get("result")
        if not isinstance(result, dict):
            return "a result line without its result object"
        episode.result = result
        return None
    return f"unknown line type {kind!r}"
