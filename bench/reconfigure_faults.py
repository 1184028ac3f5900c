"""Fault-tolerant reconfiguration (issue 32): every run ends in success or in a proven ``target_reachable: false``.

The bars: tower-to-row with the learned policy, 1-3 faults of each kind, seeds 0-2; ltoc1 with 2 dead
modules and with 2 faulty cells (seed 0); ltoc with 3 faults appearing during the run, against the
fault-free run. Each run prints its outcome (success, proven unreachable, unreachable with a unit
stranded, stall or livelock), rounds, motions, messages and re-plans. Slow (ltoc four times, about
15 min on 2 cores beside other work): the runs go two at a time (``.venv/bin/python bench/run.py
reconfigure_faults``).
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from common import report

from catomnav.runners.reconfiguration import ReconfigureConfig, run_reconfiguration
from catomnav.sim.faults import FAULT_KINDS

Job = tuple[str, str, int, str, int, int | None]  # scenario, method, faults, kind, seed, fault round (None: at the start)

KEYS = ("scenario", "method", "faults", "kind", "seed", "fault_round")
DURING_RUN = 100  # rounds: when the faults of the ltoc runs appear (units are on their way by then)


def jobs() -> list[Job]:
    small: list[Job] = [
        ("tower-to-row", "rl", k, kind, seed, None) for kind in FAULT_KINDS for k in (1, 2, 3) for seed in (0, 1, 2)
    ]
    ltoc1: list[Job] = [("ltoc1", "astar", 2, kind, 0, None) for kind in ("module", "cell")]
    ltoc: list[Job] = [("ltoc", "astar", 0, "connector", 0, None)]
    ltoc += [("ltoc", "astar", 3, kind, 0, DURING_RUN) for kind in FAULT_KINDS]
    return ltoc + ltoc1 + small


def outcome(result: dict[str, Any]) -> str:
    if result["success"]:
        return "success"
    if not result["target_reachable"]:
        # proven: the faults alone close the target; else a stranded unit, that cannot back out, stands off it
        return "proven unreachable" if result["replan_log"][-1]["proven"] else "unreachable: unit stranded"
    if result["stall"]:
        return "livelock" if "kept moving" in result["stall"] else "stall"
    return "failed"


def run(job: Job) -> dict[str, Any]:
    name, method, k, kind, seed, fault_round = job
    config = ReconfigureConfig(scenario=name, method=method, faults=k, kind=kind, seed=seed, fault_round=fault_round)
    data = run_reconfiguration(config).to_json()
    keep = ("success", "target_reachable", "time_steps", "motions", "units_moved", "units", "replans", "closed_links")
    found = {key: data[key] for key in keep}
    found.update(messages=data["messages"]["total"], drawn=data["faults"], fault_log=data["fault_log"], stall=data["stall"])
    found["replan_log"] = data["replan_log"]
    found["outcome"] = outcome(data)
    return found


def main() -> None:
    todo = jobs()
    found: dict[Job, dict[str, Any]] = {}
    with ProcessPoolExecutor(max_workers=2) as pool:
        running = {pool.submit(run, job): job for job in todo}
        for future in as_completed(running):
            job = running[future]
            found[job] = future.result()
            print(f"{job}: {found[job]['outcome']}, {found[job]['time_steps']} rounds", flush=True)
    rows = []
    for job in todo:
        name, method, k, kind, seed, at = job
        r = found[job]
        when = "" if at is None else f", appearing at round {at}"
        label = f"{name} {method}, {k} {kind} fault(s), seed {seed}{when}" if k else f"{name} {method}, no fault"
        counts = f"{r['time_steps']:,} / {r['motions']:,} / {r['messages']:,} / {r['replans']}"
        rows.append((f"{label}: rounds / rotations / messages / re-plans", counts, r["outcome"]))
    outcomes = [found[j]["outcome"] for j in todo]
    data = {
        "runs": [dict(zip(KEYS, j, strict=True)) | found[j] for j in todo],
        "outcomes": {o: outcomes.count(o) for o in sorted(set(outcomes))},
    }
    report("reconfigure_faults", rows, data)


if __name__ == "__main__":
    main()
