"""The reconfiguration firmware knows only what a Catom can know: no firmware code reaches the world."""

from __future__ import annotations

import sys

import pytest

from catomnav.messaging import MotionReport, Positions
from catomnav.messaging.rounds import MemoryRounds
from catomnav.modules.reconfiguration import STAYING, Knowledge, ReconfigurationCatom, ReconfigurationSetup
from catomnav.modules.reconfiguration.step import Segment
from catomnav.modules.runtime import VirtualClock
from catomnav.planner.maxflow import plan_two_stage
from catomnav.planner.placement_search import PlanCache
from catomnav.runners import reconfiguration as runner
from catomnav.runners.reconfiguration import ReconfigureConfig, run_reconfiguration
from catomnav.sim.motion_rules import EMPTY, OCCUPIED
from catomnav.sim.reconfiguration_scenarios import get_reconfiguration
from catomnav.sim.world import StateArray, World

FIRMWARE = "catomnav.modules"


class FirmwareReachedTheWorld(AssertionError):
    pass


def _check_caller() -> None:
    """Raise if any frame on the stack runs code of the firmware package."""
    frame = sys._getframe(2)
    while frame is not None:
        name = frame.f_globals.get("__name__", "")
        if name == FIRMWARE or name.startswith(FIRMWARE + "."):
            raise FirmwareReachedTheWorld(f"{name} (line {frame.f_lineno}) read the world")
        frame = frame.f_back


class GuardedWorld(World):
    """The run's world: any access from a stack with firmware code on it raises."""

    def __getattribute__(self, name: str):  # type: ignore[no-untyped-def]
        _check_caller()
        return super().__getattribute__(name)


class GuardedStates(StateArray):
    """The run's world's occupancy, guarded the same way (a firmware object may have been handed it alone)."""

    def __getattribute__(self, name: str):  # type: ignore[no-untyped-def]
        _check_caller()
        return super().__getattribute__(name)


class GuardedAuthority(runner.RoundAuthority):
    """The world authority of the run, its world and occupancy guarded from the moment the run starts."""

    def __init__(self, transport, world, *args, **kwargs):  # type: ignore[no-untyped-def]
        world.states.__class__ = GuardedStates
        world.__class__ = GuardedWorld
        super().__init__(transport, world, *args, **kwargs)


def test_the_guard_raises_when_firmware_code_reads_the_world():
    world = get_reconfiguration("tower-to-row").initial_scaffold().world()
    world.states.__class__ = GuardedStates
    world.__class__ = GuardedWorld
    probe = {"__name__": FIRMWARE + ".probe"}
    exec("def read(world):\n    return world.cell_of(1)\n\ndef occupancy(states):\n    return states.get((0, 0, 0))", probe)
    with pytest.raises(FirmwareReachedTheWorld):
        probe["read"](world)
    with pytest.raises(FirmwareReachedTheWorld):
        probe["occupancy"](world.states)
    assert world.cell_of(1) is not None  # from here (not firmware) it reads as usual


@pytest.mark.parametrize("method", ["astar", "rl"])
def test_a_run_succeeds_with_a_world_no_firmware_code_may_touch(monkeypatch, method):
    monkeypatch.setattr(runner, "RoundAuthority", GuardedAuthority)
    result = run_reconfiguration(ReconfigureConfig(scenario="tower-to-row", method=method, verify=True))
    assert result.success, result.stall
    kinds = result.to_json()["messages"]["by_kind"]
    assert kinds["MotionReport"] > 0 and kinds["Positions"] > 0  # what the Catoms know, they were told


def _knowledge(name: str) -> tuple[ReconfigurationSetup, Knowledge]:
    scenario = get_reconfiguration(name)
    setup = ReconfigurationSetup.of(plan_two_stage(scenario.initial, scenario.target), scenario.initial_scaffold())
    return setup, Knowledge(setup)


def test_a_catom_starts_knowing_the_initial_shape_and_where_each_unit_catom_stands():
    setup, knows = _knowledge("tower-to-row")
    assert all(knows.is_occupied(c) for c in setup.initial_cells)
    unit = setup.units[0]
    assert [knows.cell_of(m) for m in unit.members] == list(unit.cells)
    staying = next(c for c in setup.initial_cells if c not in {x for u in setup.units for x in u.cells})
    assert knows.module_at(staying) == STAYING and knows.module_at(unit.cells[0]) == unit.leader


@pytest.mark.parametrize("name", ["ltoc1", "humanoid3d"])
def test_a_catom_holds_the_occupancy_of_the_plans_box_only_and_every_region_it_searches_lies_inside(name):
    setup, knows = _knowledge(name)
    whole = StateArray(setup.grid)
    assert knows.states.flat.nbytes < whole.flat.nbytes
    for unit in setup.units:
        for b in range(1, setup.n_hops(unit.move.index) + 1):
            task = setup.task(unit.move.index, Segment(b - 1, b))
            assert all(knows.states.covers(c) for c in task.region if setup.grid.contains(c))
    assert all(knows.states.get(c) == whole.get(c) for c in setup.grid.cells() if c not in setup.initial_cells)


def test_knowledge_follows_reported_motions_and_what_the_body_feels():
    setup, knows = _knowledge("tower-to-row")
    catom, start = setup.units[0].leader, setup.units[0].cells[0]
    before = knows.version
    free = next(c for c in ((start[0], start[1], start[2] + k) for k in range(1, 9)) if not knows.is_occupied(c))
    assert knows.moved(catom, free) and not knows.moved(catom, free)
    assert knows.states.get(start) == EMPTY and knows.states.get(free) == OCCUPIED and knows.version > before
    assert knows.since(0) == [(catom, free)]
    knows.felt_empty(free)  # it left that cell, for where it was not told
    assert knows.cell_of(catom) is None and knows.module_at(free) is None


def test_a_leader_learns_its_unit_mates_motions_and_drops_reports_it_cannot_trust():
    setup, _ = _knowledge("tower-to-row")
    delivery = MemoryRounds("r")
    leader_id = setup.units[0].leader
    leader = ReconfigurationCatom(delivery.transport_for(leader_id), leader_id, None, VirtualClock(), setup, PlanCache())
    mate, outsider = setup.units[0].members[1], setup.units[1].members[1]
    start = setup.units[0].cells[1]
    free = next(c for c in ((start[0], start[1], start[2] + k) for k in range(1, 9)) if not leader.knowledge.is_occupied(c))
    envelope = {"run": "r", "receiver": leader_id}
    leader.on_message(MotionReport(start, free, sender=mate, **envelope))
    leader.on_message(MotionReport(start, free, sender=outsider, **envelope))  # not of its unit
    leader.on_message(Positions(((mate, (10_000, 0, 0)),), sender=setup.keeper, **envelope))  # off the grid
    leader.on_message(Positions(((outsider, free),), sender=outsider, **envelope))  # neither its leader nor the keeper
    leader.on_round(act=False)
    assert leader.knowledge.cell_of(mate) == free and leader.knowledge.cell_of(outsider) == setup.units[1].cells[1]
    assert delivery.snapshot()["dropped"] == {"contradicts": 3}
