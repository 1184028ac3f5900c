"""``RouteProgress``: the evaluation's ``HopPlan`` over a plan handed over, and the hop it finds closed."""

from __future__ import annotations

from dataclasses import replace

import pytest

from catomnav.modules.route_repair import hop_graph_of
from catomnav.planner.mm_route import HopGraph, RetryConfig
from catomnav.planner.route_plan import RouteProgress, RouteSettings, plan_route
from catomnav.sim.hop_plan import HopPlan


@pytest.fixture(scope="module")
def hops() -> HopGraph:
    return hop_graph_of("scaffold-3x3x3")


def test_a_hop_is_made_in_any_cell_of_a_later_box_as_the_evaluation_makes_it(hops: HopGraph) -> None:
    start, goal = hops.entry((0, 0, 0)), hops.entry((2, 2, 2))
    plan = plan_route(hops, start, goal)
    progress, evaluation = RouteProgress(plan, hops, start), HopPlan(hops, start, goal)
    assert plan.local_goals == evaluation.ahead and progress.local_goal == evaluation.local_goal
    assert progress.link == (plan.origin, plan.hops[0].mm)
    second = plan.hops[1].cell
    assert progress.moved(second) and evaluation.advance(second)  # past both first hops at once
    assert progress.local_goal == evaluation.local_goal == plan.hops[2].cell and progress.here == plan.hops[1].mm
    assert not progress.moved(goal) or progress.local_goal == goal


def test_past_its_budget_a_local_goal_gives_way_to_the_other_cells_of_its_box_then_the_hop_is_closed(
    hops: HopGraph,
) -> None:
    start, goal = hops.entry((0, 0, 0)), hops.entry((2, 2, 2))
    plan = plan_route(hops, start, goal)
    retry = RetryConfig(budget_factor=1.0, budget_extra=0, alternatives=2)
    progress = RouteProgress(plan, hops, start, RouteSettings(retry))
    evaluation = HopPlan(replace(hops, retry=retry), start, goal)
    link, seen = progress.link, []
    while progress.closed is None:
        changed = progress.refused(start)
        assert changed == evaluation.attempted(start) and progress.local_goal == evaluation.local_goal
        if changed:
            seen.append(progress.local_goal)
    assert progress.closed == link and progress.retries == evaluation.retries == 2
    assert seen[-1] == plan.hops[1].cell, "the hop given up, the next local goal"
    progress.carry_on()
    assert progress.closed is None and progress.local_goal == plan.hops[1].cell
    there = plan.hops[1].cell
    repair = plan_route(hops, there, goal)  # a new plan from where the Catom is: followed from its first hop
    progress.follow(repair, there)
    assert progress.local_goal == repair.hops[0].cell and progress.here == repair.origin and progress.retries == 2


def test_within_one_box_there_is_no_hop_to_close(hops: HopGraph) -> None:
    start = hops.entry((1, 1, 1))
    goal = next(c for c in hops.graph.nodes if hops.scaffold.mm_of_cell(c) == (1, 1, 1) and c != start)
    progress = RouteProgress(plan_route(hops, start, goal), hops, start, RouteSettings(RetryConfig(1.0, 0, 0)))
    assert not any(progress.refused(start) for _ in range(500)) and progress.closed is None
