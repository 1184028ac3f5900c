"""``catomnav view``: a trace (``runners.trace``) as one self-contained HTML page that plays the run in 3D.

The page embeds plotly.js (the offline bundle of the ``plotly`` package, extra ``view``) and the run's
data: the Catoms' world positions at the start, each step's motions, the MM frames, the faults, the
counters. Its own script replays the motions (forward one step at a time, backward from a checkpoint),
so the page grows with the motions, not with steps times Catoms. Nothing is fetched at view time.

Bounds (``ViewLimits``): more Catoms than ``catoms`` is refused; more steps than ``steps`` are merged
into that many (consecutive steps joined, the page says so); trails are drawn for at most
``trail_motions`` motions (the latest ones beyond that).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Any

from ..sim.input_files import InputFileError
from ..sim.lattice import Cell, neighbour, world_position
from ..sim.output_files import atomic_output
from .trace_reader import TraceEpisode
from .viewer_page import page_html

UNIT_COLOURS = (
    "#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22",
    "#393b79", "#e7969c", "#637939", "#d6616b", "#3182bd", "#fd8d3c", "#74c476", "#9e9ac8",
)  # fmt: skip
STATIC_COLOUR = "#c8c8c8"
MOVER_COLOUR = "#dc143c"
DEAD_COLOUR = "#202020"


class ViewerError(InputFileError):
    """A trace the viewer cannot show (too many Catoms, no such episode), or plotly missing: exit 2."""


@dataclass(frozen=True)
class ViewLimits:
    catoms: int = 50_000
    steps: int = 5_000  # slider positions; more steps are merged
    trail_motions: int = 200_000

    def __post_init__(self) -> None:
        if min(self.catoms, self.steps, self.trail_motions) < 1:
            raise ValueError("viewer limits must be at least 1")


VIEW_LIMITS = ViewLimits()


def _pos(cell: Cell | list[int]) -> list[float]:
    return [round(v, 4) for v in world_position((int(cell[0]), int(cell[1]), int(cell[2])), 1.0)]


def _ring(cells: list[list[int]]) -> list[list[float] | None]:
    """A closed polyline through ``cells`` (an MM frame in ring order), ended by a gap."""
    points: list[list[float] | None] = [_pos(c) for c in cells]
    return [*points, points[0], None] if points else []


def _groups(header: dict[str, Any], ids: list[int]) -> tuple[list[dict[str, str]], list[int]]:
    """The colour group of every Catom: its unit, the mover, a dead module, or the rest."""
    groups = [{"name": "other Catoms", "colour": STATIC_COLOUR}]
    of: dict[int, int] = {}
    for k, unit in enumerate(header.get("units") or []):
        groups.append({"name": f"unit {unit.get('unit', k)}", "colour": UNIT_COLOURS[k % len(UNIT_COLOURS)]})
        for member in unit.get("members", []):
            of[int(member)] = len(groups) - 1
    if isinstance(header.get("mover"), int):
        groups.append({"name": "mover", "colour": MOVER_COLOUR})
        of[header["mover"]] = len(groups) - 1
    dead = [f["module"] for f in header.get("faults") or [] if f.get("kind") == "module" and f.get("after_motions") is None]
    if dead:
        groups.append({"name": "dead modules", "colour": DEAD_COLOUR})
        for module in dead:
            of[int(module)] = len(groups) - 1
    return groups, [of.get(i, 0) for i in ids]


def _faults(header: dict[str, Any], cells: dict[int, list[int]], steps: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each fault as a marker: where it is drawn, its text, and the slider position from which it is shown."""
    appear: dict[str, int] = {}
    for k, step in enumerate(steps):
        for fault in step.get("faults", []):
            appear.setdefault(str(fault.get("text")), k + 1)
    out = []
    for fault in header.get("faults") or []:
        kind, text = fault.get("kind"), str(fault.get("text"))
        if kind == "cell" and fault.get("cell"):
            at = _pos(fault["cell"])
        elif fault.get("module") in cells:
            cell = cells[fault["module"]]
            at = _pos(cell)
            if kind == "connector":  # half-way to the neighbour the broken connector faces
                other = _pos(neighbour((cell[0], cell[1], cell[2]), int(fault["direction"])))
                at = [round((a + b) / 2, 4) for a, b in zip(at, other, strict=True)]
        else:
            continue
        out.append(
            {"kind": kind, "at": at, "text": text, "from": 0 if fault.get("after_motions") is None else appear.get(text, 0)}
        )
    return out


