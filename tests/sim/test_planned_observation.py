"""The ``hop-v1`` observation: per action slot, the change in planned motions to the local goal on the designed structure."""

import numpy as np
import pytest

from catomnav.planner.mm_route import HopGraph
from catomnav.sim.faults import ConnectorFault, DeadModule
from catomnav.sim.lattice import neighbours
from catomnav.sim.local_view import view_in
from catomnav.sim.navigation_env import NavigationEnv
from catomnav.sim.observation import CUT_OFF, LAYOUTS, Observer
from catomnav.sim.planned_distance import PlannedDistance, sensed_faults


@pytest.fixture(scope="module")
def env() -> NavigationEnv:
    return NavigationEnv("scaffold-3x3x3", start="goals", max_steps=200, layout="hop-v1")


@pytest.fixture(scope="module")
def router(env) -> HopGraph:
    assert env.scenario.scaffold is not None
    return HopGraph.build(env.scenario.scaffold, env.graph)


def test_hop_v1_is_local_v1_plus_the_planned_key():
    local, hop = dict(LAYOUTS["local-v1"].keys), dict(LAYOUTS["hop-v1"].keys)
    assert hop == {**local, "planned": (18,)} and [k for k, _ in LAYOUTS["hop-v1"].keys] == sorted(hop)


def test_each_slot_shows_whether_its_motion_brings_the_catom_nearer_its_local_goal_on_the_designed_structure(env, router):
    start, goal = router.entry((0, 0, 0)), router.entry((2, 2, 2))
    obs, _ = env.reset(options={"start": start, "goal": goal, "router": router})
    local = router(start, goal)[0]
    here = env.graph.distance(start, local, ())
    assert here is not None and here > 0
    for k, target in enumerate(env.current_choices.targets):
        if target is None:
            assert obs["planned"][k] == 0
        else:
            there = env.graph.distance(target, local, ())  # None: a trap, or a believed motion the mover never makes
            assert obs["planned"][k] == (CUT_OFF if there is None else np.clip(there - here, -1, 1))
    assert (obs["planned"] == -1).any()


def test_always_taking_a_nearer_slot_follows_the_plan_at_the_optimum_length(env, router):
    start, goal = router.entry((0, 0, 0)), router.entry((2, 2, 2))
    obs, info = env.reset(options={"start": start, "goal": goal, "router": router})
    done = False
    while not done:
        nearer = np.flatnonzero((obs["planned"] == -1) & env.action_masks())
        obs, _, terminated, truncated, info = env.step(int(nearer[0]))
        done = terminated or truncated
    assert info["success"] and info["motions"] <= len(router.planned_path(start, goal)) - 1 + info["hops"]


def test_a_dead_neighbour_the_catom_has_sensed_is_routed_round_in_its_planned_distances(env, router):
    start, goal = router.entry((0, 0, 0)), router.entry((2, 2, 2))
    local = router(start, goal)[0]
    dead = next(
        DeadModule(env.graph.module_at[c])
        for c in neighbours(start)
        if c in env.graph.module_at
        and env.graph.distance(start, local, [DeadModule(env.graph.module_at[c])]) is not None
        and env.graph.distance(start, local, [DeadModule(env.graph.module_at[c])]) != env.graph.distance(start, local, [])
    )
    obs, _ = env.reset(options={"start": start, "goal": goal, "router": router, "faults": [dead]})
    here = env.graph.distance(start, local, [dead])
    for k, target in enumerate(env.current_choices.targets):
        if target is not None:
            there = env.graph.distance(target, local, [dead])
            assert obs["planned"][k] == (CUT_OFF if there is None else np.clip(there - here, -1, 1))


def test_sensed_faults_are_the_broken_connectors_reported_and_the_silent_neighbours(env):
    cell = env.goals[0]
    touching = [c for c in neighbours(cell) if c in env.graph.module_at]
    silent, broken = touching[0], touching[1]
    faults = [DeadModule(env.graph.module_at[silent]), ConnectorFault(env.graph.module_at[broken], 3)]
    view = view_in(cell, env.scenario.world().grid, env.graph.module_at.__contains__, env.graph.resolve(faults))
    assert sensed_faults(view) == {(silent, -1), (broken, 3)}
    planned = PlannedDistance(env.graph)
    assert set(planned.faults(sensed_faults(view))) == set(faults)
    assert planned(cell, env.goals[-1], sensed_faults(view)) == env.graph.distance(cell, env.goals[-1], faults)


def test_hop_v1_without_the_designed_structure_is_refused():
    observer = Observer("hop-v1")
    choices = observer.choices((0, 0, 0), ())
    with pytest.raises(ValueError, match="hop-v1 needs the planned distances"):
        observer.observe((0, 0, 0), (1, 1, 1), choices, np.zeros(54, dtype=np.float32))
