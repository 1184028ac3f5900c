"""Trace files: a run written as JSON lines while it goes, for ``catomnav view`` and for one's own scripts.

A trace is one header line (what was run: the command, the scenario, the seed, the Catoms' cells, the
meta-modules, the units, the faults), then one ``step`` line per time step (a round of a
reconfiguration, a motion attempt of a navigation: its motions, its messages by kind, the faults that
appeared, the counters so far), then one ``result`` line (the command's JSON result). ``compare``
writes one such episode after the other into one file, each line naming its ``episode``. The format
is documented in docs/traces.md; ``FORMAT`` and ``VERSION`` name it in every header.

The lines are written to ``FILE.partial`` and flushed as the run goes (``tail -f`` shows it), so a
long run never holds its trace in memory; ``close`` renames the finished file to ``FILE``. A run that
is interrupted leaves ``FILE.partial`` without its result line, which ``catomnav view`` still reads.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Self

from ..sim.faults import ConnectorFault, DeadModule, Fault, FaultyCell, describe
from ..sim.lattice import Cell
from ..sim.output_files import current_umask
from ..sim.world import Motion, World

FORMAT = "catomnav-trace"
VERSION = 1
PARTIAL_SUFFIX = ".partial"
TIME_UNITS = ("round", "attempt")  # a reconfiguration's round; a navigation's motion attempt, granted or denied


def fault_json(fault: Fault, after_motions: int | None = None) -> dict[str, Any]:
    """A fault as a trace names it: its kind, what it hits, its text, and when it appears (None: from the start)."""
    out: dict[str, Any] = {
        "kind": "connector" if isinstance(fault, ConnectorFault) else "cell" if isinstance(fault, FaultyCell) else "module"
    }
    if isinstance(fault, ConnectorFault):
        out |= {"module": fault.module, "direction": fault.direction}
    elif isinstance(fault, FaultyCell):
        out["cell"] = list(fault.cell)
    elif isinstance(fault, DeadModule):
        out["module"] = fault.module
    out["text"] = describe(fault)
    out["after_motions"] = after_motions
    return out


def motion_json(motion: Motion) -> dict[str, Any]:
    return {"module": motion.module, "from": list(motion.source), "to": list(motion.target), "pivot": list(motion.pivot)}


def catoms_json(world: World) -> list[list[int]]:
    """Every Catom as ``[id, x, y, z]`` (lattice cells), by id."""
    return [[m.id, *m.cell] for m in sorted(world, key=lambda m: m.id)]


def cells_json(cells: Iterable[Cell]) -> list[list[int]]:
    return [list(c) for c in cells]


def by_kind_delta(now: Mapping[str, int], before: Mapping[str, int]) -> dict[str, int]:
    """The messages of each kind counted since ``before`` (kinds with none left out)."""
    return {kind: n - before.get(kind, 0) for kind, n in now.items() if n != before.get(kind, 0)}


class TraceWriter:
    """Streams one trace file (``FILE.partial`` while it is written, ``FILE`` once closed).

    ``episode`` numbers the episodes of a file that holds several (``compare``); ``header`` starts one,
    ``step`` adds a time step to it, ``result`` ends it. Every line is flushed as it is written.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.partial = self.path.with_name(self.path.name + PARTIAL_SUFFIX)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._handle: IO[str] | None = self.partial.open("w", encoding="utf-8")
        os.chmod(self.partial, 0o666 & ~current_umask())
        self.episode = -1
        self.steps = 0

    def _line(self, record: dict[str, Any]) -> None:
        assert self._handle is not None, "the trace is closed"
        self._handle.write(json.dumps(record, separators=(",", ":")) + "\n")
        self._handle.flush()

    def header(self, command: str, time_unit: str, **fields: Any) -> None:
        """Start an episode: what was run (``fields``: scenario, seed, catoms, ...)."""
        if time_unit not in TIME_UNITS:
            raise ValueError(f"time unit must be one of {', '.join(TIME_UNITS)}, got {time_unit!r}")
        self.episode += 1
        self.steps = 0
        self._line(
            {"type": "header", "format": FORMAT, "version": VERSION, "episode": self.episode, "command": command}
            | {"time_unit": time_unit}
            | fields
        )

    def step(
        self,
        t: int,
        motions: Sequence[Motion],
        messages: Mapping[str, int],
        counters: Mapping[str, Any],
        faults: Sequence[Mapping[str, Any]] = (),
        denied: Mapping[str, int] | None = None,
    ) -> None:
        """Time step ``t``: the motions carried out, the messages sent by kind, the faults that appeared, counters so far."""
        record: dict[str, Any] = {
            "type": "step",
            "episode": self.episode,
            "t": t,
            "motions": [motion_json(m) for m in motions],
        }
        record |= {
            "messages": dict(messages),
            "faults": list(faults),
            "denied": dict(denied or {}),
            "counters": dict(counters),
        }
        self._line(record)
        self.steps += 1

    def result(self, result: Mapping[str, Any]) -> None:
        """End the episode with the command's JSON result."""
        self._line({"type": "result", "episode": self.episode, "steps": self.steps, "result": dict(result)})

    def close(self) -> None:
        """Flush to disk and rename ``FILE.partial`` to ``FILE``."""
        if self._handle is None:
            return
        handle, self._handle = self._handle, None
        try:
            handle.flush()
            os.fsync(handle.fileno())
        finally:
            handle.close()
        os.replace(self.partial, self.path)

    def abandon(self) -> None:
        """Stop writing, leaving ``FILE.partial`` (the run was interrupted)."""
        if self._handle is not None:
            self._handle.close()
            self._handle = None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        if kind is None:
            self.close()
        else:
            self.abandon()
