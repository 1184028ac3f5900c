"""The hop task: training environments that follow the planner's MM route, and a real short MaskablePPO run on it."""

import json

import pytest

from catomnav.cli import main
from catomnav.planner.mm_route import HopGraph
from catomnav.policies.evaluation import PolicyAgent, evaluate
from catomnav.policies.numpy_policy import load_policy
from catomnav.policies.training import TrainConfig, make_env, make_vec_env
from catomnav.sim.fault_model import FaultModel
from catomnav.sim.navigation_env import NavigationEnv


def hop_router(env: NavigationEnv) -> HopGraph:
    assert env.scenario.scaffold is not None
    return HopGraph.build(env.scenario.scaffold, env.graph)


HOPS = TrainConfig(extra_scenarios=("scaffold-3x3x3",), extra_envs=2, n_envs=4, route="mm", extra_faults=True)


def test_the_extra_environments_of_the_hop_task_follow_the_route_and_every_other_one_draws_faults():
    vec = make_vec_env(HOPS, [0.0], FaultModel(1), router_for=hop_router)
    extras = [vec.envs[k].unwrapped for k in (2, 3)]
    assert all(isinstance(env.router, HopGraph) for env in extras)
    assert extras[0].fault_model is None and extras[1].fault_model is not None
    router = extras[1].router
    _, info = extras[1].reset(seed=1, options={"start": router.entry((0, 0, 0)), "goal": router.entry((2, 2, 2))})
    assert info["hops"] == len(router(router.entry((0, 0, 0)), router.entry((2, 2, 2)))) > 1 and len(info["faults"]) == 1
    assert vec.envs[0].unwrapped.router is None  # the paper's task stays direct
    with pytest.raises(ValueError, match="router factory"):
        make_env(HOPS, extra="scaffold-3x3x3")


def test_train_route_mm_needs_extra_scenarios_and_writes_nothing(tmp_path, capsys):
    assert main(["train", "--route", "mm", "--out", str(tmp_path / "run")]) == 2
    assert "--extra-scenario" in capsys.readouterr().err and not (tmp_path / "run").exists()


@pytest.mark.slow
def test_a_real_short_finetune_on_the_hop_task_records_it_and_already_shortens_the_hops(tmp_path):
    out = tmp_path / "hop"
    argv = ["finetune", "--from", "default", "--route", "mm", "--faults", "1", "--extra-faults", "--extra-scenario",
            "scaffold-3x3x3", "--extra-envs", "2", "--n-envs", "4", "--steps", "4096", "--eval-every", "4096",
            "--no-progress", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    config = json.loads((out / "training.json").read_text())["config"]
    assert config["route"] == "mm" and config["extra_faults"] is True
    assert (out / "latest-policy.npz").is_file()
    env = NavigationEnv("scaffold-3x3x3", start="goals", max_steps=200)
    before = evaluate(PolicyAgent(load_policy("default")), env, 26, router=hop_router(env))
    after = evaluate(PolicyAgent(load_policy(out)), env, 26, router=hop_router(env))
    assert after.route == "mm" and after.mean_hops > 2
    assert after.length_ratio < before.length_ratio  # 4,096 steps: 1.76 against the paper's policy's 2.11
