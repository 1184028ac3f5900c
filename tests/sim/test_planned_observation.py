"""The ``hop-v1`` observation: per action slot, the change in planned motions to the local goal on the designed structure."""

import numpy as np
import pytest

from catomnav.planner.mm_route import HopGraph
from catomnav.sim.faults import FaultyCell
from catomnav.sim.navigation_env import NavigationEnv
from catomnav.sim.observation import LAYOUTS, Observer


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
            there = env.graph.distance(target, local, ())  # None: a believed motion the lone mover never makes
            assert obs["planned"][k] == (1 if there is None else np.clip(there - here, -1, 1))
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


def test_faults_are_not_in_the_plan_they_show_only_through_the_mask(env, router):
    start, goal = router.entry((0, 0, 0)), router.entry((2, 2, 2))
    clean, _ = env.reset(options={"start": start, "goal": goal, "router": router})
    blocked = next(t for k, t in enumerate(env.current_choices.targets) if clean["planned"][k] == -1)
    faulty, _ = env.reset(options={"start": start, "goal": goal, "router": router, "faults": [FaultyCell(blocked)]})
    assert blocked not in env.current_choices.targets
    kept = env.current_choices.mask.astype(bool)
    assert np.array_equal(faulty["planned"][kept], clean["planned"][kept])


def test_hop_v1_without_the_designed_structure_is_refused():
    observer = Observer("hop-v1")
    choices = observer.choices((0, 0, 0), ())
    with pytest.raises(ValueError, match="hop-v1 needs the planned distances"):
        observer.observe((0, 0, 0), (1, 1, 1), choices, np.zeros(54, dtype=np.float32))
