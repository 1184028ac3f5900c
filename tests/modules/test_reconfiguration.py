"""The reconfiguration firmware: the keeper's light, the units' legs, whole runs in rounds, and stalls reported."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import pytest

from catomnav.messaging import Level, LightRelease, LightRequest
from catomnav.modules.reconfiguration import (
    Knowledge,
    Leg,
    LegWalker,
    LightKeeper,
    Order,
    Placement,
    ReconfigurationSetup,
    ReconfigurationTuning,
    Segment,
    Step,
    UnitLeader,
    borrowed,
    box_cells,
    placements,
)
from catomnav.modules.reconfiguration.tuning import DEFAULT_TUNING
from catomnav.planner import placement_search, reachability
from catomnav.planner.maxflow import plan_two_stage
from catomnav.planner.mm_graph import mm_neighbours
from catomnav.planner.reachability import ReachMemo
from catomnav.planner.stream_task import StreamPlan, StreamTask
from catomnav.planner.traffic_light import deadlock_in
from catomnav.runners.reconfiguration import LIVELOCK_ROUNDS, ReconfigureConfig, run_reconfiguration
from catomnav.sim.lattice import neighbours, world_position
from catomnav.sim.motion_rules import EMPTY, OCCUPIED, motion_rules
from catomnav.sim.reconfiguration_scenarios import get_reconfiguration
from catomnav.sim.world import Module, World
from catomnav.sim.world_authority import stays_connected

TUNING = ReconfigurationTuning()


def _setup(name: str, spread: bool = True) -> ReconfigurationSetup:
    return _start(name, spread)[0]


def _start(name: str, spread: bool = True) -> tuple[ReconfigurationSetup, World]:
    """A built-in scenario's set-up (``spread``: with the spread global flow) and its initial world."""
    scenario = get_reconfiguration(name)
    scaffold = scenario.initial_scaffold()
    plan = plan_two_stage(scenario.initial, scenario.target, spread=spread)
    return ReconfigurationSetup.of(plan, scaffold), scaffold.world()


def test_steps_round_trip_through_their_code():
    steps = [
        Step(Segment(0, 1), 0),
        Step(Segment(3, 4, from_pore=True), 9),
        Step(Segment(12, 13, True, Placement(to_pore=True)), 12, hold=True),
        Step(Segment(5, 6, placement=Placement(every_room=True)), 3, clear=True),
        Step(Segment(7, 8, placement=Placement(room=15)), 15),
    ]
    assert [Step.of_code(step.code) for step in steps] == steps
    assert len({step.code for step in steps}) == len(steps)


def test_a_segment_tries_streaming_then_every_room_then_parking_then_each_room():
    stream, every = Placement(), Placement(every_room=True)
    parked = Placement(to_pore=True)
    assert placements(2, parkable=True) == (
        stream,
        every,
        parked,
        Placement(to_pore=True, room=1),
        Placement(to_pore=True, room=2),
        Placement(room=1),
        Placement(room=2),
    )
    assert placements(0, parkable=False) == (stream,)
    rooms = ((1, 0, 0), (2, 0, 0))
    assert [borrowed(p, rooms) for p in (stream, every, Placement(room=2))] == [(), rooms, ((2, 0, 0),)]


def test_box_cells_are_the_cells_the_tiling_maps_to_the_meta_module():
    setup = _setup("ltoc1")
    for coord in [(0, 0, 0), (1, 0, 3), (4, 0, 1)]:
        cells = box_cells(setup.tiling, coord)
        assert len(cells) == 48 and {setup.tiling.coord_of(c) for c in cells} == {coord}


def test_setup_gives_each_unit_its_source_frame_and_a_keeper_that_stays():
    setup = _setup("tower-to-row")
    scaffold = get_reconfiguration("tower-to-row").initial_scaffold()
    for unit in setup.units:
        assert sorted(unit.cells) == sorted(scaffold.meta_modules[unit.move.source].frame_cells)
        assert setup.unit_of[unit.leader] == unit.move.index
    assert setup.keeper not in setup.unit_of
    first, last = setup.task(0, Segment(0, 1)), setup.task(0, Segment(setup.n_hops(0) - 1, setup.n_hops(0)))
    assert first.sources == setup.units[0].cells and first.exit is not None
    target = setup.tiling.meta_module(setup.units[0].move.target)
    assert last.finals == target.frame_cells and last.entry is not None


