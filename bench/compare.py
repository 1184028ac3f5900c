"""The comparison of issue 6: learned firmware against gather-graph A*, local repair and oracle A*, in memory.

Bars: on paper-3mm with 1 fault on the path, the learned firmware uses >= 10x fewer module-to-module
messages than gather-graph A* at equal or better success (ratio reported for 0-3 faults, faults at
the start and faults appearing on the way); messages per navigation on several scaffold sizes, the
learned firmware's not growing with the size. Writes bench/results/compare.json and two plots.
Wall times are single runs on a shared machine: read them as orders of magnitude.
"""

from __future__ import annotations

import time
from typing import Any

from common import RESULTS, report

from catomnav.compare import CompareConfig, run_compare
from catomnav.plots import plot_compare

PAPER_EPISODES = 110  # 10 per goal
SIZES = ("paper-3mm", "scaffold-2x2x2", "scaffold-3x3x3", "scaffold-4x4x4")
SIZE_EPISODES = 30
SIZE_MAX_STEPS = 200  # the longest paths of scaffold-4x4x4 need more than the default 50 attempts


def timed(config: CompareConfig) -> tuple[dict[str, Any], float]:
    began = time.perf_counter()
    data = run_compare(config)
    return data, time.perf_counter() - began


def ratios(rows: list[dict[str, Any]]) -> dict[int, dict[str, Any]]:
    """Per fault level: gather-astar's messages over rl's, and both success rates."""
    by = {(r["method"], r["faults"]): r for r in rows}
    out = {}
    for (method, faults), rl in by.items():
        if method == "rl":
            gather = by[("gather-astar", faults)]
            out[faults] = {
                "ratio": gather["mean_messages"] / rl["mean_messages"],
                "rl_success": rl["success_rate"],
                "gather_success": gather["success_rate"],
            }
    return out


def main() -> None:
    at_start, start_s = timed(CompareConfig(episodes=PAPER_EPISODES))
    on_the_way, way_s = timed(CompareConfig(episodes=PAPER_EPISODES, mid_episode=1.0))
    sizes, sizes_s = timed(CompareConfig(scenarios=SIZES, faults=(0, 1), episodes=SIZE_EPISODES, max_steps=SIZE_MAX_STEPS))
    plot_compare(at_start["rows"], RESULTS / "compare_paper.png", title="paper-3mm, connector faults on the path")
    plot_compare(sizes["rows"], RESULTS / "compare_sizes.png", title="connector faults on the path, random start/goal pairs")
    rows = []
    for label, data in (("at start", at_start), ("on the way", on_the_way)):
        for faults, r in ratios(data["rows"]).items():
            rows.append(
                (
                    f"paper-3mm, {faults} fault(s) {label}: gather-astar / rl messages",
                    f"{r['ratio']:.2f}",
                    f">= 10 (success rl {r['rl_success']:.1%}, gather {r['gather_success']:.1%})",
                )
            )
    for r in sizes["rows"]:
        if r["faults"] == 0:
            rows.append(
                (
                    f"{r['catoms']} Catoms, {r['method']}: messages / navigation (per motion)",
                    f"{r['mean_messages']:.0f} ({r['messages_per_motion'] or 0:.1f})",
                    f"success {r['success_rate']:.0%}",
                )
            )
    runs = 2 * PAPER_EPISODES * 4 * 4
    rows.append(("paper-3mm: wall ms per run (memory, all methods)", f"{1000 * (start_s + way_s) / runs:.1f}", "report"))
    rows.append(("sizes study: wall s", f"{sizes_s:.0f}", "report"))
    report(
        "compare",
        rows,
        {
            "paper_faults_at_start": at_start,
            "paper_faults_on_the_way": on_the_way,
            "sizes": sizes,
            "wall_s": {"paper_at_start": start_s, "paper_on_the_way": way_s, "sizes": sizes_s},
        },
    )
