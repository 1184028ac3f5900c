"""Every built-in reconfiguration with both methods, and the small ones with 1-3 faults of each kind: rounds,
rotations and messages, against the original C++ runs.

Slow (about 8 min on 2 cores): the runs go two at a time, and humanoid3d (1,800 Catoms; about an
hour a method, two runs side by side) is left out unless ``--all`` is given
(``.venv/bin/python bench/reconfigure_scenarios.py --all``). The anchors are the numbers the issue
quotes from the original RePoSt/ASAPs code (centralised flow, and the distributed
generations where the centralised one does not finish).
"""

from __future__ import annotations

import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from common import report
from reconfigure import summary

from catomnav.runners.reconfiguration import ReconfigureConfig, run_reconfiguration
from catomnav.sim.faults import FAULT_KINDS
from catomnav.sim.reconfiguration_scenarios import reconfiguration_names

METHODS = ("astar", "rl")
ANCHORS = {  # the best original runs: rounds, rotations, messages (humanoid: fewest of the distributed generations)
    "ltoc": (810, 7254, 74928),
    "humanoid": (1575, None, 167884),
}
FAULT_SCENARIOS = ("tower-to-row", "ltoc1")
SLOW = ("humanoid3d", "ltoc1-on-block")

Job = tuple[str, str, int, str]  # scenario, method, faults, fault kind


def run(name: str, method: str, faults: int = 0, kind: str = "connector") -> dict[str, Any]:
    return summary(run_reconfiguration(ReconfigureConfig(scenario=name, method=method, faults=faults, kind=kind)))


def run_all(jobs: list[Job]) -> dict[Job, dict[str, Any]]:
    """Every job, two at a time, the slowest first; each printed as it ends (a long run shows how it goes)."""
    found: dict[Job, dict[str, Any]] = {}
    with ProcessPoolExecutor(max_workers=2) as pool:
        running = {pool.submit(run, *job): job for job in reversed(jobs)}
        for future in as_completed(running):
            job = running[future]
            found[job] = future.result()
            print(f"{job}: {found[job]}", flush=True)
    return found


def _row(label: str, result: dict[str, Any]) -> tuple[str, str, str]:
    done = "done" if result["success"] else f"{result['units_moved']}/{result['units']} units"
    if not result["target_reachable"]:
        done += ", proven unreachable"
    counts = f"{result['time_steps']:,} / {result['motions']:,} / {result['messages']:,}"
    return f"{label}: rounds / rotations / messages", counts, done


def main(everything: bool = False) -> None:
    names = [n for n in reconfiguration_names() if everything or n not in SLOW]
    plain: list[Job] = [(name, method, 0, "connector") for name in names for method in METHODS]
    faulty: list[Job] = [
        (name, method, k, kind) for name in FAULT_SCENARIOS for kind in FAULT_KINDS for k in (1, 2, 3) for method in METHODS
    ]
    found = run_all(faulty + plain)
    data: dict[str, Any] = {name: {} for name in names}
    rows = []
    for name, method, _, _ in plain:
        data[name][method] = found[name, method, 0, "connector"]
        rows.append(_row(f"{name} {method}", data[name][method]))
        anchor = ANCHORS.get(name)
        if anchor is not None and method == METHODS[0]:
            rows.append((f"{name}: best original run", " / ".join("-" if a is None else f"{a:,}" for a in anchor), ""))
    data["faults"] = []
    for job in faulty:
        name, method, k, kind = job
        data["faults"].append({"scenario": name, "method": method, "faults": k, "kind": kind, **found[job]})
        rows.append(_row(f"{name} {method}, {k} {kind} fault(s)", found[job]))
    data["anchors"] = {name: dict(zip(("time_steps", "motions", "messages"), a, strict=True)) for name, a in ANCHORS.items()}
    report("reconfigure_scenarios", rows, data)


if __name__ == "__main__":
    main(everything="--all" in sys.argv[1:])
