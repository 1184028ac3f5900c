"""The mover's motion graph and the distance oracle, on the paper scenario."""

import numpy as np

from catomnav.planner.astar import plan
from catomnav.sim.motion_graph import UNREACHABLE, MotionGraph
from catomnav.sim.scenarios import get_scenario
from catomnav.sim.world import Module


def test_paper_scenario_graph_has_the_published_size():
    scenario = get_scenario("paper-3mm")
    graph = MotionGraph(scenario.world(), scenario.mover)
    succ = graph.mask().successors
    assert graph.n_nodes == 152
    assert graph.n_edges == 913
    assert sum(1 for a in range(graph.n_nodes) for b in succ[a] if a not in succ[b]) == 13
    assert sum(1 for a in range(graph.n_nodes) if not succ[a]) == 2


def test_every_graph_edge_is_a_motion_of_the_mover_in_that_cell():
    scenario = get_scenario("paper-3mm")
    graph = MotionGraph(scenario.world(), scenario.mover)
    for cell in graph.nodes:
        probe = scenario.world()
        probe.remove(scenario.mover)
        probe.add(Module(scenario.mover, cell))
        assert set(probe.targets(scenario.mover)) == set(graph.successors(cell))


def test_distances_are_bfs_distances_and_paths_follow_them():
    scenario = get_scenario("paper-3mm")
    graph = MotionGraph(scenario.world(), scenario.mover)
    for goal in scenario.goals:
        dist = graph.distances_to(goal)
        assert dist[graph.index[goal]] == 0
        path = graph.shortest_path(goal)
        assert path[0] == scenario.start and path[-1] == goal
        assert len(path) - 1 == dist[0]
        for a, b in zip(path, path[1:], strict=False):
            assert b in graph.successors(a)


def test_astar_finds_paths_as_short_as_the_oracle():
    scenario = get_scenario("paper-3mm")
    world = scenario.world()
    graph = MotionGraph(world, scenario.mover)
    lengths = []
    for goal in scenario.goals:
        found = plan(world, scenario.mover, goal)
        assert found.length == graph.distance(scenario.start, goal)
        assert [m.target for m in found.motions] == found.path[1:]
        lengths.append(found.length)
    assert np.mean(lengths) == np.mean([graph.distance(scenario.start, g) for g in scenario.goals])


def test_unreachable_goal_has_no_path():
    scenario = get_scenario("paper-3mm")
    world = scenario.world()
    graph = MotionGraph(world, scenario.mover)
    far = (0, 0, 0)
    assert graph.distance(scenario.start, far) is None
    assert (graph.distances_to(far) == UNREACHABLE).all()
    assert plan(world, scenario.mover, far).path is None


def test_loose_graph_rule_keeps_the_mover_in_its_start_cell():
    scenario = get_scenario("paper-3mm")
    world = scenario.world()
    loose = MotionGraph(world, scenario.mover, "loose-graph")
    exact = MotionGraph(world, scenario.mover)
    assert set(loose.successors(scenario.start)) == set(world.targets(scenario.mover, "gillesaa"))
    assert scenario.start not in set().union(*(set(loose.successors(c)) for c in loose.nodes[1:]))
    assert loose.n_nodes != exact.n_nodes or loose.n_edges != exact.n_edges
