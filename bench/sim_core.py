"""Simulator core: mover queries per second and motion-graph build time on a >= 1,000-Catom scaffold."""

from __future__ import annotations

from common import best_rate, best_time, report

from catomnav.sim.motion_graph import MotionGraph
from catomnav.sim.motion_rules import motion_rules
from catomnav.sim.scenarios import get_scenario


def main() -> None:
    scenario = get_scenario("scaffold-5x5x5")
    world = scenario.world()
    ids = world.ids
    cells = [world.cell_of(i) for i in ids]
    rules = motion_rules()

    def motion_queries() -> int:
        for i in ids:
            world.motions(i)
        return len(ids)

    def neighbourhood_lookups() -> int:
        for c in cells:
            rules.feasible_links(c[2] & 1, world.states.neighbourhood(rules, c))
        return len(cells)

    def cold_graph() -> MotionGraph:
        rules.clear_cache()
        return MotionGraph(world, scenario.mover)

    queries = best_rate(motion_queries)
    lookups = best_rate(neighbourhood_lookups)
    warm = best_time(lambda: MotionGraph(world, scenario.mover))
    cold = best_time(cold_graph, repeats=3)
    graph = MotionGraph(world, scenario.mover)
    report(
        "sim_core",
        [
            ("scaffold", f"{len(world)} Catoms", ">= 1,000"),
            ("mover queries/s (World.motions)", f"{queries['best_per_s']:,.0f}", ">= 100,000 on one core"),
            ("rule look-ups/s (neighbourhood -> links)", f"{lookups['best_per_s']:,.0f}", ""),
            ("motion graph build, warm cache (s)", f"{warm['best_s']:.3f}", "< 1 s"),
            ("motion graph build, cold cache (s)", f"{cold['best_s']:.3f}", "< 1 s"),
            ("graph nodes / motion edges", f"{graph.n_nodes} / {len(graph.motions)}", ""),
        ],
        {
            "scenario": scenario.name,
            "catoms": len(world),
            "mover_queries": queries,
            "rule_lookups": lookups,
            "graph_build_warm": warm,
            "graph_build_cold": cold,
            "graph_nodes": graph.n_nodes,
            "graph_motion_edges": len(graph.motions),
        },
    )


if __name__ == "__main__":
    main()