def _sync(knows: Knowledge, world: World) -> Knowledge:
    """Tell ``knows`` what changed in ``world`` (where the unit Catoms are, which cells hold another Catom)."""
    units = knows.catoms
    for catom in sorted(units):
        if catom in world.ids:
            knows.moved(catom, world.cell_of(catom))
        elif (cell := knows.cell_of(catom)) is not None:
            knows.felt_empty(cell)
    for cell in world.grid.cells():
        module = world.module_at(cell)
        if module is None:
            knows.felt_empty(cell)
        elif module not in units:
            knows.felt_staying(cell)
        elif knows.states.get(cell) != world.states.get(cell):
            knows.states.set(cell, world.states.get(cell))
    for cell in world.grid.cells():  # cells set occupied in the test with no module in them
        if world.states.get(cell) == OCCUPIED and world.module_at(cell) is None:
            knows.felt_staying(cell)
    return knows


def _knowing(setup: ReconfigurationSetup, world: World) -> Knowledge:
    """What a Catom of ``setup`` would know of ``world`` had it been told everything."""
    return _sync(Knowledge(setup), world)


def _walker(setup: ReconfigurationSetup, world: World, node: int) -> LegWalker:
    """How Catom ``node`` of ``setup`` walks its legs, knowing ``world`` as it is now."""
    return LegWalker(setup, node, setup.unit_of[node], _knowing(setup, world), motion_rules(setup.rule), ReachMemo())


def test_a_catom_that_gives_way_steps_back_the_way_it_came():
    setup, world = _start("move-one-step")
    task = setup.task(0, Segment(0, 1))
    node, away = next((n, m) for n in setup.units[0].members for m in world.motions(n) if m.target in task.region)
    start = world.cell_of(node)
    leg = Leg.start(setup, 0, Step(Segment(0, 1), 0), start, task.exit)
    world.apply(away)
    leg.moved(away.target)
    leg.stuck = 3 * TUNING.yield_after  # long enough to give way to any unit's Catom near it
    way = _walker(setup, world, node).give_way(leg, away.target)
    assert way is not None and way.target == start and leg.pause > 0


def test_a_catom_told_to_follow_plans_its_way_as_if_the_one_ahead_had_left_the_goal():
    setup, world = _start("move-one-step")
    task = setup.task(0, Segment(0, 1))
    rules = motion_rules(setup.rule)

    def way(node: int) -> list | None:
        return reachability.shortest_path(world.states, rules, world.cell_of(node), task.exit, task.region)

    node = next(n for n in setup.units[0].members if (found := way(n)) is not None and len(found) > 2)
    world.states.set(task.exit, OCCUPIED)  # the unit-mate ahead has just got there
    here = world.cell_of(node)
    alone = Leg.start(setup, 0, Step(Segment(0, 1), 1), here, task.exit)  # told to go
    following = Leg.start(setup, 0, Step(Segment(0, 1), 1, hold=True), here, task.exit)  # told to follow (held)
    assert following.held and not alone.held and following.step == alone.step  # told the step again, it goes on
    walker = _walker(setup, world, node)
    assert walker.astar_step(alone, here) is None  # its goal is taken: no way yet
    assert walker.astar_step(following, here) is not None  # the one ahead leaves it before it gets there
    assert walker.knowledge.states.get(task.exit) == OCCUPIED  # the occupancy is left as found


