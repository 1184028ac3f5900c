"""Fault-tolerant reconfiguration (issue 32): a closed hop is detected, reported and re-planned; faults can appear mid-run.

Through the public run API, in memory: the bound on detecting a closed hop, the keeper's re-plan at
MM level and its honest end (``target_reachable: false`` with the closed links and a flow below the
demand), the fault draws ``--fault-where`` steers, and faults that appear at ``--fault-round``.
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from catomnav.modules.reconfiguration import ReconfigurationTuning
from catomnav.planner.maxflow import plan_two_stage
from catomnav.runners.reconfiguration import (
    FAULT_WHERE,
    Reconfiguration,
    ReconfigureConfig,
    draw_faults,
    fault_mms,
    run_reconfiguration,
)
from catomnav.sim.faults import ConnectorFault, DeadModule
from catomnav.sim.reconfiguration_scenarios import get_reconfiguration


@pytest.fixture(scope="module")
def closed_way():
    """tower-to-row with three broken connectors that close unit 0's hop (0,0,0) -> (1,0,0), the only way there."""
    return run_reconfiguration(ReconfigureConfig(scenario="tower-to-row", faults=3, kind="connector", seed=0))


def test_a_hop_closed_by_faults_ends_the_run_as_a_proven_unreachable_target_not_a_livelock(closed_way):
    data = closed_way.to_json()
    assert not data["success"] and not data["target_reachable"]
    assert data["stall"] is None and not data["deadlock"]  # an honest end: exit 1, not 3
    assert data["replans"] == 1 and data["messages"]["by_kind"]["LinkClosed"] == 1
    assert data["closed_links"] == [{"from": [0, 0, 0], "to": [1, 0, 0], "reason": "no_way"}]
    replan = data["replan_log"][0]
    assert replan["flow"] < replan["demand"] == 2 and replan["stranded_units"] == [0]
    assert data["time_steps"] < 100  # it used to go round in circles for 766 rounds


def test_a_closed_only_way_is_proven_out_of_reach_even_with_every_unit_back_on_its_source(closed_way):
    replan = closed_way.replans[0]
    assert replan["free_flow"] == 0 < replan["demand"] and replan["proven"]


def test_a_stranded_unit_ends_the_run_unproven_when_the_faults_alone_leave_a_way():
    # ltoc1, 2 dead modules: unit 0 stops at (2,0,0) -> (1,0,0); back on their sources the six units still get through
    data = run_reconfiguration(ReconfigureConfig(scenario="ltoc1", faults=2, kind="module", seed=0)).to_json()
    assert not data["target_reachable"] and data["stall"] is None
    replan = data["replan_log"][-1]
    assert replan["stranded_units"] == [0] and replan["flow"] < replan["demand"] == 6
    assert replan["free_flow"] == replan["demand"] and not replan["proven"]


def test_a_unit_under_way_on_an_open_way_counts_towards_the_flow_of_the_replan():
    # ltoc1, 2 faulty cells: unit 5 stops at (1,0,3) -> (1,0,4) while unit 3, its source gone, is on an open way
    data = run_reconfiguration(ReconfigureConfig(scenario="ltoc1", faults=2, kind="cell", seed=0)).to_json()
    replan = data["replan_log"][-1]
    assert replan["stranded_units"] == [5] and replan["demand"] == 2
    assert replan["flow"] == 1 and replan["free_flow"] == 2 and not replan["proven"]


def test_the_hop_is_closed_within_the_bound_after_a_catom_first_met_the_fault(closed_way):
    met = min(f["met"] for f in closed_way.fault_log if f["met"] is not None)
    closed_at = closed_way.replans[0]["round"]
    looks = ReconfigurationTuning().closed_looks
    assert met < closed_at <= met + looks + 5  # a look a round at least, and the reports travel within the round


def test_a_longer_bound_closes_the_hop_later():
    patient = replace(ReconfigurationTuning(), closed_looks=80)
    config = ReconfigureConfig(scenario="tower-to-row", faults=3, kind="connector", seed=0)
    quick = run_reconfiguration(config).replans[0]["round"]
    slow = run_reconfiguration(replace(config, tuning=patient)).replans[0]["round"]
    assert slow > quick + 30


def test_faults_off_the_units_way_change_nothing_and_need_no_replan():
    result = run_reconfiguration(ReconfigureConfig(scenario="tower-to-row", faults=2, seed=1))
    data = result.to_json()
    assert data["success"] and data["target_reachable"] and data["replans"] == 0 and data["closed_links"] == []
    assert "LinkClosed" not in data["messages"]["by_kind"] and "HopBlocked" not in data["messages"]["by_kind"]
    assert all(f["appeared"] == 0 and f["met"] is None for f in data["fault_log"])


def test_the_flow_avoids_a_closed_link_and_falls_short_of_the_demand_once_every_way_is_closed():
    # a ring with two ways from the source (4,0,1) round to the position (0,0,1): over the bottom row or the top one
    ring = [(1, 0, 0), (2, 0, 0), (3, 0, 0), (1, 0, 1), (3, 0, 1), (1, 0, 2), (2, 0, 2), (3, 0, 2)]
    initial, target = [*ring, (4, 0, 1)], [*ring, (0, 0, 1)]

    def links(plan):
        return {link for move in plan.moves for link in zip(move.path, move.path[1:], strict=False)}

    open_plan = plan_two_stage(initial, target)
    assert open_plan.complete and len(open_plan.moves) == 1
    ring_links = {link for link in links(open_plan) if (0, 0, 1) not in link and (4, 0, 1) not in link}
    around = plan_two_stage(initial, target, closed=ring_links)
    assert around.complete and not links(around) & ring_links
    assert plan_two_stage(initial, target, closed={((1, 0, 1), (0, 0, 1))}).unbuilt == ((0, 0, 1),)


