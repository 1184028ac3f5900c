"""The single-agent navigation environment: API conformance, reward, episode ends, determinism."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from catomnav.sim.fault_model import FaultModel
from catomnav.sim.faults import FaultyCell
from catomnav.sim.navigation_env import NavigationEnv, RewardConfig
from catomnav.sim.observation import slot_of

GOAL = (17, 5, 6)


@pytest.mark.parametrize("layout", ["local-v1", "padded-v1"])
def test_environment_passes_gymnasiums_checker(layout):
    check_env(NavigationEnv("paper-3mm", layout=layout), skip_render_check=True)


def test_action_masks_mark_exactly_the_offered_targets():
    env = NavigationEnv("paper-3mm")
    obs, _ = env.reset(seed=0, options={"goal": GOAL})
    mask = env.action_masks()
    assert mask.any() and (obs["mask"] == mask).all()
    assert all((t is not None) == m for t, m in zip(env.current_choices.targets, mask, strict=True))


def test_reward_equals_the_formula_along_a_shortest_path():
    cfg = RewardConfig(step_penalty=0.25, revisit_penalty=0.5, goal_reward=100.0)
    env = NavigationEnv("paper-3mm", reward=cfg)
    env.reset(options={"goal": GOAL})
    path = env.graph.shortest_path(GOAL)
    rewards = []
    for cell, nxt in zip(path, path[1:], strict=False):
        _, reward, terminated, _, info = env.step(slot_of(cell, nxt))
        rewards.append(reward)
    expected = [1 - 0.25] * (len(path) - 2) + [1 - 0.25 + 100.0]
    assert rewards == pytest.approx(expected)
    assert terminated and info["success"] and info["motions"] == len(path) - 1 == info["astar_length"]


def test_going_back_is_a_revisit_and_costs_the_distance_it_undoes():
    env = NavigationEnv("paper-3mm")
    env.reset(options={"goal": GOAL})
    path = env.graph.shortest_path(GOAL)
    env.step(slot_of(path[0], path[1]))
    if path[0] not in env.current_choices.targets:
        pytest.skip("the first motion of this path is not reversible")
    _, reward, *_ = env.step(env.current_choices.targets.index(path[0]))
    assert reward == pytest.approx(-1 - 0.1 - 0.5)


def test_an_action_outside_the_space_is_a_clear_error_and_a_masked_one_a_failed_attempt():
    env = NavigationEnv("paper-3mm")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="integer in 0..17"):
        env.step(18)
    with pytest.raises(ValueError, match="integer"):
        env.step(2.5)
    masked = int(np.flatnonzero(~env.action_masks())[0])
    _, reward, terminated, _, info = env.step(masked)
    assert info["invalid_action"] and info["motions"] == 0 and not terminated
    assert reward == pytest.approx(-0.1 - 0.5)


def test_a_state_without_any_motion_ends_the_episode_as_stuck():
    env = NavigationEnv("paper-3mm")
    succ = env.graph.mask().successors
    dead_end = next(i for i in range(env.graph.n_nodes) if not succ[i])
    before = next(a for a in range(env.graph.n_nodes) if dead_end in succ[a])
    cell, trap = env.graph.nodes[before], env.graph.nodes[dead_end]
    env.reset(options={"goal": GOAL, "start": cell})
    _, _, terminated, truncated, info = env.step(slot_of(cell, trap))
    assert terminated and not truncated and info["stuck"] and not info["success"]
    assert not env.action_masks().any()


def test_a_motion_believed_possible_but_refused_by_the_lock_test_is_denied_then_hidden():
    env = NavigationEnv("paper-3mm")
    for cell in env.graph.nodes:
        env.reset(options={"goal": GOAL, "start": cell})
        true = set(env.graph.successors(cell))
        phantom = [t for t in env.current_choices.targets if t is not None and t not in true]
        if phantom:
            break
    else:
        pytest.fail("paper-3mm has cells whose lock-test motions are only believed possible")
    _, _, _, _, info = env.step(env.current_choices.targets.index(phantom[0]))
    assert info["denied"] == 1 and info["path"] == [cell]
    assert phantom[0] not in env.current_choices.targets


def test_same_seed_gives_the_same_episodes_with_random_faults():
    def rollout(seed):
        env = NavigationEnv("paper-3mm", fault_model=FaultModel((1, 3), "mixed", "anywhere"), start="goals")
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        trace = []
        for _ in range(200):
            obs, reward, terminated, truncated, info = env.step(int(rng.choice(np.flatnonzero(env.action_masks()))))
            trace.append((reward, info["path"][-1], tuple(info["faults"])))
            if terminated or truncated:
                env.reset()
        return trace

    assert rollout(5) == rollout(5)
    assert rollout(5) != rollout(6)


def test_faults_show_only_through_what_the_catom_can_see():
    env = NavigationEnv("paper-3mm")
    clean, _ = env.reset(options={"goal": GOAL})
    target = next(t for t in env.current_choices.targets if t is not None)
    faulty, info = env.reset(options={"goal": GOAL, "faults": [FaultyCell(target)]})
    assert target not in env.current_choices.targets and info["faults"] == [FaultyCell(target)]
    assert set(clean) == set(faulty) and (clean["goal"] == faulty["goal"]).all()


def test_truncated_after_the_step_limit():
    env = NavigationEnv("paper-3mm", max_steps=3)
    env.reset(seed=1, options={"goal": (15, 5, 8)})
    for _ in range(3):
        mask = env.action_masks()
        *_, terminated, truncated, _ = env.step(int(np.flatnonzero(mask)[0]))
        if terminated:
            pytest.skip("episode ended before the limit")
    assert truncated


def test_environment_is_registered_with_gymnasium():
    import gymnasium as gym

    env = gym.make("catomnav/Navigate-v0", scenario="paper-3mm", max_steps=20)
    _, info = env.reset(seed=0)
    assert info["goal"] in env.unwrapped.goals and env.spec.max_episode_steps is None