def test_a_catom_on_its_way_keeps_clear_of_the_final_cells_its_unit_mates_fill_meanwhile():
    # humanoid, unit 0's second hop: its shortest way runs beside two of the unit's final cells
    setup, world = _start("humanoid")
    task = setup.task(0, Segment(1, 2))
    fills = setup.finals[0] & task.region
    rules = motion_rules(setup.rule)
    node = setup.units[0].members[0]
    world.states.set(world.cell_of(node), EMPTY)
    world.states.set(task.entry, OCCUPIED)

    def open_with_fills(path: list) -> bool:
        """Whether every motion of ``path`` still works with the final cells filled (never pivots)."""
        for cell in fills:
            world.states.set(cell, OCCUPIED)
        try:
            return all(b in reachability.motion_targets(world.states, rules, a, fills) for a, b in itertools.pairwise(path))
        finally:
            for cell in fills:
                world.states.set(cell, EMPTY)

    shortest = reachability.shortest_path(world.states, rules, task.entry, task.exit, task.region)
    assert fills and shortest is not None and not open_with_fills(shortest)
    leg = Leg.start(setup, 0, Step(Segment(1, 2), 3), task.entry, task.exit)
    assert leg.fills == fills
    walker = _walker(setup, world, node)
    assert walker.astar_step(leg, task.entry) is not None
    way = leg.path
    assert way[0] == task.entry and way[-1] == task.exit and open_with_fills(way)
    assert all(walker.knowledge.states.get(cell) == EMPTY for cell in fills)  # the occupancy is left as found


def _hanging_on_the_one_ahead(setup: ReconfigurationSetup, world: World) -> tuple[int, int]:
    """Two of move-one-step's unit Catoms put in its first hop: a held follower whose only contact is the one ahead.

    The one ahead may not leave: it would cut the follower off.
    """
    task = setup.task(0, Segment(0, 1))
    ahead, follower = setup.units[0].members[:2]
    for node in (ahead, follower):
        world.remove(node)

    def to_exit(cell) -> float:
        return math.dist(world_position(cell, 1.0), world_position(task.exit, 1.0))

    free = sorted(c for c in task.region if not world.is_occupied(c))
    for a, b in itertools.product(free, repeat=2):
        if b not in neighbours(a) or not to_exit(a) < to_exit(b) < TUNING.hold_from_exit:
            continue
        world.add(Module(ahead, a))
        world.add(Module(follower, b))
        if [c for c in neighbours(b) if world.is_occupied(c)] == [a] and world.motions(ahead) and world.motions(follower):
            return ahead, follower
        world.remove(ahead)
        world.remove(follower)
    raise AssertionError("no such pair of cells in the hop")


def test_a_held_catom_that_alone_holds_on_the_unit_mate_ahead_makes_room_for_it():
    setup, world = _start("move-one-step")
    task = setup.task(0, Segment(0, 1))
    ahead, follower = _hanging_on_the_one_ahead(setup, world)
    here = world.cell_of(follower)
    leg = Leg.start(setup, 0, Step(Segment(0, 1), 1, hold=True), here, task.exit)
    walker = _walker(setup, world, follower)
    assert walker.holding(leg, here) and not stays_connected(world, ahead)
    assert all(walker.make_room(leg, here) is None for _ in range(TUNING.make_room_after - 1))  # held a while first
    room = walker.make_room(leg, here)
    assert room is not None and leg.pause > 0
    world.apply(room)
    assert stays_connected(world, ahead) and world.motions(ahead)


def _request(keeper: LightKeeper, unit: int, mm) -> LightRequest:
    return LightRequest(
        Level.MM, unit, keeper.setup.tiling.seed(mm), run="r", sender=1000 + unit, receiver=keeper.coordinator.node_id
    )


def _release(keeper: LightKeeper, unit: int, mm) -> LightRelease:
    return LightRelease(
        Level.MM, unit, keeper.setup.tiling.seed(mm), run="r", sender=1000 + unit, receiver=keeper.coordinator.node_id
    )


