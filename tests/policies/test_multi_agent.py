"""The multi-agent form on the learning side: the mask-keeping VecEnv, a short real training, evaluation and CLI."""

import json

import numpy as np
import pytest
import torch as th

from catomnav.cli import main
from catomnav.policies.multi_agent import AgentSlotVecEnv, learn_multi_agent
from catomnav.policies.multi_evaluation import IndependentAStarAgents, SharedPolicyAgent, evaluate_multi, run_multi_episode
from catomnav.policies.numpy_policy import load_policy
from catomnav.policies.training import TrainConfig
from catomnav.sim.multi_navigation_env import MultiNavigationEnv
from catomnav.sim.observation import slot_of

th.set_num_threads(1)


def test_slots_keep_masks_finish_agents_apart_and_mark_time_limits():
    vec = AgentSlotVecEnv([lambda: MultiNavigationEnv("paper-3mm", 2, max_steps=3)])
    vec.set_options({"starts": [(10, 6, 4), (15, 5, 4)], "goals": [(11, 5, 4), (15, 5, 8)]})
    obs = vec.reset()
    env = vec.envs[0]
    assert set(obs) == {"goal", "mask", "occupancy", "visited"} and obs["mask"].shape == (2, 18)
    masks = np.stack(vec.env_method("action_masks"))
    np.testing.assert_array_equal(masks, obs["mask"] > 0)
    path = env.graph.shortest_path((11, 5, 4), [], (10, 6, 4))
    first = np.array([slot_of(path[0], path[1]), int(np.flatnonzero(masks[1])[0])])
    _, rewards, dones, infos = vec.step(first)
    assert not dones.any() and rewards.dtype == np.float32
    _, _, dones, infos = vec.step(np.array([slot_of(path[1], path[2]), int(np.flatnonzero(vec.action_masks()[1])[0])]))
    assert dones[0] and infos[0]["success"] and not infos[0]["TimeLimit.truncated"]
    assert set(infos[0]["terminal_observation"]) == set(obs)
    np.testing.assert_array_equal(vec.action_masks()[0], np.eye(18, dtype=bool)[0])  # a finished slot: one action
    obs, rewards, dones, infos = vec.step(np.zeros(2, dtype=np.int64))
    assert dones.all() and rewards[0] == 0 and infos[1]["TimeLimit.truncated"]  # step 3: the time limit
    assert env.agents == env.possible_agents  # and the environment started over


def test_masks_reach_maskable_ppo_through_the_vec_env():
    assert AgentSlotVecEnv([lambda: MultiNavigationEnv("paper-3mm", 2)]).has_attr("action_masks")


def test_a_short_real_multi_agent_training_produces_a_shared_policy(tmp_path):
    config = TrainConfig(steps=4096, n_envs=2, n_steps=256, n_epochs=4, eval_every=4096, seed=1)
    result = learn_multi_agent(config, 3, tmp_path, progress_bar=False, log=lambda _: None)
    assert result.model.num_timesteps >= 4096 and result.final.agents == 3
    env = MultiNavigationEnv("paper-3mm", 3)
    final = run_multi_episode(SharedPolicyAgent(load_policy(tmp_path)), env, seed=0)
    assert set(final) == set(env.possible_agents)
    summary = json.loads((tmp_path / "training.json").read_text())
    assert summary["final"]["agents"] == 3 and summary["config"]["reward"]["conflict_penalty"] == 0.5


def test_independent_astar_alone_takes_the_shortest_path_to_every_goal():
    report = evaluate_multi(IndependentAStarAgents(), MultiNavigationEnv("paper-3mm", 1), episodes=11)
    env = MultiNavigationEnv("paper-3mm", 1)
    lengths = [run_multi_episode(IndependentAStarAgents(), env, seed=k)["catom_0"]["astar_length"] for k in range(11)]
    assert report.success_rate == report.all_arrived == 1.0 and report.conflicts == 0
    assert report.makespan == report.sum_of_motions == pytest.approx(np.mean(lengths))


def test_evaluate_multi_agent_json_reports_the_shared_policy_and_the_astar_baseline(capsys):
    code = main(["evaluate", "--multi-agent", "--agents", "3", "--episodes", "4", "--json"])
    data = json.loads(capsys.readouterr().out)
    assert code == 0
    keys = {"agents", "episodes", "success_rate", "all_arrived", "makespan", "sum_of_motions", "conflicts"}
    assert set(data) == keys | {"schema", "baseline"} and set(data["baseline"]) == keys
    assert data["agents"] == data["baseline"]["agents"] == 3 and data["episodes"] == 4


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["evaluate", "--agents", "3"], "--agents needs --multi-agent"),
        (["evaluate", "--multi-agent", "--agents", "500"], "room for"),
        (["evaluate", "--multi-agent", "--faults", "1"], "do not apply"),
        (["train", "--agents", "3", "--out", "x"], "need --multi-agent"),
        (["train", "--multi-agent", "--agents", "0", "--out", "x"], "at least 1"),
    ],
)
def test_bad_multi_agent_options_are_one_line_exit_2(capsys, argv, message):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_train_multi_agent_writes_a_policy(capsys, tmp_path):
    argv = ["train", "--multi-agent", "--agents", "2", "--steps", "1024", "--n-envs", "1", "--eval-every", "1024"]
    assert main([*argv, "--no-progress", "--out", str(tmp_path)]) == 0
    assert "multi-agent training result" in capsys.readouterr().out
    load_policy(tmp_path)
