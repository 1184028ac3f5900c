"""Reconfiguration speed: wall time per round and peak memory of one run in a fresh process, beside the earlier figures.

Each run goes in its own interpreter (memory transport, seed 0), so that its peak RSS
(``ru_maxrss``) is the run's alone: imports, plan, world, firmware and the placement search's caches.
The earlier figures are those issue 33 quotes for the code before it (same machine class), and the CPU
seconds of main before the goal-directed searches, measured alone on this machine.
"""

from __future__ import annotations

import json
import subprocess
import sys
from typing import Any

CHILD = """
import json, resource, sys, time
from catomnav.runners.reconfiguration import ReconfigureConfig, run_reconfiguration
began = time.perf_counter()
result = run_reconfiguration(ReconfigureConfig(scenario=sys.argv[1], method=sys.argv[2]))
print(json.dumps({
    "success": result.success, "units_moved": result.units_moved, "units": result.units, "catoms": result.catoms,
    "time_steps": result.time_steps, "motions": result.motions, "messages": result.messages["total"],
    "wall_s": time.perf_counter() - began, "cpu_s": time.process_time(),
    "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
}))
"""

#: (scenario, method) measured, the policy on the issue's scenarios, both methods on the scale test.
RUNS: tuple[tuple[str, str], ...] = (
    ("ltoc1", "rl"),
    ("ltoc", "rl"),
    ("humanoid", "rl"),
    ("humanoid", "astar"),
    ("humanoid3d", "rl"),
    ("ltoc1-on-block", "astar"),
    ("ltoc1-on-block", "rl"),
)
EARLIER = {  # issue 33 (the code before it), then main before the goal-directed searches (CPU s), memory transport, seed 0
    ("ltoc1", "rl"): "17 s; main: 4.6 s CPU",
    ("ltoc", "rl"): "~95 s; main: 24.3 s CPU",
    ("humanoid", "rl"): "main: 21.2 s CPU",
    ("humanoid", "astar"): "main: 16.1 s CPU",
    ("humanoid3d", "rl"): "42 min (44 with A*), 420-525 MB",
    ("ltoc1-on-block", "astar"): "19.4 s CPU (docs/speed.md)",
    ("ltoc1-on-block", "rl"): "21.1 s CPU (docs/speed.md)",
}
BARS = {  # issue 33's bars: wall seconds, peak MB
    ("ltoc", "rl"): (20, None),
    ("humanoid", "rl"): (60, None),
    ("humanoid", "astar"): (60, None),
    ("humanoid3d", "rl"): (300, 300),
    ("ltoc1-on-block", "astar"): (1800, None),
    ("ltoc1-on-block", "rl"): (1800, None),
}


def measure(name: str, method: str) -> dict[str, Any]:
    """One run of ``name`` with ``method`` in a fresh interpreter: counts, wall and CPU seconds, peak RSS."""
    done = subprocess.run([sys.executable, "-c", CHILD, name, method], capture_output=True, text=True, check=True)
    found = json.loads(done.stdout.strip().splitlines()[-1])
    found["ms_per_round"] = 1000 * found["wall_s"] / max(found["time_steps"], 1)
    return found


def _goal(run: tuple[str, str]) -> str:
    wall, memory = BARS.get(run, (None, None))
    parts = ([f"<= {wall:,} s"] if wall else []) + ([f"<= {memory} MB"] if memory else [])
    return ", ".join(parts)


def speed_rows(runs: tuple[tuple[str, str], ...] = RUNS) -> tuple[list[tuple[str, str, str]], dict[str, Any]]:
    """The table rows and JSON of every run in ``runs``, measured one after the other."""
    rows, data = [], {}
    for name, method in runs:
        found = measure(name, method)
        data[f"{name} {method}"] = {**found, "earlier": EARLIER.get((name, method))}
        done = "done" if found["success"] else f"{found['units_moved']}/{found['units']} units"
        rows += [
            (
                f"{name} {method} ({found['catoms']:,} Catoms): rounds, wall (s), ms/round",
                f"{found['time_steps']:,}, {found['wall_s']:.1f}, {found['ms_per_round']:.1f}",
                f"{_goal((name, method))} ({done})",
            ),
            (
                f"{name} {method}: CPU (s), peak RSS (MB)",
                f"{found['cpu_s']:.1f}, {found['peak_rss_mb']:.0f}",
                f"earlier: {EARLIER[name, method]}" if (name, method) in EARLIER else "",
            ),
        ]
    return rows, data