def test_the_keeper_admits_a_unit_into_an_mm_once_the_units_before_it_there_have_left():
    setup = _setup("ltoc1")
    keeper = LightKeeper(setup, setup.keeper)
    later = next(m for m in setup.plan.moves if any(d.before is not None for d in m.after))
    dep = next(d for d in later.after if d.before is not None)
    assert keeper.on_request(_request(keeper, later.index, dep.before)) == []  # the earlier unit has not left it
    links = keeper.wait_links()
    assert any(link.unit == later.index and link.blocker == dep.move and not link.light for link in links)
    earlier = setup.plan.moves[dep.move]
    keeper.left[dep.move].update(earlier.path)  # (as if) the earlier unit went by everywhere
    keeper.done.add(dep.move)
    assert keeper.coordinator.light.inside(dep.before) is None
    grants = keeper.on_request(_request(keeper, later.index, dep.before))
    assert [g.unit for g in grants] == [later.index]
    assert keeper.coordinator.light.inside(dep.before) == later.index


def test_a_source_under_another_empties_only_once_the_one_above_has_gone():
    setup = _setup("tower-to-row")
    keeper = LightKeeper(setup, setup.keeper)
    top, middle = setup.plan.moves
    assert (top.source, middle.source) == ((0, 0, 2), (0, 0, 1))
    assert keeper.on_request(_request(keeper, middle.index, middle.source)) == []  # the top MM would hang in the air
    assert keeper.coordinator.light.inside(middle.source) is None
    waits = {(link.unit, link.blocker, link.mm, link.light) for link in keeper.wait_links()}
    assert waits == {(middle.index, top.index, mm, False) for mm in ((0, 0, 0), (0, 0, 1), (0, 0, 2))}
    grants = []
    for mm in top.path:  # the top unit goes down the tower and out
        assert [g.unit for g in keeper.on_request(_request(keeper, top.index, mm))] == [top.index]
        grants.append([g.unit for g in keeper.on_release(_release(keeper, top.index, mm))])
    assert grants == [[], [], [middle.index], []]  # let go once the top unit has left the MM under the middle
    assert keeper.coordinator.light.inside(middle.source) == middle.index


def test_a_source_waits_for_a_later_unit_that_has_set_out_to_pass_beside_it():
    setup = _setup("ltoc", spread=False)  # the original's flow, where a unit goes up the column past (0, 0, -1)
    under_column, passer = setup.plan.moves[6], setup.plan.moves[7]  # (0, 0, -1); up the column from (4, 0, -1)
    assert under_column.source == (0, 0, -1) and (0, 0, 0) in passer.path
    alone, passed_by = LightKeeper(setup, setup.keeper), LightKeeper(setup, setup.keeper)
    for keeper in (alone, passed_by):
        keeper.done.update(range(6))  # every unit before them is done
    assert passed_by.on_request(_request(passed_by, passer.index, passer.source))  # it sets out
    assert alone.on_request(_request(alone, under_column.index, under_column.source))  # nobody to wait for
    assert passed_by.on_request(_request(passed_by, under_column.index, under_column.source)) == []
    assert any(link.unit == under_column.index and link.blocker == passer.index for link in passed_by.wait_links())
    passed_by.done.add(passer.index)
    grants = passed_by.on_release(_release(passed_by, passer.index, passer.source))
    assert under_column.index in [g.unit for g in grants]  # it went by: the source empties now


def test_a_source_goes_ahead_of_an_earlier_one_beside_it_that_has_not_set_out():
    setup = _setup("ltoc")
    first, beside_first, beside_both, opposite = (setup.plan.moves[i] for i in (2, 3, 4, 5))
    assert [m.source for m in (first, beside_first, beside_both, opposite)] == [(5, 0, -1), (5, 0, 0), (5, 1, -1), (5, 1, 0)]
    keeper = LightKeeper(setup, setup.keeper)
    assert keeper.on_request(_request(keeper, first.index, first.source))
    assert keeper.on_request(_request(keeper, opposite.index, opposite.source))  # not beside the first: it need not wait
    assert keeper.on_request(_request(keeper, beside_first.index, beside_first.source)) == []
    assert {link.blocker for link in keeper.wait_links() if link.unit == beside_first.index} == {first.index, opposite.index}


