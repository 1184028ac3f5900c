"""The MM hop graph of a lone Catom and the shortest routes the planner hands it."""

import pytest

from catomnav.planner.mm_graph import mm_neighbours
from catomnav.planner.mm_route import HopGraph, NoRouteError
from catomnav.sim.navigation_env import NavigationEnv


def hop_graph(name: str) -> HopGraph:
    env = NavigationEnv(name)
    assert env.scenario.scaffold is not None
    return HopGraph.build(env.scenario.scaffold, env.graph)


@pytest.fixture(scope="module")
def block3() -> HopGraph:
    return hop_graph("scaffold-3x3x3")


def test_hops_join_only_neighbouring_mms_and_skip_passages_a_lone_catom_cannot_cross(block3):
    assert all(b in mm_neighbours(a) for a, hops in block3.hops.items() for b in hops)
    assert block3.hops[(0, 0, 0)] == {(0, 0, 1): 4}  # up, 4 motions
    assert (1, 0, 0) in block3.hops and (1, 0, 0) not in block3.hops[(0, 0, 0)]  # a neighbour, but no lone passage
    assert block3.hops[(0, 0, 1)][(0, 0, 0)] == 4


def test_a_hop_length_is_a_real_walk_of_the_lone_catom(block3):
    for a, hops in block3.hops.items():
        for b, length in hops.items():
            assert length >= block3.graph.distance(block3.entry(a), block3.entry(b))


def _cheapest(graph: HopGraph, start, goal) -> int:
    """Bellman-Ford over the hops: the reference the route must match."""
    cost = {mm: float("inf") for mm in graph.hops}
    cost[start] = 0
    for _ in graph.hops:
        for a, hops in graph.hops.items():
            for b, length in hops.items():
                cost[b] = min(cost[b], cost[a] + length)
    return int(cost[goal])


def test_a_route_is_made_of_hops_and_is_the_cheapest_in_motions(block3):
    for goal in [(2, 2, 2), (2, 0, 0), (0, 2, 0), (1, 1, 0)]:
        route = block3.route((0, 0, 0), goal)
        assert route[0] == (0, 0, 0) and route[-1] == goal
        assert all(b in block3.hops[a] for a, b in zip(route, route[1:], strict=False))
        assert sum(block3.hops[a][b] for a, b in zip(route, route[1:], strict=False)) == _cheapest(block3, (0, 0, 0), goal)
        assert block3.route((0, 0, 0), goal) == route  # ties always broken the same way


def _pairs(graph: HopGraph, goals):
    return [(a, b) for a in goals for b in goals if a != b and graph.graph.distance(a, b) is not None]


def test_the_planned_path_is_a_walk_of_the_lone_catom_within_one_motion_of_the_true_optimum(block3):
    goals = NavigationEnv("scaffold-3x3x3").goals
    exact = 0
    for start, goal in _pairs(block3, goals):
        path = block3.planned_path(start, goal)
        assert path[0] == start and path[-1] == goal
        assert all(b in block3.graph.successors(a, []) for a, b in zip(path, path[1:], strict=False))
        extra = len(path) - 1 - block3.graph.distance(start, goal)
        assert 0 <= extra <= 1
        exact += extra == 0
    assert exact == 636  # of 650 pairs; the other 14 leave the corridor of their MM route for one motion less


def test_on_paper_3mm_every_planned_path_has_the_a_star_length():
    graph = hop_graph("paper-3mm")
    pairs = _pairs(graph, NavigationEnv("paper-3mm").goals)
    assert len(pairs) == 110
    assert all(len(graph.planned_path(a, b)) - 1 == graph.graph.distance(a, b) for a, b in pairs)


def test_the_plan_has_one_local_goal_per_mm_the_path_enters_its_last_cell_there_then_the_goal(block3):
    start, goal = block3.entry((0, 0, 0)), block3.entry((2, 2, 2))
    path = block3.planned_path(start, goal)
    plan = block3(start, goal)
    box = block3.scaffold.mm_of_cell
    assert plan[-1] == goal and all(cell in path for cell in plan)
    boxes = [box(cell) for cell in plan[:-1]]
    assert len(set(boxes)) == len(boxes) and box(start) not in boxes and box(goal) not in boxes
    for cell in plan[:-1]:  # the path's last cell in that box
        after = path[path.index(cell) + 1 :]
        assert box(cell) not in map(box, after)
    assert block3.arrived(plan[0], plan[0]) and not block3.arrived(start, plan[0])
    assert block3.local_goals(start, goal) == plan  # the same plan every time


def test_a_closed_local_goal_has_other_cells_of_its_mm_best_first_towards_the_hop_after(block3):
    start, goal = block3.entry((0, 0, 0)), block3.entry((2, 2, 2))
    plan = block3(start, goal)
    others = block3.alternative_goals(plan[0], start, plan[1])
    box = block3.scaffold.mm_of_cell
    assert 0 < len(others) <= block3.retry.alternatives and plan[0] not in others
    assert all(box(c) == box(plan[0]) for c in others)
    cost = [block3.graph.distance(start, c) + block3.graph.distance(c, plan[1]) for c in others]
    assert cost == sorted(cost)
    assert block3.hop_budget(start, plan[0]) == 2 * block3.graph.distance(start, plan[0]) + 8


def test_an_mm_no_lone_catom_reaches_has_no_route():
    graph = hop_graph("scaffold-2x2x2")
    assert (1, 0, 0) not in graph.hops
    with pytest.raises(NoRouteError):
        graph.route((0, 0, 0), (1, 0, 0))
