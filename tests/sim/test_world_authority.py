"""The world authority: start-up facts, grants and denials by the motion rules and faults, contacts, departures."""

from __future__ import annotations

import pytest

from catomnav.messaging import (
    WORLD_ID,
    DenyReason,
    Hello,
    MemoryTransport,
    Message,
    MotionDeny,
    MotionDone,
    MotionGrant,
    MotionRequest,
    NeighbourChanged,
    Role,
    RunCommand,
    RunControl,
)
from catomnav.sim.faults import ConnectorFault, DeadModule, FaultyCell
from catomnav.sim.lattice import direction_to, neighbours
from catomnav.sim.local_view import broken_mask, contacts_mask
from catomnav.sim.motion_graph import MotionGraph
from catomnav.sim.scenarios import get_scenario
from catomnav.sim.world import Module, World
from catomnav.sim.world_authority import WorldAuthority

RUN = "authority"


class Probe:
    """Endpoints for every module of a world, collecting what the world sends them."""

    def __init__(self, transport: MemoryTransport, world: World) -> None:
        self.transport = transport
        self.inbox: dict[int, list[Message]] = {m: [] for m in world.ids}
        self.endpoints = {m: transport.endpoint(m, self.inbox[m].append) for m in world.ids}

    def take(self, module: int) -> list[Message]:
        self.transport.run_until_idle()
        got, self.inbox[module][:] = list(self.inbox[module]), []
        return got

    def request(self, module: int, seq: int, target: tuple[int, int, int], pivot: tuple[int, int, int]) -> list[Message]:
        ep = self.endpoints[module]
        ep.send(MotionRequest(seq, target, pivot, **ep.envelope(WORLD_ID)))
        return self.take(module)


def setting(faults: tuple = (), max_steps: int = 20) -> tuple[WorldAuthority, Probe, MotionGraph]:
    scenario = get_scenario("paper-3mm")
    world = scenario.world()
    graph = MotionGraph(world, scenario.mover)
    world.set_faults(faults)
    transport = MemoryTransport(RUN)
    probe = Probe(transport, world)
    authority = WorldAuthority(transport, world, scenario.mover, scenario.goals[0], max_steps)
    return authority, probe, graph


def test_start_tells_each_live_module_its_body_and_the_mover_its_goal() -> None:
    authority, probe, _ = setting((ConnectorFault(2, 3), FaultyCell((11, 6, 3)), DeadModule(5)))
    world = authority.world
    for module in world.ids:
        ep = probe.endpoints[module]
        ep.send(Hello(Role.MODULE, **ep.envelope(WORLD_ID)))
    probe.transport.run_until_idle()
    assert authority.ready == set(world.ids) - {5} == authority.live
    authority.start()
    assert probe.take(5) == [], "a dead module runs no firmware: the world sends it nothing"
    for module in authority.live:
        contacts, start = probe.take(module)
        cell = world.cell_of(module)
        assert isinstance(contacts, NeighbourChanged) and contacts.cell == cell
        assert contacts.occupied_mask == contacts_mask(cell, world.is_occupied)
        assert contacts.neighbours == tuple(world.module_at(n) for n in neighbours(cell) if world.is_occupied(n))
        assert isinstance(start, RunControl) and start.command is RunCommand.START
        assert start.grid == world.grid.size and start.broken_mask == broken_mask(cell, world.resolved_faults)
        mobile = module == authority.mover
        assert (start.goal, start.max_steps) == ((authority.goal, 20) if mobile else (None, 0))
    assert broken_mask(world.cell_of(2), world.resolved_faults) >> 3 & 1
    assert probe.transport.counter.snapshot()["module_to_module"] == 0


def test_requests_are_judged_like_the_environment_judges_targets() -> None:
    """At every cell of the mover's motion graph, the world grants exactly the graph's (faulty) successors."""
    faults = (ConnectorFault(3, 10), FaultyCell((10, 5, 3)), DeadModule(9))
    authority, probe, graph = setting(faults, max_steps=0)
    authority.start()
    probe.take(authority.mover)
    world, mover = authority.world, authority.mover
    successors = graph.mask(faults).successors
    for cell in graph.nodes[:60]:
        world.remove(mover)
        world.add(Module(mover, cell))
        granted = {m.target for m in world.motions(mover)}
        assert granted == {graph.nodes[j] for j in successors[graph.index[cell]]}


def test_a_granted_motion_is_applied_and_announced() -> None:
    authority, probe, _ = setting()
    authority.start()
    for module in authority.live:
        probe.take(module)
    world, mover = authority.world, authority.mover
    source = world.cell_of(mover)
    motion = world.motions(mover)[0]
    replies = probe.request(mover, 1, motion.target, motion.pivot)
    assert [type(m) for m in replies] == [MotionGrant, NeighbourChanged, MotionDone]
    assert replies[1].cell == motion.target and replies[2].cell == motion.target
    assert world.cell_of(mover) == motion.target and authority.tally.path == [source, motion.target]
    touched = {world.module_at(n) for c in (source, motion.target) for n in neighbours(c)} - {None, mover}
    for module in world.ids:
        got = probe.take(module) if module != mover else []
        if module in touched:
            assert len(got) == 1 and isinstance(got[0], NeighbourChanged)
            assert got[0].occupied_mask == contacts_mask(world.cell_of(module), world.is_occupied)
        else:
            assert got == []