def test_a_source_that_was_gone_ahead_of_once_is_not_gone_ahead_of_again():
    setup = _setup("ltoc")
    overtaken, second, first = (setup.plan.moves[i] for i in (14, 15, 16))  # (2, 0, -1) between (2, 0, 0) and (2, 1, -1)
    assert {second.source, first.source} <= set(mm_neighbours(overtaken.source))
    fresh, keeper = LightKeeper(setup, setup.keeper), LightKeeper(setup, setup.keeper)
    for k in (fresh, keeper):
        k.done.update(range(overtaken.index))  # every unit before them is done
    assert fresh.on_request(_request(fresh, second.index, second.source))  # alone, it may go first
    assert keeper.on_request(_request(keeper, first.index, first.source))
    assert keeper.on_request(_request(keeper, second.index, second.source)) == []
    assert any(link.unit == second.index and link.blocker == overtaken.index for link in keeper.wait_links())


def test_a_waiting_cycle_is_reported_as_a_deadlock():
    setup = _setup("tower-to-row")
    keeper = LightKeeper(setup, setup.keeper)
    light = keeper.coordinator.light
    light.request(0, (0, 0, 0))
    light.request(1, (1, 0, 0))
    light.request(0, (1, 0, 0))
    light.request(1, (0, 0, 0))
    found = deadlock_in(keeper.wait_links())
    assert found is not None and {link.unit for link in found.chain} == {0, 1}
    assert "deadlock: unit" in str(found)


@pytest.mark.parametrize("name", ["move-one-step", "tower-to-row"])
def test_small_scenarios_reach_the_target_with_astar_connected_and_without_collisions(name):
    result = run_reconfiguration(ReconfigureConfig(scenario=name, verify=True))
    assert result.success and result.target_reached and result.connected
    assert result.collisions == 0 and result.stall is None and result.units_moved == result.units
    assert result.time_steps > 0 and result.motions >= 10 * result.units
    kinds = result.messages["by_kind"]
    assert kinds["LightRequest"] == kinds["LightGrant"] == kinds["LightRelease"]
    assert kinds["MotionDone"] == result.motions


def test_a_run_is_deterministic():
    first, second = (run_reconfiguration(ReconfigureConfig(scenario="move-one-step")) for _ in range(2))
    assert (first.time_steps, first.motions, first.messages) == (second.time_steps, second.motions, second.messages)


def test_the_learned_policy_drives_legs_and_a_star_finishes_those_it_fails():
    result = run_reconfiguration(ReconfigureConfig(scenario="move-one-step", method="rl"))
    assert result.success and result.policy_legs > 0
    assert 0 <= result.fallbacks <= result.policy_legs
    assert result.decisions > 0  # the policy chose, on the local view its Catom knows


def test_a_policy_decision_sends_one_motion_request():
    # a second request for the same decision would be refused: the Catom is already in the target cell
    result = run_reconfiguration(ReconfigureConfig(scenario="move-one-step", method="rl"))
    assert result.success and "TARGET_OCCUPIED" not in result.denials
    kinds = result.messages["by_kind"]
    assert kinds["MotionRequest"] == kinds["MotionDone"] + kinds.get("MotionDeny", 0)


@pytest.fixture(scope="module")
def tower_to_row_by_method():
    return {m: run_reconfiguration(ReconfigureConfig(scenario="tower-to-row", method=m)) for m in ("astar", "rl")}


def test_policy_legs_keep_to_shortest_ways_so_they_make_about_as_many_motions_as_a_star(tower_to_row_by_method):
    astar, rl = tower_to_row_by_method["astar"], tower_to_row_by_method["rl"]
    assert astar.success and rl.success and rl.policy_legs > 0
    # every leg on a shortest way; the runs differ in when Catoms reach their cells, so in what their hops are planned on
    # (304 against 292 since the policy keeps the legs it handed to A* where only the entry it left opened a way)
    assert abs(rl.motions - astar.motions) <= 0.05 * astar.motions


