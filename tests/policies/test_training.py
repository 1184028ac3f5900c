"""Training, export and fine-tuning with real (short) MaskablePPO runs."""

import tempfile

import numpy as np
import pytest
import torch as th

from catomnav.policies.evaluation import OracleAStarAgent, PolicyAgent, evaluate, run_episode
from catomnav.policies.kl_finetune import KLMaskablePPO, finetune
from catomnav.policies.numpy_policy import NumpyPolicy, load_policy
from catomnav.policies.training import TrainConfig, build_model, learn, make_vec_env
from catomnav.sim.fault_model import FaultModel
from catomnav.sim.navigation_env import NavigationEnv
from catomnav.sim.observation import LAYOUTS, LayoutMismatchError

GOAL = (17, 5, 6)  # 8 motions from the paper's start


def random_success(env: NavigationEnv, episodes: int = 200) -> float:
    rng = np.random.default_rng(0)
    wins = 0
    for k in range(episodes):
        env.reset(seed=k, options={"goal": GOAL})
        while True:
            _, _, terminated, truncated, info = env.step(int(rng.choice(np.flatnonzero(env.action_masks()))))
            if terminated or truncated:
                wins += info["success"]
                break
    return wins / episodes


@pytest.fixture(scope="module")
def short_run():
    config = TrainConfig(goals=(GOAL,), steps=12_000, n_envs=4, n_steps=256, eval_every=6_000, seed=3)
    return learn(config, None, progress_bar=False, log=lambda _: None)


def test_a_short_real_training_run_beats_a_random_policy_on_one_goal(short_run):
    env = NavigationEnv("paper-3mm", goals=[GOAL])
    learned = run_episode(PolicyAgent(short_run.policy), env, {"goal": GOAL})
    assert learned["success"] and learned["motions"] <= 12
    assert random_success(env) < 0.5


def test_training_leaves_no_log_folder_behind(tmp_path, monkeypatch):
    """SB3's default logger makes an empty SB3-<time> folder in the temp directory on every run."""
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    config = TrainConfig(goals=(GOAL,), steps=128, n_envs=1, n_steps=64, batch_size=64, eval_every=128, seed=0)
    learn(config, None, progress_bar=False, log=lambda _: None)
    assert not list(tmp_path.glob("SB3-*"))


def test_numpy_export_takes_the_torch_policys_decision_on_every_probe_state(short_run):
    env = NavigationEnv("paper-3mm")
    probes = [pair for goal in env.goals for pair in env.observations_everywhere(goal)]
    assert len(probes) >= 1000
    model = short_run.model
    torch_actions = []
    for obs, mask in probes:
        action, _ = model.predict({k: v[None] for k, v in obs.items()}, action_masks=mask[None], deterministic=True)
        torch_actions.append(int(action[0]))
    policy = short_run.policy
    flat = np.stack([policy.flatten(obs) for obs, _ in probes])
    numpy_actions = policy.act_batch(flat, np.stack([m for _, m in probes]))
    assert numpy_actions.tolist() == torch_actions


def test_exported_policy_round_trips_through_its_file(short_run, tmp_path):
    path = tmp_path / "policy.npz"
    size = short_run.policy.save(path)
    loaded = load_policy(path)
    assert size == path.stat().st_size
    for a, b in zip(loaded.weights, short_run.policy.weights, strict=True):
        np.testing.assert_array_equal(a, b)


def test_a_policy_for_another_observation_layout_is_a_clear_error():
    padded = NavigationEnv("paper-3mm", layout="padded-v1")
    with pytest.raises(LayoutMismatchError, match="local-v1"):
        PolicyAgent(load_policy("default")).begin(padded, {})


def test_a_file_that_is_not_a_policy_is_a_clear_error(tmp_path):
    from catomnav.policies.numpy_policy import PolicyFileError

    bogus = tmp_path / "policy.npz"
    bogus.write_bytes(b"not a policy")
    with pytest.raises(PolicyFileError, match="not a catomnav policy"):
        load_policy(bogus)


def test_kl_to_reference_is_zero_when_the_policy_is_the_reference():
    th.set_num_threads(1)
    config = TrainConfig(n_envs=2, n_steps=64, batch_size=64)
    env = make_vec_env(config, [0.0])
    model = build_model(env, None, config, algorithm=KLMaskablePPO, kl_coef=1.0)
    model.set_reference(model.policy)
    obs = env.reset()
    masks = np.stack(env.env_method("action_masks"))
    tensor_obs, _ = model.policy.obs_to_tensor(obs)
    kl = model.kl_to_reference(tensor_obs, masks)
    assert kl.shape == (2,) and float(kl.detach().abs().max()) < 1e-6
    with th.no_grad():
        model.policy.action_net.bias.add_(th.linspace(-1, 1, model.policy.action_net.bias.numel()))
    assert float(model.kl_to_reference(tensor_obs, masks).detach().min()) > 0


def test_a_short_kl_fine_tuning_keeps_the_fault_free_decisions_on_the_paper_goals():
    config = TrainConfig(steps=4_096, n_envs=4, n_steps=256, eval_every=10**9, fault_count=1, ent_coef_start=0.0)
    before = load_policy("default")
    result = finetune(config, "default", kl_coef=10.0, out_dir=None, progress_bar=False, log=lambda _: None)
    env = NavigationEnv("paper-3mm")
    for goal in env.goals:
        path_before = run_episode(PolicyAgent(before), env, {"goal": goal})["path"]
        path_after = run_episode(PolicyAgent(result.policy), env, {"goal": goal})["path"]
        assert path_after == path_before
    assert evaluate(PolicyAgent(result.policy), env).optimal_goals == evaluate(PolicyAgent(before), env).optimal_goals


def test_unreachable_episodes_are_counted_apart_not_as_failures():
    env = NavigationEnv("paper-3mm")
    faults = FaultModel(3, "connector", "on-path")
    report = evaluate(OracleAStarAgent(), env, 110, 1, faults, path_agent=PolicyAgent(load_policy("default")))
    assert 0 < report.unreachable < report.episodes
    assert report.success_rate == 1.0  # the oracle reaches every reachable goal; the others are not failures
    assert sum(g.unreachable for g in report.per_goal) == report.unreachable


def test_numpy_policy_refuses_an_all_false_mask():
    policy = NumpyPolicy([np.zeros((18, 93), np.float32)], [np.zeros(18, np.float32)], LAYOUTS["local-v1"], {})
    obs = {"goal": np.zeros(3), "mask": np.zeros(18), "occupancy": np.zeros(54), "visited": np.zeros(18)}
    with pytest.raises(ValueError, match="no valid action"):
        policy.act(obs, np.zeros(18, dtype=bool))
