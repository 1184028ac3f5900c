"""Messages per navigation against the structure's size, hop by hop along the meta-module route (issue 30).

The learned firmware with ``--route mm`` against the gather-graph A* baseline gathering per hop within
the hop's section (``--gather-region section``) and through the whole structure (``whole``), on
paper-3mm (30 Catoms) and scaffolds of 641, 2,161 and 5,121 Catoms, between nearest goals (so that the
navigations, and their hops, keep the same length whatever the size), no faults, in memory. Bar: the
learned firmware's messages per navigation flat in the size, against the whole-structure gather's
growth. Writes bench/results/route_scale.json and route_scale.png.
"""

from __future__ import annotations

import time

from common import RESULTS, report

from catomnav.runners.compare import CompareConfig, run_compare
from catomnav.runners.plots import plot_compare

SIZES = ("paper-3mm", "scaffold-4x4x4", "scaffold-6x6x6", "scaffold-8x8x8")
EPISODES = 20
MAX_STEPS = 200


def main() -> None:
    config = CompareConfig(
        SIZES,
        (0,),
        methods=("rl", "gather-astar"),
        episodes=EPISODES,
        start="near",
        max_steps=MAX_STEPS,
        route="mm",
        gather_regions=("section", "whole"),
    )
    began = time.perf_counter()
    data = run_compare(config)
    wall = time.perf_counter() - began
    plot_compare(data["rows"], RESULTS / "route_scale.png", title="hop by hop between nearest goals, no faults")
    rows = []
    for r in data["rows"]:
        label = r["method"] if r["gather_region"] is None else f"{r['method']} ({r['gather_region']})"
        rows.append(
            (
                f"{r['catoms']} Catoms, {label}: messages / navigation (per motion)",
                f"{r['mean_messages']:.0f} ({r['messages_per_motion'] or 0:.2f})",
                f"success {r['success_rate']:.0%}, {r['mean_length']} motions",
            )
        )
    rows.append(("wall s", f"{wall:.0f}", "report"))
    report("route_scale", rows, {"study": data, "wall_s": wall})