def _merge(steps: list[dict[str, Any]], limit: int) -> tuple[list[dict[str, Any]], int]:
    """At most ``limit`` steps: runs of consecutive steps joined (motions in order, messages summed, last counters)."""
    if len(steps) <= limit:
        return steps, 1
    every = -(-len(steps) // limit)
    merged = []
    for a in range(0, len(steps), every):
        run = steps[a : a + every]
        messages: dict[str, int] = {}
        denied: dict[str, int] = {}
        for s in run:
            for key, n in s.get("messages", {}).items():
                messages[key] = messages.get(key, 0) + int(n)
            for key, n in s.get("denied", {}).items():
                denied[key] = denied.get(key, 0) + int(n)
        merged.append(
            {
                "t": run[-1]["t"],
                "motions": [m for s in run for m in s["motions"]],
                "messages": messages,
                "denied": denied,
                "faults": [f for s in run for f in s.get("faults", [])],
                "counters": run[-1].get("counters", {}),
            }
        )
    return merged, every


def view_data(episode: TraceEpisode, limits: ViewLimits = VIEW_LIMITS) -> dict[str, Any]:
    """What the page needs of ``episode``, in world coordinates (block size 1)."""
    header = episode.header
    rows = header["catoms"]
    if len(rows) > limits.catoms:
        raise ViewerError(f"the trace has {len(rows):,} Catoms, more than the viewer's limit of {limits.catoms:,}")
    ids = [int(r[0]) for r in rows]
    index = {i: k for k, i in enumerate(ids)}
    cells = {int(r[0]): r[1:] for r in rows}
    steps, every = _merge(episode.steps, limits.steps)
    moves, unknown = [], 0
    for step in steps:
        flat: list[float] = []
        for m in step["motions"]:
            if m["module"] not in index:
                unknown += 1
                continue
            flat += [index[m["module"]], *_pos(m["to"])]
        moves.append(flat)
    if unknown:
        raise ViewerError(f"the trace moves {unknown} Catom(s) its header does not list")
    groups, group = _groups(header, ids)
    mms = header.get("mms") or {}
    result = episode.result
    return {
        "title": f"{header.get('command')} {header.get('scenario')} (seed {header.get('seed')}, {header.get('method', '')})",
        "time_unit": episode.time_unit,
        "every": every,
        "t": [s["t"] for s in steps],
        "ids": ids,
        "pos": [_pos(r[1:]) for r in rows],
        "groups": groups,
        "group": group,
        "moves": moves,
        "trail_motions": limits.trail_motions,
        "messages": [sum(int(n) for n in s.get("messages", {}).values()) for s in steps],
        "by_kind": [s.get("messages", {}) for s in steps],
        "denied": [sum(int(n) for n in s.get("denied", {}).values()) for s in steps],
        "counters": [s.get("counters", {}) for s in steps],
        "frames": [p for mm in mms.get("initial", []) for p in _ring(mm.get("frame", []))],
        "targets": [p for mm in mms.get("target", []) for p in _ring(mm.get("frame", []))],
        "faults": _faults(header, cells, episode.steps),
        "goal": _pos(header["goal"]) if header.get("goal") else None,
        "units": len(header.get("units") or []),
        "result": None
        if result is None
        else {k: result.get(k) for k in ("success", "motions", "time_steps", "reason") if k in result},
    }


def plotly_bundle() -> str:
    """plotly.js, minified, from the ``plotly`` package (the ``view`` extra)."""
    try:
        from plotly.offline import get_plotlyjs
    except ImportError:
        raise ViewerError("the viewer needs plotly: pip install 'catomnav[view]'") from None
    return get_plotlyjs()


def write_view(episode: TraceEpisode, out: str | os.PathLike[str], limits: ViewLimits = VIEW_LIMITS) -> dict[str, Any]:
    """Write the page of ``episode`` to ``out`` (atomically); returns the data it embeds."""
    data = view_data(episode, limits)
    html = page_html(plotly_bundle(), json.dumps(data, separators=(",", ":")))
    with atomic_output(out) as handle:
        handle.write(html)
    return data