def test_a_spent_mm_gives_no_unit_and_lets_none_through():
    initial = [(0, 0, 0), (1, 0, 0), (2, 0, 0)]
    target = [(0, 0, 0), (0, 0, 1), (1, 0, 0)]
    assert plan_two_stage(initial, target).complete
    assert plan_two_stage(initial, target, spent={(2, 0, 0)}).unbuilt == ((0, 0, 1),)  # the only source is spent
    assert plan_two_stage(initial, target, spent={(1, 0, 0)}).unbuilt == ((0, 0, 1),)  # the only way is spent


def test_crossed_is_the_default_draw_and_gives_the_draws_of_before():
    faults = Reconfiguration(ReconfigureConfig(scenario="tower-to-row", faults=3, kind="connector"))
    faults.prepare()
    assert faults.faults == [ConnectorFault(9, 7), ConnectorFault(6, 2), ConnectorFault(4, 0)]  # as before --fault-where


@pytest.mark.parametrize("where", FAULT_WHERE)
def test_fault_where_draws_on_the_mms_it_names_and_only_on_mms_that_stay(where):
    scenario = get_reconfiguration("ltoc1")
    plan = plan_two_stage(scenario.initial, scenario.target)
    scaffold = scenario.initial_scaffold()
    mms = set(fault_mms(plan, where))
    assert mms and mms <= set(plan.initial) & set(plan.target)
    world = scaffold.world()
    for seed in range(3):
        for fault in draw_faults(scaffold, plan, 3, "module", seed, where):
            cell = world.cell_of(fault.module)  # type: ignore[union-attr]
            assert isinstance(fault, DeadModule) and any(cell in scaffold.meta_modules[m].frame_cells for m in mms)
    assert set(fault_mms(plan, "crossed")) <= set(fault_mms(plan, "anywhere"))
    assert set(fault_mms(plan, "ends")) <= set(fault_mms(plan, "anywhere"))


def test_faults_that_appear_during_the_run_are_logged_when_they_appear_and_when_met():
    config = ReconfigureConfig(scenario="tower-to-row", faults=3, kind="connector", seed=0, fault_round=5)
    result = run_reconfiguration(config)
    assert [f["appeared"] for f in result.fault_log] == [5, 5, 5]
    met = [f["met"] for f in result.fault_log if f["met"] is not None]
    assert met and min(met) >= 5
    assert result.success or not result.target_reachable  # never a stall


def test_faults_appearing_after_the_run_is_over_never_appear():
    free = run_reconfiguration(ReconfigureConfig(scenario="tower-to-row"))
    late = run_reconfiguration(ReconfigureConfig(scenario="tower-to-row", faults=3, seed=0, fault_round=10_000))
    assert late.success and (late.time_steps, late.motions) == (free.time_steps, free.motions)
    assert all(f["appeared"] is None and f["met"] is None for f in late.fault_log)


def test_a_fault_round_must_lie_within_the_run():
    with pytest.raises(ValueError, match="fault round"):
        ReconfigureConfig(scenario="tower-to-row", faults=1, fault_round=0)
    with pytest.raises(ValueError, match="fault placement"):
        ReconfigureConfig(scenario="tower-to-row", faults=1, fault_where="nowhere")
    with pytest.raises(ValueError, match="closed_looks"):
        ReconfigurationTuning(closed_looks=0)


def test_a_link_closed_not_from_the_unit_s_leader_or_for_no_hop_of_its_path_is_dropped_and_the_run_goes_on():
    from catomnav.messaging import ClosedReason, LinkClosed

    run = Reconfiguration(ReconfigureConfig(scenario="move-one-step", method="astar"))
    forged = []

    def forge(rounds: int, moved: int, units: int) -> None:
        if forged:
            return
        keeper = next(c for c in run.catoms if c.keeper is not None)
        leader = next(c for c in run.catoms if c.leader is not None)
        other = next(c for c in run.catoms if c.leader is None and c is not keeper)
        path = run.plan.moves[0].path
        a, b = (run.scaffold.tiling.seed(m) for m in path[:2])
        for sender, link in ((other, (a, b)), (leader, (b, a))):  # not unit 0's leader; not a hop of its path
            msg = LinkClosed(0, *link, ClosedReason.NO_WAY, **sender.endpoint.envelope(keeper.node_id))
            sender.endpoint.send(msg)
            forged.append(msg)

    result = run.run(progress=forge)
    data = result.to_json()
    assert len(forged) == 2 and data["messages"]["dropped"] == {"contradicts": 2}
    assert result.success and data["target_reachable"] and data["replans"] == 0


def test_a_closed_hop_gives_the_same_end_and_counts_over_zenoh_as_in_memory():
    # a unit Catom (not its leader) finds the hop closed: HopBlocked and LinkClosed both cross the transport
    ends = {}
    for transport in ("memory", "zenoh"):
        config = ReconfigureConfig(scenario="tower-to-row", method="rl", faults=3, kind="module", seed=0, transport=transport)
        data = run_reconfiguration(config).to_json()
        messages = data["messages"]
        ends[transport] = (data["time_steps"], data["motions"], messages["total"], messages["bytes"], data["replan_log"])
        assert messages["by_kind"]["HopBlocked"] == 1 and messages["by_kind"]["LinkClosed"] == 1
        assert not data["target_reachable"] and data["stall"] is None
    assert ends["memory"] == ends["zenoh"]