def test_a_policy_catom_decides_on_what_it_knows_within_the_round_so_it_moves_every_round(tower_to_row_by_method):
    astar, rl = tower_to_row_by_method["astar"], tower_to_row_by_method["rl"]
    kinds = rl.messages["by_kind"]
    # its view is built from what it was told: it asks its neighbours only after a denial (each asks up to 12)
    assert rl.decisions > 0 and kinds.get("NeighbourQuery", 0) <= 12 * kinds.get("MotionDeny", 0) < rl.decisions
    # a round lost to each decision would add as many rounds as decisions; followers' timing differs a little by method
    assert rl.time_steps < astar.time_steps + rl.decisions // 4


def test_a_policy_catom_asks_its_neighbours_only_where_it_has_a_choice(tower_to_row_by_method):
    rl = tower_to_row_by_method["rl"]
    assert rl.forced > 0  # motions with a single way on, made without a view
    assert rl.messages["by_kind"].get("NeighbourQuery", 0) <= 12 * rl.decisions  # every query was for a decision
    assert rl.decisions + rl.forced <= rl.motions + rl.messages["by_kind"].get("MotionDeny", 0)


def test_a_run_with_faults_reports_them(capsys):
    result = run_reconfiguration(ReconfigureConfig(scenario="tower-to-row", faults=2, seed=1))
    assert result.faults == ["connector 6 of module 5", "connector 11 of module 8"]
    assert result.collisions == 0 and result.connected
    assert result.success and result.stall is None  # neither connector is on the units' way


def test_a_unit_that_finds_no_placement_stops_the_run_with_a_report_not_a_hang(monkeypatch):
    monkeypatch.setattr(placement_search, "plan_stream", lambda *args, **kwargs: None)
    result = run_reconfiguration(ReconfigureConfig(scenario="move-one-step", stall_rounds=100))  # rooms tried too
    assert not result.success and result.deadlock and result.units_moved == 0
    assert result.stall is not None and "no placement found" in str(result.stall)


def test_catoms_going_round_in_circles_stop_the_run_with_a_report_not_fifty_thousand_rounds():
    # three broken connectors close unit 0's way on tower-to-row: its Catoms step back and forth, none arriving
    # (with the closed-hop rule out of the way: it ends this run as a proven unreachable target long before)
    never = replace(DEFAULT_TUNING, closed_looks=10**6)
    result = run_reconfiguration(ReconfigureConfig(scenario="tower-to-row", faults=3, kind="connector", tuning=never))
    assert not result.success and result.deadlock and result.stall is not None
    assert result.stall.livelock and "none reaching its cell" in str(result.stall)
    assert result.time_steps < 2 * LIVELOCK_ROUNDS


def test_a_hop_without_a_plan_borrows_every_room_then_parks_then_borrows_each_room(monkeypatch):
    setup = _setup("move-one-step")
    first = setup.tiling.seed(setup.units[0].move.path[0])
    asked: list[StreamTask] = []

    def no_plan(states, task, **kwargs):
        if task.origin == first and task not in asked:
            asked.append(task)
        return None

    monkeypatch.setattr(placement_search, "plan_stream", no_plan)
    run_reconfiguration(ReconfigureConfig(scenario="move-one-step", stall_rounds=100))
    n_rooms = len(setup.rooms(0, 0, 1))
    streaming = [t.exit is not None for t in asked]
    assert n_rooms > 1 and streaming == [True, True] + [False] * (1 + n_rooms) + [True] * n_rooms
    every = asked[1].region
    assert every > asked[0].region and all(t.region < every for t in asked[-n_rooms:])
    assert len({t.region for t in asked[-n_rooms:]}) == n_rooms  # a new room each time


