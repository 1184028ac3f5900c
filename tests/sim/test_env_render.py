"""The environments as a new user meets them: registered on ``import catomnav.sim``, rendered, with a global state."""

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test, parallel_api_test, render_test, seed_test
from pettingzoo.utils.conversions import parallel_to_aec

from catomnav.sim import multi_nav_v0
from catomnav.sim.env_render import RenderConfig
from catomnav.sim.multi_navigation_env import MultiNavigationEnv
from catomnav.sim.navigation_env import NavigationEnv

pytestmark = [
    pytest.mark.filterwarnings("ignore:Observation is not a NumPy array"),
    pytest.mark.filterwarnings("ignore:Observation space for each agent probably should be"),
    pytest.mark.filterwarnings("ignore:Action mask numpy array is all zeros"),
]

SMALL = RenderConfig(width_px=160, height_px=120)


def test_gym_make_works_right_after_importing_catomnav_sim_and_renders_a_picture():
    code = (
        "import sys, catomnav.sim\n"
        "assert 'gymnasium' not in sys.modules, 'importing catomnav.sim must not load gymnasium'\n"
        "import gymnasium as gym\n"
        "env = gym.make('catomnav/Navigate-v0', render_mode='rgb_array')\n"
        "env.reset(seed=0)\n"
        "img = env.render()\n"
        "assert img.dtype.name == 'uint8' and img.ndim == 3 and img.shape[2] == 3, img.shape\n"
        "assert len(set(map(tuple, img.reshape(-1, 3)[::97]))) > 3, 'the picture is not blank'\n"
        "print(img.shape)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    assert out.stdout.strip() == "(480, 480, 3)"


def test_gymnasium_imported_first_also_sees_the_id():
    code = "import gymnasium as gym, catomnav.sim\nassert 'catomnav/Navigate-v0' in gym.registry\n"
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("mode", ["rgb_array", "human"])
def test_single_env_passes_gymnasiums_checker_with_rendering_on(mode, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    env = gym.make("catomnav/Navigate-v0", max_steps=10, render_mode=mode, render=SMALL).unwrapped
    check_env(env, skip_render_check=False)
    env.reset(seed=0)
    out = env.render()
    assert out is None if mode == "human" else out.shape == (120, 160, 3)
    env.close()


def test_a_picture_changes_when_the_mover_moves():
    env = NavigationEnv("paper-3mm", render_mode="rgb_array", render=SMALL)
    env.reset(seed=0)
    before = env.render()
    env.step(int(np.flatnonzero(env.action_masks())[0]))
    assert not np.array_equal(before, env.render())


def test_render_fps_follows_the_render_config():
    assert NavigationEnv.metadata["render_fps"] == RenderConfig().fps
    assert NavigationEnv("paper-3mm", render=RenderConfig(fps=12)).metadata["render_fps"] == 12
    assert MultiNavigationEnv("paper-3mm", 2, render=RenderConfig(fps=9)).metadata["render_fps"] == 9


def test_unknown_render_mode_is_refused():
    with pytest.raises(ValueError, match="render_mode"):
        NavigationEnv("paper-3mm", render_mode="ansi")
    with pytest.raises(ValueError, match="render_mode"):
        MultiNavigationEnv("paper-3mm", 2, render_mode="svg")


def test_multi_env_passes_pettingzoos_render_test(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    render_test(
        lambda render_mode=None: multi_nav_v0.env(scenario="paper-3mm", agents=3, render_mode=render_mode, render=SMALL)
    )


def test_aec_form_passes_pettingzoos_api_and_seed_tests_with_rendering_on():
    api_test(multi_nav_v0.env(scenario="scaffold-2x2x2", agents=4, render_mode="rgb_array", render=SMALL), num_cycles=200)
    seed_test(lambda: multi_nav_v0.env(scenario="paper-3mm", agents=3, render_mode="rgb_array", render=SMALL))


def test_multi_env_passes_the_parallel_api_test_with_rendering_on():
    env = multi_nav_v0.parallel_env(scenario="paper-3mm", agents=3, render_mode="rgb_array", render=SMALL)
    parallel_api_test(env, num_cycles=50)
    env.reset(seed=0)
    assert env.render().shape == (120, 160, 3)


def test_multi_env_state_is_in_its_space_follows_the_agents_and_survives_the_aec_conversion():
    env = MultiNavigationEnv("paper-3mm", 3)
    obs, _ = env.reset(seed=1)
    state = env.state()
    assert env.state_space.shape == (21,) and env.state_space.contains(state)
    assert state[6::7].tolist() == [1.0, 1.0, 1.0]
    size = np.array(env.scenario.base_world.grid.size, dtype=np.float32)
    assert np.allclose(state[0:3] * size, env.cell_of("catom_0"))
    assert np.allclose(state[3:6] * size, env.goal_of("catom_0"))
    rng = np.random.default_rng(0)
    for _ in range(5):
        actions = {
            a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"]) if obs[a]["action_mask"].any() else [0]))
            for a in env.agents
        }
        obs, *_ = env.step(actions)
        if env.step_motions:
            break
    assert env.step_motions, "precondition: someone moved"
    assert not np.array_equal(state, env.state())
    aec = parallel_to_aec(MultiNavigationEnv("paper-3mm", 3))
    aec.reset(seed=1)
    assert np.array_equal(aec.state(), state) and aec.state_space == env.state_space


def test_state_before_reset_is_an_error():
    with pytest.raises(RuntimeError, match="reset"):
        MultiNavigationEnv("paper-3mm", 2).state()


def test_looking_gymnasium_up_without_importing_it_keeps_the_registration_for_the_real_import():
    code = (
        "import importlib.util, catomnav.sim\n"
        "assert importlib.util.find_spec('gymnasium') is not None\n"
        "import gymnasium as gym\n"
        "assert 'catomnav/Navigate-v0' in gym.registry\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