@pytest.mark.parametrize(
    ("case", "reason"),
    [
        ("occupied", DenyReason.TARGET_OCCUPIED),
        ("fault", DenyReason.FAULT),
        ("bad-pivot", DenyReason.BAD_PIVOT),
        ("rules", DenyReason.RULES),
        ("not-running", DenyReason.NOT_RUNNING),
    ],
)
def test_denials_say_why(case: str, reason: DenyReason) -> None:
    scenario = get_scenario("paper-3mm")
    plain = scenario.world()
    first = plain.motions(scenario.mover)[0]
    pivot_id = plain.module_at(first.pivot)
    assert pivot_id is not None
    authority, probe, _ = setting((DeadModule(pivot_id),) if case == "fault" else ())
    if case != "not-running":
        authority.start()
    probe.take(authority.mover)
    world, mover = authority.world, authority.mover
    cell = world.cell_of(mover)
    target, pivot = first.target, first.pivot
    if case == "occupied":
        target = next(n for n in neighbours(cell) if world.is_occupied(n))
    elif case == "bad-pivot":
        target = next(n for n in neighbours(cell) if not world.is_occupied(n) and n not in world.targets(mover))
        pivot = (0, 0, 0)
    elif case == "rules":
        target = next(n for n in neighbours(cell) if not world.is_occupied(n) and n not in world.targets(mover))
        pivot = next(n for n in neighbours(cell) if world.is_occupied(n))
    if case == "fault":
        assert all(m.target != target for m in world.motions(mover)), "the dead pivot was the only way there"
    (reply,) = probe.request(mover, 4, target, pivot)
    assert reply == MotionDeny(4, reason, run=RUN, sender=WORLD_ID, receiver=mover)
    assert world.cell_of(mover) == cell


def test_the_step_budget_is_enforced() -> None:
    authority, probe, _ = setting(max_steps=2)
    authority.start()
    probe.take(authority.mover)
    world, mover = authority.world, authority.mover
    occupied = next(n for n in neighbours(world.cell_of(mover)) if world.is_occupied(n))
    for seq in (1, 2):
        (reply,) = probe.request(mover, seq, occupied, occupied)
        assert isinstance(reply, MotionDeny) and reply.reason is DenyReason.TARGET_OCCUPIED
    (reply,) = probe.request(mover, 3, occupied, occupied)
    assert isinstance(reply, MotionDeny) and reply.reason is DenyReason.STEP_LIMIT
    assert authority.tally.requests == 3 and authority.tally.denials == {"TARGET_OCCUPIED": 2, "STEP_LIMIT": 1}


def test_stop_departure_and_shutdown() -> None:
    authority, probe, _ = setting()
    authority.start()
    world, mover = authority.world, authority.mover
    other = next(m for m in world.ids if m != mover and direction_to(world.cell_of(mover), world.cell_of(m)) is not None)
    ep = probe.endpoints[other]
    ep.send(RunControl(RunCommand.STOP, **ep.envelope(WORLD_ID)))
    probe.transport.run_until_idle()
    assert not authority.finished, "only the mover's STOP ends the run"
    authority.on_departed(other)
    assert DeadModule(other) in world.faults and authority.departed == [other] and other not in authority.live
    assert all(m.pivot != world.cell_of(other) for m in world.motions(mover))
    authority.on_departed(other)
    assert authority.departed == [other]
    ep = probe.endpoints[mover]
    ep.send(RunControl(RunCommand.STOP, **ep.envelope(WORLD_ID)))
    probe.transport.run_until_idle()
    assert authority.finished and not authority.mover_lost
    for module in world.ids:
        probe.take(module)
    authority.shutdown()
    for module in world.ids:
        got = probe.take(module)
        assert got == ([] if module == other else [RunControl(RunCommand.SHUTDOWN, run=RUN, sender=WORLD_ID, receiver=module)])
    assert probe.transport.counter.snapshot()["module_to_module"] == 0


def test_losing_the_mover_is_reported() -> None:
    authority, _, _ = setting()
    authority.start()
    authority.on_departed(authority.mover)
    assert authority.mover_lost


def test_graph_building_rules_and_dead_movers_are_refused() -> None:
    scenario = get_scenario("paper-3mm")
    with pytest.raises(ValueError, match="graph-building"):
        WorldAuthority(MemoryTransport(RUN), scenario.world(), scenario.mover, scenario.goals[0], 5, rule="loose-graph")
    world = scenario.world()
    world.set_faults([DeadModule(scenario.mover)])
    with pytest.raises(ValueError, match="not a live module"):
        WorldAuthority(MemoryTransport(RUN), world, scenario.mover, scenario.goals[0], 5)