def test_a_hop_whose_placements_all_failed_starts_over_from_the_first_once_the_way_opens(monkeypatch):
    # As on humanoid3d: another unit's Catom closes every placement for a while; once it has gone,
    # the first placement has a plan but the last one, where the search ended, still has none.
    setup, world = _start("move-one-step")
    knows = _knowing(setup, world)
    leader = UnitLeader(setup, 0, knows, placement_search.PlanCache(setup.rule))
    hop = leader.hops[0]
    passer = next(c for c in sorted(box_cells(setup.tiling, leader.path[1])) if not world.is_occupied(c))
    closed_for_good = setup.task(0, Segment(0, 1, placement=hop.placements[-1]))
    plan_stream = placement_search.plan_stream

    def closed(states, task, **kwargs):
        if task == closed_for_good or states.get(passer) != EMPTY:
            return None
        return plan_stream(states, task, **kwargs)

    def answer_lights() -> None:
        while leader.asked is not None:
            leader.on_grant()

    monkeypatch.setattr(placement_search, "plan_stream", closed)
    world.add(Module(10_000, passer))
    _sync(knows, world)
    leader.start()
    answer_lights()
    assert hop.plan is None and hop.tried == len(hop.placements) - 1
    world.remove(10_000)
    _sync(knows, world)
    # a cell the leader's knowledge holds (the plan's box), out of the hop's region
    outside = (c for c in world.grid.cells() if c not in hop.task.region and knows.states.holds(c))
    far = next(c for c in outside if not world.is_occupied(c))
    for _ in range(4 * TUNING.max_backoff):
        if hop.plan is not None:
            break
        knows.felt_staying(far)  # things keep changing elsewhere
        knows.felt_empty(far)
        leader.advance()
        answer_lights()
    assert hop.plan is not None and hop.tried == 0


def _leader_with_two_parked_bridges() -> tuple[World, UnitLeader, StreamPlan]:
    """ltoc1's unit 1 at its hop 2 -> 3, its two bridges parked and its other Catoms gone on (not in the world)."""
    setup, world = _start("ltoc1")
    leader = UnitLeader(setup, 1, _knowing(setup, world), placement_search.PlanCache(setup.rule))
    hop = leader.hops[2]
    states = world.states.copy()
    for cell in setup.units[1].cells:
        states.set(cell, EMPTY)
    plan = placement_search.plan_stream(states, hop.task)
    assert plan is not None and len(plan.unwind) == 2
    members = setup.units[1].members
    for member in members:
        world.remove(member)
    for member, bridge in zip(members, plan.unwind, strict=False):
        world.add(Module(member, bridge))
        hop.parked[bridge] = member
        leader.settled[member] = bridge
    for member, final in zip(members[2:], sorted(setup.finals[1]), strict=False):
        leader.settled[member] = final
    hop.plan, hop.started, hop.passed = plan, hop.task.count, hop.task.count - 2
    leader.granted = set(leader.path[2:4])  # the hop holds its lights until its bridges are out
    _sync(leader.knowledge, world)
    return world, leader, plan


def _first_to_leave(leader: UnitLeader) -> int:
    hop = leader.hops[2]
    orders = [a for a in leader.advance() if isinstance(a, Order)]
    assert len(orders) == 1 and orders[0].cell == hop.task.exit
    return orders[0].catom


def test_the_leader_lets_its_bridges_leave_in_an_order_that_works_on_the_occupancy_of_the_moment():
    # As on humanoid3d: after the plan, another unit's Catom arrives where the first bridge leaving
    # would leave the second with no way out (the same cell as in the build order test).
    world, leader, plan = _leader_with_two_parked_bridges()
    hop = leader.hops[2]
    assert _first_to_leave(leader) == hop.parked[plan.unwind[0]]  # the plan's order while it works
    hop.plan, hop.unwound, hop.flying = plan, 0, set()
    leader.settled[hop.parked[plan.unwind[0]]] = plan.unwind[0]
    world.add(Module(10_000, (26, 20, 15)))
    _sync(leader.knowledge, world)
    assert _first_to_leave(leader) == hop.parked[plan.unwind[1]]
    assert hop.plan.unwind == plan.unwind[::-1]


