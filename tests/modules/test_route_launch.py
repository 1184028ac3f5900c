"""``launch --route mm``: the mover follows the planner's meta-module route, handed over before the run, hop by hop."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from catomnav.messaging import DropReason, HopClosed, MemoryTransport, RouteUpdate
from catomnav.modules.gather_navigator import PilotSettings
from catomnav.modules.route_repair import RoutePlanner, RouteSetup, hop_graph_of, plan_entries, plan_of_entries
from catomnav.planner.mm_route import RetryConfig
from catomnav.planner.route_plan import RoutePlan, RouteSettings, plan_route
from catomnav.policies.evaluation import PolicyAgent, episode_options, run_episode
from catomnav.policies.numpy_policy import NumpyPolicy, load_policy
from catomnav.runners.episode import Episode
from catomnav.runners.launch import Launcher
from catomnav.runners.launch_config import LaunchConfig
from catomnav.runners.launch_result import LaunchResult
from catomnav.sim.faults import FaultyCell
from catomnav.sim.navigation_env import NavigationEnv

SCAFFOLD = "scaffold-4x4x4"


@pytest.fixture(scope="module")
def policy() -> NumpyPolicy:
    return load_policy("default", "mm")  # what `--policy default` loads with `--route mm`


@pytest.fixture(scope="module")
def env(policy: NumpyPolicy) -> NavigationEnv:
    return NavigationEnv(SCAFFOLD, start="goals", max_steps=200, layout=policy.layout.name)


def launch(config: LaunchConfig, policy: NumpyPolicy, episode: Episode | None = None) -> LaunchResult:
    return Launcher(config, episode=episode, policy=policy).run()


def counts(result: LaunchResult) -> tuple:
    m = result.messages
    return result.path, m["total"], m["module_to_module"], m["bytes"], m["by_kind"], m["dropped"], m["retries"]


def test_launch_route_mm_reaches_the_goal_on_scaffold_4x4x4_with_the_same_counts_in_memory_and_over_zenoh(
    policy: NumpyPolicy,
) -> None:
    config = LaunchConfig(scenario=SCAFFOLD, transport="memory", route="mm", max_steps=200, seed=3)
    memory = launch(config, policy)
    zenoh = launch(replace(config, transport="zenoh", processes=4), policy)
    assert memory.success and memory.reason == "goal" and memory.route == "mm" and memory.hops is not None and memory.hops > 2
    assert counts(zenoh) == counts(memory)
    assert zenoh.to_json()["route"] == "mm" and zenoh.processes == 4


def test_the_firmware_makes_the_hops_of_the_evaluation(policy: NumpyPolicy, env: NavigationEnv) -> None:
    """Same start, goal and route: the distributed mover takes exactly the path ``evaluate --route mm`` takes."""
    router = hop_graph_of(SCAFFOLD)
    rng = np.random.default_rng(5)
    for k in range(6):
        goal = env.goals[int(rng.integers(len(env.goals)))]
        options = episode_options(env, goal, rng)
        expected = run_episode(PolicyAgent(policy), env, options, seed=k, router=router)
        episode = Episode(env.scenario, goal, (), (), tuple(options["start"]))
        result = launch(LaunchConfig(scenario=SCAFFOLD, transport="memory", route="mm", max_steps=200), policy, episode)
        assert result.path == [tuple(c) for c in expected["path"]] and result.success == expected["success"]


def test_with_a_fault_on_a_local_goal_the_firmware_makes_the_retries_of_the_evaluation(
    policy: NumpyPolicy, env: NavigationEnv
) -> None:
    """A faulty cell on a local goal and a budget of the planned motions alone: the evaluation retries through other
    cells of the box (``hop_retries``), and the distributed mover, following the same ``HopPlan`` over its plan (no
    repair asked, as the evaluation asks none), takes exactly the same path."""
    retry = RetryConfig(budget_factor=1.0, budget_extra=0, alternatives=3)
    router = replace(hop_graph_of(SCAFFOLD), retry=retry)
    config = LaunchConfig(
        scenario=SCAFFOLD, transport="memory", route="mm", max_steps=200, route_settings=RouteSettings(retry, repairs=0)
    )
    rng = np.random.default_rng(11)
    retries = []
    for k in range(24):
        if sum(r > 0 for r in retries) >= 2:
            break
        goal = env.goals[int(rng.integers(len(env.goals)))]
        options = episode_options(env, goal, rng)
        plan = plan_route(router, options["start"], goal)
        if len(plan.hops) < 3:
            continue
        fault = FaultyCell(plan.hops[1].cell)
        expected = run_episode(PolicyAgent(policy), env, {**options, "faults": [fault]}, seed=k, router=router)
        result = launch(config, policy, Episode(env.scenario, goal, (fault,), (), tuple(options["start"])))
        assert result.path == [tuple(c) for c in expected["path"]] and result.success == expected["success"]
        retries.append(expected["hop_retries"])
    assert sum(r > 0 for r in retries) >= 2, f"too few of these episodes retried a local goal: {retries}"


def test_direct_stays_the_default_and_plans_no_route() -> None:
    config = LaunchConfig(scenario=SCAFFOLD, transport="memory", max_steps=200, seed=3)
    direct = launch(config, load_policy("default"))  # what `--policy default` loads with `--route direct`
    assert direct.route == "direct" and direct.hops is None
    assert not {"HopClosed", "RouteUpdate"} & direct.messages["by_kind"].keys()


def test_a_closed_hop_is_retried_through_other_cells_then_repaired_by_the_route_planner(
    policy: NumpyPolicy, env: NavigationEnv
) -> None:
    """Every cell of the first hop's box faulty, and a budget of the planned motions alone: the local goal and
    one other cell are tried, the hop is reported closed, and the planner's new route avoids it; the same
    counts over Zenoh."""
    hops = hop_graph_of(SCAFFOLD)
    start, goal = env.goals[1], env.goals[-1]  # the first hop's box lies beside the structure
    plan = plan_route(hops, start, goal)
    assert len(plan.hops) > 2 and plan.hops[0].mm not in hops.hops
    box = [c for c in hops.graph.nodes if hops.scaffold.mm_of_cell(c) == plan.hops[0].mm]
    episode = Episode(env.scenario, goal, tuple(FaultyCell(c) for c in box), (), start)
    settings = RouteSettings(RetryConfig(budget_factor=1.0, budget_extra=0, alternatives=1), repairs=2)
    config = LaunchConfig(scenario=SCAFFOLD, transport="memory", route="mm", max_steps=200, route_settings=settings)
    memory = launch(config, policy, episode)
    by_kind = memory.messages["by_kind"]
    assert by_kind["HopClosed"] == by_kind["RouteUpdate"] >= 1
    assert memory.messages["module_to_module"] >= by_kind["HopClosed"] + by_kind["RouteUpdate"]
    zenoh = launch(replace(config, transport="zenoh", processes=3), policy, episode)
    assert counts(zenoh) == counts(memory)


def test_the_route_planner_avoids_every_hop_reported_closed_and_answers_a_repeat_alike() -> None:
    hops = hop_graph_of(SCAFFOLD)
    mms = sorted(hops.hops)
    start, goal = hops.entry(mms[0]), hops.entry(mms[-1])
    plan = plan_route(hops, start, goal)
    setup = RouteSetup(mover=641, planner=1, plan=plan)
    transport = MemoryTransport("route-test")
    inbox: list = []
    transport.endpoint(641, inbox.append)
    planner = RoutePlanner(transport.endpoint(1, lambda msg: None), hops, setup)
    drops: list[DropReason] = []
    closed = plan.links[0]
    ask = HopClosed(7, *closed, run="route-test", sender=641, receiver=1)
    planner.on_hop_closed(ask, drops.append)
    planner.on_hop_closed(ask, drops.append)
    planner.on_hop_closed(HopClosed(8, *closed, run="route-test", sender=5, receiver=1), drops.append)
    transport.run_until_idle()
    assert drops == [DropReason.DUPLICATE, DropReason.CONTRADICTS]
    assert len(inbox) == 2 and inbox[0] == inbox[1] and isinstance(inbox[0], RouteUpdate)
    repaired = plan_of_entries(inbox[0].origin, inbox[0].entries, plan.first_seed)
    assert repaired.goal == goal and repaired.origin == closed[0] and closed not in repaired.links


def test_the_route_planner_repairs_from_a_box_beside_the_structure_and_plans_round_the_closed_box() -> None:
    """The corridor path of this pair cuts through the free space beside the structure: a hop closed there is
    repaired from the cell the plan aimed at in that box, and the new plan enters neither the closed box nor
    any cell of it."""
    hops = hop_graph_of(SCAFFOLD)
    mms = sorted(hops.hops)
    plan = plan_route(hops, hops.entry(mms[0]), hops.entry(mms[-1]))
    beside = [k for k, hop in enumerate(plan.hops[:-1]) if hop.mm not in hops.scaffold.meta_modules]
    assert beside, "the pair's planned path no longer leaves the structure: pick another"
    k = beside[0]
    here, into = plan.hops[k].mm, plan.hops[k + 1].mm
    transport = MemoryTransport("route-beside")
    inbox: list = []
    transport.endpoint(641, inbox.append)
    planner = RoutePlanner(transport.endpoint(1, lambda msg: None), hops, RouteSetup(mover=641, planner=1, plan=plan))
    drops: list[DropReason] = []
    planner.on_hop_closed(HopClosed(3, here, into, run="route-beside", sender=641, receiver=1), drops.append)
    transport.run_until_idle()
    assert drops == [] and len(inbox) == 1 and inbox[0].entries
    repaired = plan_of_entries(inbox[0].origin, inbox[0].entries, plan.first_seed)
    assert repaired.origin == here and repaired.goal == plan.goal
    path = hops.planned_path(plan.hops[k].cell, plan.goal, planner.closed)
    assert into not in {hop.mm for hop in repaired.hops} and into not in {hops.scaffold.mm_of_cell(c) for c in path}


def test_a_hop_section_beside_the_structure_holds_the_mms_all_round_its_boxes() -> None:
    """A gather per section must reach the Catoms the mover pivots on beside the structure: diagonal MMs too."""
    hops = hop_graph_of(SCAFFOLD)
    inside = hops.section((1, 1, 1), (1, 1, 2))
    assert len(inside) == 12 and (2, 2, 2) not in inside  # two MMs and their 6-neighbours, no diagonal one
    beside = hops.section((1, -1, 0), (2, -1, 0))  # both boxes beside the structure (y = -1)
    assert {(1, 0, 1), (2, 0, 1), (1, 0, 0), (2, 0, 0)} <= set(beside) and len(beside) <= 36


def test_a_route_plan_survives_json_and_the_wire() -> None:
    hops = hop_graph_of(SCAFFOLD)
    mms = sorted(hops.hops)
    plan = plan_route(hops, hops.entry(mms[0]), hops.entry(mms[-1]))
    assert RoutePlan.from_json(plan.to_json()) == plan
    assert plan_of_entries(plan.origin, plan_entries(plan), plan.first_seed) == plan
    setup = RouteSetup(641, 1, plan, RouteSettings(RetryConfig(budget_factor=2.5, budget_extra=5, alternatives=1), repairs=4))
    assert RouteSetup.from_json(setup.to_json()) == setup
    assert plan.local_goals == hops.local_goals(hops.entry(mms[0]), hops.entry(mms[-1])) and plan.hops[-1].cell == plan.goal


@pytest.mark.parametrize("repairs", [-1, 1001])
def test_route_repairs_out_of_range_are_refused(repairs: int) -> None:
    with pytest.raises(ValueError, match="route repairs"):
        RouteSettings(repairs=repairs)


def test_a_gather_per_section_counts_the_same_in_memory_and_over_zenoh(policy: NumpyPolicy) -> None:
    """The gather baseline hop by hop: only region gathers, aggregated, so the count does not depend on arrival order."""
    pilot = PilotSettings("gather-astar", gather_region="section")
    config = LaunchConfig(scenario="scaffold-3x3x3", transport="memory", route="mm", max_steps=100, seed=2, pilot=pilot)
    memory = launch(config, policy)
    zenoh = launch(replace(config, transport="zenoh", processes=2), policy)
    by_kind = memory.messages["by_kind"]
    assert memory.success and by_kind["RegionGatherRequest"] > 0 and "GatherRequest" not in by_kind
    assert zenoh.path == memory.path and zenoh.messages["by_kind"] == by_kind
    assert zenoh.messages["module_to_module"] == memory.messages["module_to_module"]
