"""The multi-agent navigation environment: PettingZoo's conformance tests, the conflict rule, the placement rule."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, seed_test
from pettingzoo.utils.conversions import parallel_to_aec

from catomnav.policies.multi_evaluation import SharedPolicyAgent, run_multi_episode
from catomnav.policies.numpy_policy import load_policy
from catomnav.sim import multi_nav_v0
from catomnav.sim.faults import ConnectorFault, DeadModule, FaultyCell
from catomnav.sim.lattice import are_adjacent
from catomnav.sim.multi_navigation_env import MultiNavigationEnv, MultiRewardConfig
from catomnav.sim.navigation_core import cell_view
from catomnav.sim.navigation_env import NavigationEnv
from catomnav.sim.observation import slot_of
from catomnav.sim.scenarios import Scenario, get_scenario
from catomnav.sim.world import Module, World

GOAL = (5, 5, 3)

# PettingZoo's notes that hold by design: dict observations (the single env's layout plus the mask),
# and agents that must wait with no valid action (another Catom blocks them).
pytestmark = [
    pytest.mark.filterwarnings("ignore:Observation is not a NumPy array"),
    pytest.mark.filterwarnings("ignore:Observation space for each agent probably should be"),
    pytest.mark.filterwarnings("ignore:Action mask numpy array is all zeros"),
]


@pytest.fixture(scope="module")
def plane() -> Scenario:
    """A hand-made world: a 5x5 layer of static Catoms (z = 2) that mobile Catoms roll on (z = 3)."""
    static = [Module(i + 1, (x, y, 2)) for i, (x, y) in enumerate((x, y) for y in range(2, 7) for x in range(2, 7))]
    world = World((9, 9, 6), [*static, Module(len(static) + 1, (3, 3, 3))])
    return Scenario("plane", "a 5x5 layer of Catoms", world, len(static) + 1, (GOAL,))


def random_actions(env: MultiNavigationEnv, obs: dict, rng: np.random.Generator) -> dict:
    """A valid action drawn for every agent (0, ignored, for an agent that has none)."""
    masks = {a: np.flatnonzero(obs[a]["action_mask"]) for a in env.agents}
    return {a: int(rng.choice(valid)) if len(valid) else 0 for a, valid in masks.items()}


# --- PettingZoo's own tests ---------------------------------------------------------------------
def test_parallel_env_passes_pettingzoos_parallel_api_test():
    parallel_api_test(multi_nav_v0.parallel_env(scenario="paper-3mm", agents=3), num_cycles=1000)


def test_parallel_env_passes_pettingzoos_parallel_seed_test():
    parallel_seed_test(lambda: multi_nav_v0.parallel_env(scenario="paper-3mm", agents=3))


@pytest.mark.parametrize("make", [multi_nav_v0.env, lambda **kw: parallel_to_aec(multi_nav_v0.parallel_env(**kw))])
def test_aec_form_passes_pettingzoos_api_test(make):
    api_test(make(scenario="scaffold-2x2x2", agents=4), num_cycles=1000)


def test_aec_form_passes_pettingzoos_seed_test():
    seed_test(lambda: multi_nav_v0.env(scenario="paper-3mm", agents=3))


# --- the conflict rule --------------------------------------------------------------------------
def claim(env: MultiNavigationEnv, agent: str, target: tuple) -> int:
    slot = slot_of(env.cell_of(agent), target)
    assert slot is not None and env.current_choices(agent).targets[slot] == target, "precondition: the motion is offered"
    return slot


@pytest.mark.parametrize("winner", [0, 1])
def test_two_agents_claiming_one_cell_exactly_one_moves_and_the_other_pays_the_conflict(plane, winner):
    env = MultiNavigationEnv(plane, 2, reward=MultiRewardConfig(conflict_penalty=0.7))
    starts, target = [(3, 3, 3), (5, 3, 3)], (4, 3, 3)
    env.reset(seed=0, options={"starts": starts, "goals": [GOAL, GOAL]})
    if winner == 1:  # the priority rotates with the step: agent 1 goes first at step 1
        env.step({"catom_0": None, "catom_1": None})
    _, rewards, _, _, infos = env.step({a: claim(env, a, target) for a in ("catom_0", "catom_1")})
    loser = f"catom_{1 - winner}"
    assert env.cell_of(f"catom_{winner}") == target and env.cell_of(loser) == starts[1 - winner]
    assert [m.target for m in env.step_motions] == [target]
    assert infos[loser]["conflict"] and infos[loser]["conflicts"] == 1 and not infos[f"catom_{winner}"]["conflict"]
    assert rewards[loser] == pytest.approx(-0.1 - 0.5 - 0.7)  # step, stay (a revisit), lost claim


@pytest.mark.parametrize("pivot_first", [False, True])
def test_a_moving_catom_is_never_a_pivot(plane, pivot_first):
    # the agent in (1, 3, 3) reaches (1, 4, 2), beside the layer, only by rotating around the agent in (1, 4, 3)
    mover, pivot, target, pivot_target = (1, 3, 3), (1, 4, 3), (1, 4, 2), (2, 4, 3)
    env = MultiNavigationEnv(plane, 2)
    order = [pivot, mover] if pivot_first else [mover, pivot]
    env.reset(seed=0, options={"starts": order, "goals": [GOAL, GOAL]})
    names = dict(zip(order, env.possible_agents, strict=True))
    believed = env._catoms[names[mover]].believed
    assert {m.pivot for m in believed if m.target == target} == {pivot}, "precondition: the only pivot is the other agent"
    env.step({names[mover]: claim(env, names[mover], target), names[pivot]: claim(env, names[pivot], pivot_target)})
    (motion,) = env.step_motions
    if pivot_first:  # the pivot left first: the mover lost its pivot and waits
        assert motion.target == pivot_target and env.cell_of(names[mover]) == mover
    else:  # the mover rotated around it: the pivot is held for the step
        assert motion.pivot == pivot and env.cell_of(names[pivot]) == pivot and env.cell_of(names[mover]) == target


def test_random_crowds_keep_the_guard_one_cell_per_catom_and_no_moving_pivot():
    for scenario, n in (("paper-3mm", 12), ("scaffold-2x2x2", 16)):
        env = MultiNavigationEnv(scenario, n, start="random")
        static = set(env.graph.module_at)
        rng = np.random.default_rng(1)
        conflicts = 0
        for episode in range(3):
            obs, _ = env.reset(seed=episode)
            while env.agents:
                obs, _, _, _, infos = env.step(random_actions(env, obs, rng))
                sources = {m.source for m in env.step_motions}
                targets = {m.target for m in env.step_motions}
                assert len(targets) == len(env.step_motions) and not sources & targets
                assert not {m.pivot for m in env.step_motions} & (sources | targets)
                cells = [env.cell_of(a) for a in env.agents]
                assert len(set(cells)) == len(cells) and not set(cells) & static
                assert all(c in env.graph.index for c in cells), "agents stay in the navigable cells"
                conflicts += sum(i["conflict"] for i in infos.values())
        assert conflicts > 0


def test_an_agent_at_its_goal_leaves_the_world_and_frees_its_cell(plane):
    env = MultiNavigationEnv(plane, 2)
    env.reset(seed=0, options={"starts": [(3, 3, 3), (5, 3, 3)], "goals": [(4, 3, 3), GOAL]})
    _, rewards, terminations, _, infos = env.step({"catom_0": claim(env, "catom_0", (4, 3, 3)), "catom_1": None})
    assert terminations == {"catom_0": True, "catom_1": False} and env.agents == ["catom_1"]
    assert infos["catom_0"]["success"] and rewards["catom_0"] == pytest.approx(1 - 0.1 + 150)
    assert (4, 3, 3) in env.current_choices("catom_1").targets


# --- the observation is the single env's ----------------------------------------------------------
def test_the_state_array_view_equals_the_view_built_from_neighbour_answers():
    rng = np.random.default_rng(0)
    for scenario, n in (("paper-3mm", 10), ("scaffold-2x2x2", 20)):
        env = MultiNavigationEnv(scenario, n, start="random")
        modules = sorted(env.graph.module_at.values())
        for episode in range(4):
            faults = []
            if episode % 2:
                faults = [
                    DeadModule(int(rng.choice(modules))),
                    ConnectorFault(int(rng.choice(modules)), int(rng.integers(12))),
                    FaultyCell(env.graph.nodes[int(rng.integers(env.graph.n_nodes))]),
                ]
            obs, _ = env.reset(seed=episode, options={"faults": faults})
            for _ in range(15):
                occupied = set(env.graph.module_at) | {env.cell_of(a) for a in env.agents}
                for agent in env.agents:
                    cell = env.cell_of(agent)
                    fast = env._state_views.view(env._states, cell, env._resolved)
                    slow = cell_view(cell, env._states.grid, occupied.__contains__, env._resolved, env.rules, env.observer)
                    assert fast.believed == tuple(m for m in slow.believed if m.target in env.graph.index)
                    np.testing.assert_array_equal(fast.occupancy, slow.occupancy)
                obs, *_ = env.step(random_actions(env, obs, rng))


def test_one_agent_sees_and_does_exactly_what_the_single_env_shows_the_default_policy():
    policy = load_policy("default")
    single, multi = NavigationEnv("paper-3mm"), MultiNavigationEnv("paper-3mm", 1)
    for goal in single.goals:
        obs, _ = single.reset(options={"goal": goal})
        multi_obs, _ = multi.reset(options={"goals": [goal]})
        while True:
            assert data_equivalence(obs, {k: v for k, v in multi_obs["catom_0"].items() if k != "action_mask"})
            action = policy.act(obs, single.action_masks())
            obs, reward, terminated, truncated, info = single.step(action)
            multi_obs, rewards, _, _, infos = multi.step({"catom_0": action})
            assert rewards["catom_0"] == reward
            assert {k: infos["catom_0"][k] for k in info} == info
            if terminated or truncated:
                assert info["success"] and not multi.agents
                break


def test_the_single_agent_default_policy_runs_as_the_shared_policy_of_several_catoms():
    env = MultiNavigationEnv("paper-3mm", 3)
    final = run_multi_episode(SharedPolicyAgent(load_policy("default")), env, seed=0)
    assert set(final) == set(env.possible_agents) and sum(i["success"] for i in final.values()) >= 1


# --- starts, goals, seeds -----------------------------------------------------------------------
@pytest.mark.parametrize(("scenario", "n"), [("paper-3mm", 8), ("scaffold-2x2x2", 8), ("scaffold-3x3x3", 64)])
def test_extra_agents_are_placed_apart_on_free_cells_from_which_their_goal_is_reachable(scenario, n):
    env = MultiNavigationEnv(scenario, n)
    _, infos = env.reset(seed=0)
    cells = [env.cell_of(a) for a in env.agents]
    assert cells[0] == get_scenario(scenario).start and len(set(cells)) == n
    assert not any(are_adjacent(a, b) for a in cells for b in cells)
    assert not set(cells) & set(env.goals)
    assert all(i["astar_length"] for i in infos.values())


def test_a_scenario_without_room_for_that_many_catoms_is_a_clear_error():
    with pytest.raises(ValueError, match="room for"):
        MultiNavigationEnv("paper-3mm", 500)


def test_seeded_runs_are_identical_and_seeds_draw_the_goals():
    runs = []
    for _ in range(2):
        env = MultiNavigationEnv("scaffold-2x2x2", 6, start="random")
        rng = np.random.default_rng(7)
        trace = []
        for episode in range(3):
            obs, infos = env.reset(seed=10 + episode)
            trace.append((obs, infos))
            while env.agents:
                step = env.step(random_actions(env, obs, rng))
                obs = step[0]
                trace.append(step)
        runs.append(trace)
    assert len(runs[0]) == len(runs[1]) and all(data_equivalence(a, b) for a, b in zip(*runs, strict=True))
    env = MultiNavigationEnv("paper-3mm", 4)
    goals = set()
    for seed in range(5):
        env.reset(seed=seed)
        goals.add(tuple(env.goal_of(a) for a in env.agents))
    assert len(goals) > 1
