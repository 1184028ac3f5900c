"""A route's plan inside a navigation: the local goal, the hops made, and a closed local goal retried."""

import pytest

from catomnav.planner.mm_route import HopGraph
from catomnav.sim.faults import FaultyCell
from catomnav.sim.hop_plan import HopPlan
from catomnav.sim.navigation_env import NavigationEnv


@pytest.fixture(scope="module")
def env() -> NavigationEnv:
    return NavigationEnv("scaffold-3x3x3", start="goals", max_steps=200)


@pytest.fixture(scope="module")
def router(env) -> HopGraph:
    assert env.scenario.scaffold is not None
    return HopGraph.build(env.scenario.scaffold, env.graph)


def test_without_a_router_the_plan_is_the_goal_and_never_changes(router):
    start, goal = router.entry((0, 0, 0)), router.entry((2, 2, 2))
    plan = HopPlan(None, start, goal)
    assert plan.local_goal == goal and plan.hops == 1
    assert not plan.advance(router.entry((1, 1, 1))) and not any(plan.attempted(start) for _ in range(500))


def test_a_hop_is_made_in_the_local_goal_s_mm_and_later_hops_can_be_skipped(router):
    start, goal = router.entry((0, 0, 0)), router.entry((2, 2, 2))
    plan = HopPlan(router, start, goal)
    first, second = plan.ahead[0], plan.ahead[1]
    assert plan.hops == len(router(start, goal)) and plan.local_goal == first
    assert not plan.advance(start)
    assert plan.advance(second) and plan.local_goal == plan.ahead[0] != second  # past both
    assert first not in plan.ahead


def test_past_its_budget_a_local_goal_is_replaced_by_the_other_cells_of_its_mm_then_given_up(router):
    start, goal = router.entry((0, 0, 0)), router.entry((2, 2, 2))
    plan = HopPlan(router, start, goal)
    first, second = plan.ahead[0], plan.ahead[1]
    others = router.alternative_goals(first, start, second)
    budget = router.hop_budget(start, first)
    assert not any(plan.attempted(start) for _ in range(budget))
    for k, other in enumerate(others):
        assert plan.attempted(start) and plan.local_goal == other and plan.retries == k + 1
        assert not any(plan.attempted(start) for _ in range(router.hop_budget(start, other)))
    assert plan.attempted(start) and plan.local_goal == second  # the hop given up: aim at the next one
    assert plan.retries == len(others)


def test_the_env_follows_the_plan_and_reports_hops_and_retries(env, router):
    start, goal = router.entry((0, 0, 0)), router.entry((2, 2, 2))
    local = router(start, goal)[0]
    direct, info = env.reset(options={"start": start, "goal": goal, "faults": [FaultyCell(local)]})
    assert "hops" not in info and "hop_retries" not in info  # direct: the info it always had
    obs, info = env.reset(options={"start": start, "goal": goal, "faults": [FaultyCell(local)], "router": router})
    assert info["hops"] == len(router(start, goal)) and info["hop_retries"] == 0
    assert list(obs["goal"]) != list(direct["goal"])  # aimed at the local goal, not the goal
    for _ in range(router.hop_budget(start, local) + 1):  # an agent that never leaves: always a masked attempt
        masked = int(env.action_masks().argmin())
        _, _, _, _, info = env.step(masked)
    assert info["hop_retries"] == 1 and info["motions"] == 0
