"""A 3D picture of a structure, its mover, its goals and paths: the figure a paper shows."""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .console import atomic_output
from .sim.faults import ConnectorFault, Fault, FaultyCell
from .sim.lattice import Cell, neighbour, world_position
from .sim.world import World

PATH_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:cyan", "tab:olive")


def _xyz(cells: Iterable[Cell]) -> np.ndarray:
    return np.array([world_position(c, 1.0) for c in cells], dtype=float).reshape(-1, 3)


def render_scene(
    out: str | os.PathLike[str],
    world: World,
    mover: Cell | None,
    goals: Sequence[Cell] = (),
    paths: Mapping[str, Sequence[Sequence[Cell]]] | None = None,
    title: str = "",
) -> None:
    """Draw Catoms as spheres in world coordinates and each labelled group of paths in one colour."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(8, 7), dpi=120)
    ax = fig.add_subplot(projection="3d")
    static = _xyz(c for c in world.cells if c != mover)
    if len(static):
        ax.scatter(*static.T, s=260, c="lightgrey", edgecolors="dimgrey", alpha=0.55, depthshade=True, label="Catoms")
    if mover is not None:
        ax.scatter(*_xyz([mover]).T, s=320, c="crimson", edgecolors="black", label="mover", depthshade=False)
    if goals:
        ax.scatter(*_xyz(goals).T, s=180, c="gold", marker="*", edgecolors="black", label="goals", depthshade=False)
    for colour, (label, group) in zip(PATH_COLOURS * 4, (paths or {}).items(), strict=False):
        for k, path in enumerate(group):
            pts = _xyz(path)
            if len(pts) < 2:
                continue
            ax.plot(*pts.T, "-o", color=colour, lw=2.0, ms=3, label=label if k == 0 else None)
    everything = _xyz([*world.cells, *goals])
    lo, hi = everything.min(axis=0) - 0.5, everything.max(axis=0) + 0.5
    ax.set_box_aspect(tuple(hi - lo))
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    ax.view_init(elev=22, azim=-60)
    if title:
        ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    with atomic_output(out, "wb") as handle:
        fig.savefig(handle, format="png")
    plt.close(fig)


@dataclass(frozen=True)
class ReconfigurationPicture:
    """What a reconfiguration's picture shows: the shapes before and after, the units (their Catoms), the MM
    frames at the start and of the target, each moved Catom's cells, the faults."""

    before: World
    after: World
    units: Sequence[Sequence[int]]  # the Catoms of each unit, unit by unit
    initial_frames: Sequence[Sequence[Cell]]  # the frame cells of each initial MM, in ring order
    target_frames: Sequence[Sequence[Cell]]
    paths: Mapping[int, Sequence[Cell]]  # Catom -> its cells, the start first
    faults: Sequence[Fault] = ()


MAX_LEGEND_UNITS = 12  # units named in the legend; the others are drawn alike, unnamed


def _frames(ax: Any, frames: Sequence[Sequence[Cell]], colour: str, style: str, label: str) -> None:
    for k, frame in enumerate(frames):
        pts = _xyz([*frame, frame[0]]) if frame else _xyz([])
        if len(pts):
            ax.plot(*pts.T, style, color=colour, lw=1.0, alpha=0.7, label=label if k == 0 else None)


def _fault_points(world: World, faults: Sequence[Fault]) -> np.ndarray:
    """Where each fault is drawn: a faulty cell, a dead module, or half-way along a broken connector."""
    points = []
    for fault in faults:
        if isinstance(fault, FaultyCell):
            points.append(world_position(fault.cell, 1.0))
        elif fault.module in world.ids:
            cell = world.cell_of(fault.module)
            here = np.array(world_position(cell, 1.0))
            if isinstance(fault, ConnectorFault):
                here = (here + np.array(world_position(neighbour(cell, fault.direction), 1.0))) / 2
            points.append(tuple(here))
    return np.array(points, dtype=float).reshape(-1, 3)


def render_reconfiguration(out: str | os.PathLike[str], picture: ReconfigurationPicture, title: str = "") -> None:
    """The initial and the final shape side by side on the same axes, with a legend: units in colours (at the
    start and at the end), MM frames (the initial ones, then the target's), the paths of the moved Catoms, faults."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = picture
    everything = _xyz([*p.before.cells, *p.after.cells])
    lo, hi = everything.min(axis=0) - 0.5, everything.max(axis=0) + 0.5
    unit_of = {m: k for k, members in enumerate(p.units) for m in members}
    fig = plt.figure(figsize=(14, 7), dpi=110)
    panels = ((p.before, "before", p.initial_frames, "grey", "MM frames (start)"),
              (p.after, "after", p.target_frames, "tab:green", "MM frames (target)"))  # fmt: skip
    for k, (world, name, frames, colour, label) in enumerate(panels):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        _frames(ax, frames, colour, "-" if k == 0 else "--", label)
        rest = _xyz(m.cell for m in world if m.id not in unit_of)
        if len(rest):
            ax.scatter(*rest.T, s=28, c="lightgrey", edgecolors="dimgrey", linewidths=0.3, alpha=0.5, label="other Catoms")
        for u, members in enumerate(p.units):
            pts = _xyz(world.cell_of(m) for m in members if m in world.ids)
            named = u < MAX_LEGEND_UNITS
            label_u = f"unit {u}" if named else ("other units" if u == MAX_LEGEND_UNITS else None)
            ax.scatter(*pts.T, s=40, color=PATH_COLOURS[u % len(PATH_COLOURS)] if named else "tab:gray", edgecolors="black",
                       linewidths=0.4, depthshade=False, label=label_u)  # fmt: skip
            if k == 1:
                for m in members:
                    path = _xyz(p.paths.get(m, ()))
                    if len(path) > 1:
                        ax.plot(*path.T, "-", color=PATH_COLOURS[u % len(PATH_COLOURS)], lw=0.8, alpha=0.6,
                                label="paths" if u == 0 and m == members[0] else None)  # fmt: skip
        faults = _fault_points(world, p.faults)
        if len(faults):
            ax.scatter(*faults.T, s=60, c="red", marker="x", depthshade=False, label="faults")
        ax.set_box_aspect(tuple(hi - lo))
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        ax.view_init(elev=22, azim=-60)
        ax.set_title(f"{name} ({len(world)} Catoms)")
        ax.legend(loc="upper left", fontsize=7, ncol=2)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    with atomic_output(out, "wb") as handle:
        fig.savefig(handle, format="png")
    plt.close(fig)
