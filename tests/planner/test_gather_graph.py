"""The gathered graph: truthful records of every live Catom give the world's motion graph; what it forgets and refuses."""

from __future__ import annotations

import pytest

from catomnav.planner.astar import MoverSuccessors, astar, lattice_heuristic
from catomnav.planner.gather_graph import GatheredGraph, Record
from catomnav.sim.faults import ConnectorFault, DeadModule, Fault, FaultyCell
from catomnav.sim.lattice import neighbours
from catomnav.sim.local_view import broken_mask, contacts_mask
from catomnav.sim.scenarios import get_scenario
from catomnav.sim.world import World

SCENARIO = get_scenario("paper-3mm")


def records_of(world: World, mover: int) -> list[Record]:
    """What every live static Catom of ``world`` answers to a gather."""
    dead = world.resolved_faults.dead_cells
    return [
        (m.cell, contacts_mask(m.cell, world.is_occupied), broken_mask(m.cell, world.resolved_faults))
        for m in world
        if m.id != mover and m.cell not in dead
    ]


def gathered(world: World, mover: int) -> GatheredGraph:
    graph = GatheredGraph(world.grid, mover)
    graph.learn(records_of(world, mover), replace=True)
    cell = world.cell_of(mover)
    graph.visit(cell, contacts_mask(cell, world.is_occupied))
    return graph


FAULTS: list[tuple[Fault, ...]] = [
    (),
    (ConnectorFault(2, 4), ConnectorFault(3, 1)),
    (FaultyCell((11, 7, 4)), FaultyCell((13, 6, 8))),
    (DeadModule(2), DeadModule(12)),
    (DeadModule(3), ConnectorFault(11, 10), FaultyCell((15, 5, 6))),
]


@pytest.mark.parametrize("faults", FAULTS)
def test_truthful_records_give_the_worlds_motion_graph(faults: tuple[Fault, ...]) -> None:
    """From every cell the mover can reach, the believed motions are the world's intact ones, so plans have A*'s length."""
    world = SCENARIO.world()
    world.set_faults(faults)
    mover = SCENARIO.mover
    truth = MoverSuccessors(world, mover)
    believed = gathered(world, mover).successors()
    reached, frontier = {SCENARIO.start}, [SCENARIO.start]
    while frontier:
        cell = frontier.pop()
        assert {t for t, _ in believed(cell)} == {t for t, _ in truth(cell)}, cell
        for target, _ in truth(cell):
            if target not in reached:
                reached.add(target)
                frontier.append(target)
    assert len(reached) > 20
    graph = gathered(world, mover)
    for goal in SCENARIO.goals:
        assert graph.plan(SCENARIO.start, goal).length == astar(SCENARIO.start, goal, truth).length


def test_a_refused_motion_is_never_planned_again() -> None:
    world = SCENARIO.world()
    graph = gathered(world, SCENARIO.mover)
    goal = SCENARIO.goals[0]
    first = graph.plan(SCENARIO.start, goal)
    assert first.path is not None
    graph.refuse(first.path[0], first.path[1])
    second = graph.plan(SCENARIO.start, goal)
    assert second.path is not None and second.path[1] != first.path[1]
    assert second.length is not None and first.length is not None and second.length >= first.length


def test_a_repair_forgets_the_silent_and_keeps_the_rest() -> None:
    """A neighbour that stays silent in a repair gather has died: no pivot any more, but its cell stays full."""
    world = SCENARIO.world()
    mover = SCENARIO.mover
    graph = gathered(world, mover)
    pivot = graph.plan(SCENARIO.start, SCENARIO.goals[0]).motions[0].pivot
    around = [n for n in neighbours(SCENARIO.start) if world.is_occupied(n)]
    fresh = [r for r in records_of(world, mover) if r[0] in around and r[0] != pivot]
    graph.learn(fresh, replace=False, silent=[pivot])
    assert pivot not in graph.records and pivot in graph.occupied()
    assert len(graph.records) == len(records_of(world, mover)) - 1
    world.set_faults([DeadModule(world.module_at(pivot))])  # type: ignore[arg-type]
    assert (
        graph.plan(SCENARIO.start, SCENARIO.goals[0]).length
        == astar(SCENARIO.start, SCENARIO.goals[0], MoverSuccessors(world, mover)).length
    )


def test_an_incomplete_picture_leads_towards_a_goal_out_of_view() -> None:
    """With only the records near the start, the plan ends at the known cell nearest to the goal, closer than the start."""
    world = SCENARIO.world()
    mover = SCENARIO.mover
    near = [r for r in records_of(world, mover) if r[0][2] <= 5]  # the bottom layers only
    graph = GatheredGraph(world.grid, mover, complete=False)
    graph.learn(near, replace=True)
    graph.visit(SCENARIO.start, contacts_mask(SCENARIO.start, world.is_occupied))
    goal = (13, 6, 10)
    assert astar(SCENARIO.start, goal, graph.successors()).path is None
    partial = graph.plan(SCENARIO.start, goal)
    assert partial.path is not None and partial.path[-1] != goal
    h = lattice_heuristic(goal)
    assert h(partial.path[-1]) < h(SCENARIO.start)
    complete = GatheredGraph(world.grid, mover)
    complete.learn(near, replace=True)
    assert complete.plan(SCENARIO.start, goal).path is None, "a complete picture without the goal means no path"
