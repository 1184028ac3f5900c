"""PNG plots of results: learning curves and success/messages curves, written atomically."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

from ..sim.output_files import atomic_output
from .compare import row_label


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(plt: Any, fig: Any, out: str | os.PathLike[str]) -> None:
    """Lay out, write atomically as PNG, and free the figure."""
    fig.tight_layout()
    with atomic_output(out, "wb") as handle:
        fig.savefig(handle, format="png")
    plt.close(fig)


def plot_learning_curve(curve: Sequence[Mapping[str, Any]], out: str | os.PathLike[str]) -> None:
    """Success rate and mean path length (against the A* mean) over training steps."""
    plt = _pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 6), sharex=True, dpi=110)
    steps = [p["steps"] for p in curve]
    top.plot(steps, [p["success_rate"] for p in curve], "-o", ms=3)
    top.set_ylabel("greedy success rate")
    top.set_ylim(-0.05, 1.05)
    top.grid(alpha=0.3)
    bottom.plot(steps, [p["mean_length"] for p in curve], "-o", ms=3, label="policy")
    if curve:
        bottom.axhline(curve[-1]["astar_mean_length"], color="black", ls="--", lw=1, label="A* (shortest)")
    bottom.set_ylabel("mean path length (motions)")
    bottom.set_xlabel("environment steps")
    bottom.legend()
    bottom.grid(alpha=0.3)
    save_figure(plt, fig, out)


def plot_fault_curves(rows: Sequence[Mapping[str, Any]], out: str | os.PathLike[str], title: str = "") -> None:
    """One panel per fault kind: success rate (reachable episodes) against the number of faults, a line per agent."""
    plt = _pyplot()
    kinds = list(dict.fromkeys(r["kind"] for r in rows))
    agents = list(dict.fromkeys(r["agent"] for r in rows))
    fig, axes = plt.subplots(1, len(kinds), figsize=(4.2 * len(kinds), 3.8), sharey=True, dpi=110, squeeze=False)
    for ax, kind in zip(axes[0], kinds, strict=True):
        for agent in agents:
            points = sorted((r["faults"], r["success_rate"]) for r in rows if r["kind"] == kind and r["agent"] == agent)
            ax.plot([p[0] for p in points], [p[1] for p in points], "-o", ms=4, label=agent)
        ax.set_title(f"{kind} faults")
        ax.set_xticks(sorted({r["faults"] for r in rows}))
        ax.set_xlabel("faults per episode")
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("success rate (reachable episodes)")
    axes[0][-1].legend(fontsize=8, loc="lower left")
    if title:
        fig.suptitle(title)
    save_figure(plt, fig, out)


def plot_compare(rows: Sequence[Mapping[str, Any]], out: str | os.PathLike[str], title: str = "") -> None:
    """``catomnav compare``'s rows: messages and success against faults (first scenario) and, with several
    scenarios, against the number of Catoms of the scaffold (at the lowest fault level)."""
    plt = _pyplot()
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    methods = list(dict.fromkeys(row_label(r) for r in rows))
    styles = dict(zip(methods, ["-o", "--s", ":^", "-.D", "-v", "--x"], strict=False))
    lines = 2 if len(scenarios) > 1 else 1
    fig, axes = plt.subplots(lines, 2, figsize=(9.5, 3.9 * lines), dpi=110, squeeze=False)
    lowest = min(r["faults"] for r in rows)
    panels = [("faults", [r for r in rows if r["scenario"] == scenarios[0]], f"faults per episode ({scenarios[0]})")]
    if lines == 2:
        panels.append(("catoms", [r for r in rows if r["faults"] == lowest], f"Catoms in the scaffold ({lowest} faults)"))
    for (x, chosen, xlabel), (messages, success) in zip(panels, axes, strict=True):
        for method in methods:
            mine = sorted((r[x], r["mean_messages"], r["success_rate"]) for r in chosen if row_label(r) == method)
            messages.plot([p[0] for p in mine], [p[1] for p in mine], styles[method], ms=4, label=method)
            success.plot([p[0] for p in mine], [p[2] for p in mine], styles[method], ms=4, label=method)
        messages.set_ylabel("module-to-module messages / navigation")
        success.set_ylabel("success rate (reachable episodes)")
        success.set_ylim(-0.03, 1.03)
        for ax in (messages, success):
            ax.set_xlabel(xlabel)
            ax.grid(alpha=0.3)
            if x == "catoms":
                ax.set_xscale("log")
                ax.set_xticks(sorted({r["catoms"] for r in chosen}), [str(c) for c in sorted({r["catoms"] for r in chosen})])
                ax.minorticks_off()
        if x == "catoms":
            messages.set_yscale("symlog", linthresh=10)
            messages.set_ylim(bottom=0)
    axes[0][0].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    save_figure(plt, fig, out)