def test_a_unit_mate_on_its_way_is_no_pivot_for_the_bridges_leaving_order():
    """With the Catom at (26, 20, 15), a unit-mate at (24, 19, 15) read as standing would let the plan's order
    through; it is on its way (it may be gone when the bridges pass), so the other order is taken."""
    world, leader, plan = _leader_with_two_parked_bridges()
    hop = leader.hops[2]
    world.add(Module(10_000, (26, 20, 15)))
    mate = next(m for m in leader.unit.members if m not in hop.parked.values())
    del leader.settled[mate]
    world.add(Module(mate, (24, 19, 15)))
    _sync(leader.knowledge, world)
    assert _first_to_leave(leader) == hop.parked[plan.unwind[1]]


def _record_orders(monkeypatch) -> list[tuple[str, int, Step]]:
    """Every order the unit leaders of a run give and every arrival they hear of, in order: (what, unit, step).

    Every order comes out of ``UnitLeader.advance``; every arrival goes into ``UnitLeader.on_reached``.
    """
    events: list[tuple[str, int, Step]] = []
    advance, on_reached = UnitLeader.advance, UnitLeader.on_reached

    def advancing(self):
        actions = advance(self)
        events.extend(("order", self.index, a.step) for a in actions if isinstance(a, Order))
        return actions

    def reaching(self, catom, step):
        if not step.clear:
            events.append(("reached", self.index, step))
        return on_reached(self, catom, step)

    monkeypatch.setattr(UnitLeader, "advance", advancing)
    monkeypatch.setattr(UnitLeader, "on_reached", reaching)
    return events


def _starts(events: list[tuple[str, int, Step]]) -> list[tuple[int, Step, int]]:
    """Each Catom's first order of a segment (told again, a held Catom goes on), with how many were on their way then."""
    flying: dict[tuple, set[int]] = {}
    told: set[tuple] = set()
    out = []
    for what, unit, step in events:
        key = (unit, step.segment.a, step.segment.b)
        on_the_way = flying.setdefault(key, set())
        if what == "reached":
            on_the_way.discard(step.slot)
        elif (key, step.slot) not in told:
            told.add((key, step.slot))
            out.append((unit, step, len(on_the_way)))
            on_the_way.add(step.slot)
    return out


def test_catoms_passing_through_a_hop_follow_each_other_and_reach_its_exit_in_order(monkeypatch):
    events = _record_orders(monkeypatch)
    result = run_reconfiguration(ReconfigureConfig(scenario="tower-to-row", verify=True))
    assert result.success and result.collisions == 0 and result.connected
    setup = _setup("tower-to-row")
    assert max(before for _, _, before in _starts(events)) == 1  # a follower set out while the one ahead was on its way
    reached: dict[tuple, list[int]] = {}
    for what, unit, step in events:
        task = setup.task(unit, step.segment)
        if what == "reached" and task.exit is not None and step.slot < task.count:
            reached.setdefault((unit, step.segment.a), []).append(step.slot)
    assert reached and all(slots == sorted(slots) for slots in reached.values())  # it held until that one was there


def test_catoms_leaving_the_source_frame_set_out_held_once_the_one_before_is_at_the_exit(monkeypatch):
    events = _record_orders(monkeypatch)
    result = run_reconfiguration(ReconfigureConfig(scenario="tower-to-row", verify=True))
    assert result.success and result.collisions == 0 and result.connected
    setup = _setup("tower-to-row")
    held = [
        before
        for unit, step, before in _starts(events)
        if step.hold and step.segment.a == 0 and setup.task(unit, step.segment).exit is not None
    ]
    assert held and set(held) == {0}  # none of the unit's Catoms on its way when one set out held


def _comparable(result) -> tuple:
    messages = {k: v for k, v in result.messages.items() if k != "dropped"}  # Zenoh never sees a message to nobody
    return result.time_steps, result.motions, result.success, messages


@pytest.mark.parametrize("method", ["astar", "rl"])
def test_zenoh_gives_the_same_rounds_motions_and_counts_as_memory(method):
    memory, zenoh = (
        run_reconfiguration(ReconfigureConfig(scenario="move-one-step", method=method, transport=transport))
        for transport in ("memory", "zenoh")
    )
    assert memory.success and _comparable(zenoh) == _comparable(memory)
