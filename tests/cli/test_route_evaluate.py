"""``catomnav evaluate --route``: hop by hop along the planner's MM route, and direct left as it was."""

import json
from importlib import resources

import pytest

from catomnav.cli import main

DEFAULT_FILE = resources.files("catomnav.policies").joinpath("data/default.npz")
LENGTH_BOUND = 1.3

EPISODES = ["--scenario", "scaffold-3x3x3", "--start", "goals", "--episodes", "12", "--max-steps", "200", "--json"]


def evaluate(capsys, *argv: str) -> dict:
    assert main(["evaluate", *argv]) == 0
    return json.loads(capsys.readouterr().out)


def test_route_mm_reaches_every_goal_hop_by_hop_and_reports_hops_and_length_ratio(capsys):
    data = evaluate(capsys, *EPISODES, "--route", "mm")
    assert data["route"] == "mm" and data["success_rate"] == 1.0
    assert data["mean_hops"] > 2
    assert data["length_ratio"] >= 1.0 and data["length_ratio"] == pytest.approx(data["mean_length"] / _optimum(data))


def _optimum(data: dict) -> float:
    lengths = [g["astar_length"] * g["episodes"] for g in data["per_goal"] if g["episodes"]]
    return sum(lengths) / sum(g["episodes"] for g in data["per_goal"] if g["episodes"])


def test_route_direct_is_the_default_and_keeps_every_value_it_had(capsys):
    default = evaluate(capsys, *EPISODES)
    direct = evaluate(capsys, *EPISODES, "--route", "direct")
    assert default == direct and direct["route"] == "direct" and direct["mean_hops"] == 1.0
    before = evaluate(capsys, *EPISODES[:5], "30", *EPISODES[6:])  # the values evaluate gave before routes existed
    assert (before["success_rate"], before["mean_length"], before["optimal_goals"]) == (1.0, 26.033333333333335, 5)
    assert before["astar_mean_length"] == 19.01923076923077


def test_route_mm_with_multi_agent_is_refused(capsys):
    assert main(["evaluate", "--multi-agent", "--route", "mm"]) == 2
    assert "--route" in capsys.readouterr().err


def test_route_mm_on_paper_3mm_routes_goals_beside_the_structure_and_reaches_all_of_them(capsys):
    routed = evaluate(capsys, "--json", "--route", "mm")
    assert routed["route"] == "mm" and routed["success_rate"] == 1.0 and routed["mean_hops"] > 1
    assert routed["length_ratio"] <= 1.1


def test_route_mm_loads_the_shipped_hop_policy_and_keeps_near_the_optimum(capsys):
    hop = evaluate(capsys, *EPISODES[:5], "40", *EPISODES[6:], "--route", "mm")
    paper = evaluate(capsys, *EPISODES[:5], "40", *EPISODES[6:], "--route", "mm", "--policy", str(DEFAULT_FILE))
    assert hop["success_rate"] == 1.0 and hop["length_ratio"] <= LENGTH_BOUND
    assert hop["length_ratio"] < paper["length_ratio"]  # the paper's policy, not trained on hops, goes further
