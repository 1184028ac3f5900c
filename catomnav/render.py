"""A 3D picture of a structure, its mover, its goals and paths: the figure a paper shows."""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from .console import atomic_output
from .sim.lattice import Cell, world_position
from .sim.world import World

PATH_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink")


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


def render_before_after(
    out: str | os.PathLike[str], before: World, after: World, titles: tuple[str, str] = ("before", "after"), title: str = ""
) -> None:
    """Two structures side by side on the same axes (a reconfiguration's initial and final shape)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    everything = _xyz([*before.cells, *after.cells])
    lo, hi = everything.min(axis=0) - 0.5, everything.max(axis=0) + 0.5
    fig = plt.figure(figsize=(13, 6.5), dpi=110)
    for k, (world, name) in enumerate(zip((before, after), titles, strict=True)):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        pts = _xyz(world.cells)
        if len(pts):
            ax.scatter(*pts.T, s=40, c=pts[:, 2], cmap="viridis", edgecolors="dimgrey", linewidths=0.3, depthshade=True)
        ax.set_box_aspect(tuple(hi - lo))
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        ax.view_init(elev=22, azim=-60)
        ax.set_title(f"{name} ({len(world)} Catoms)")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    with atomic_output(out, "wb") as handle:
        fig.savefig(handle, format="png")
    plt.close(fig)
