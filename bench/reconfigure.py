"""Meta-module reconfiguration: rounds per second and wall time, in memory and over Zenoh, same counts on both; then
the speed runs (wall time per round and peak memory of ltoc1, ltoc, humanoid, humanoid3d and the ~10,000-Catom
scale test, each in a fresh process, beside the earlier figures: ``reconfigure_speed``)."""

from __future__ import annotations

from typing import Any

from common import report
from reconfigure_speed import speed_rows

from catomnav.runners.reconfiguration import ReconfigureConfig, ReconfigureResult, run_reconfiguration

SCENARIOS = ("move-one-step", "tower-to-row", "ltoc1")


def summary(result: ReconfigureResult) -> dict[str, Any]:
    return {
        "success": result.success,
        "target_reachable": result.target_reachable,
        "replans": len(result.replans),
        "units_moved": result.units_moved,
        "units": result.units,
        "catoms": result.catoms,
        "time_steps": result.time_steps,
        "motions": result.motions,
        "messages": result.messages["total"],
        "module_to_module": result.messages["module_to_module"],
        "collisions": result.collisions,
        "connected": result.connected,
        "faults": result.faults,
        "wall_s": result.wall_s,
        "rounds_per_s": result.time_steps / result.wall_s,
    }


def main() -> None:
    data: dict[str, Any] = {}
    rows = []
    for name in SCENARIOS:
        runs = {t: run_reconfiguration(ReconfigureConfig(scenario=name, transport=t)) for t in ("memory", "zenoh")}
        memory, zenoh = (summary(runs[t]) for t in ("memory", "zenoh"))
        same = all(memory[k] == zenoh[k] for k in ("time_steps", "motions", "messages", "module_to_module"))
        data[name] = {"memory": memory, "zenoh": zenoh, "same_counts": same}
        rows += [
            (f"{name} ({memory['catoms']} Catoms): rounds, motions", f"{memory['time_steps']}, {memory['motions']}", ""),
            (f"{name}: memory wall (s), rounds/s", f"{memory['wall_s']:.2f}, {memory['rounds_per_s']:,.0f}", ""),
            (f"{name}: zenoh wall (s), rounds/s", f"{zenoh['wall_s']:.2f}, {zenoh['rounds_per_s']:,.0f}", ""),
            (f"{name}: same counts on both transports", str(same), "True"),
        ]
    speed, data["speed"] = speed_rows()
    report("reconfigure", rows + speed, data)


if __name__ == "__main__":
    main()
