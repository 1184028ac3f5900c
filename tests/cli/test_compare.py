"""``catomnav compare``: the JSON contract, the plots, the same table on both transports, bad input."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from catomnav.cli import main
from catomnav.runners.compare import CompareConfig, compare_episodes
from catomnav.sim.navigation_env import NavigationEnv

ROW_KEYS = {"method", "faults", "success_rate", "mean_length", "mean_messages", "mean_bytes", "mean_rounds"}
GATHERS = ("gather-astar", "local-repair")


def compare(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, dict[str, Any] | str, str]:
    code = main(["compare", *argv])
    out, err = capsys.readouterr()
    return code, (json.loads(out) if "--json" in argv and code == 0 else out), err


def test_json_rows_per_method_and_fault_level_and_a_plot(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    plot = tmp_path / "compare.png"
    code, data, _ = compare(capsys, "--faults", "0,1", "--episodes", "3", "--json", "--plot", str(plot))
    assert code == 0 and isinstance(data, dict)
    rows = data["rows"]
    assert [(r["method"], r["faults"]) for r in rows] == [(m, f) for f in (0, 1) for m in ("rl", *GATHERS, "oracle")]
    for row in rows:
        assert ROW_KEYS <= row.keys() and row["episodes"] + row["unreachable"] == 3
        assert isinstance(row["success_rate"], float) and isinstance(row["mean_rounds"], float)
    by = {(r["method"], r["faults"]): r for r in rows}
    assert by[("oracle", 0)]["mean_messages"] == 0 and by[("oracle", 0)]["success_rate"] == 1.0
    assert by[("gather-astar", 0)]["mean_messages"] == 70.0, "paper-3mm has 35 contact links: 2 messages each"
    assert by[("gather-astar", 0)]["mean_length"] == by[("oracle", 0)]["mean_length"]
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_per_record_replies_cost_a_message_per_record_and_hop(capsys: pytest.CaptureFixture[str]) -> None:
    """Every record travels on its own: on paper-3mm 41 requests (as aggregated) and, in memory, 155 replies (the
    29 records' depths in the echo tree) instead of 29."""
    argv = ["--faults", "0", "--episodes", "2", "--methods", "rl,gather-astar", "--json"]
    _, aggregated, _ = compare(capsys, *argv)
    code, per_record, _ = compare(capsys, *argv, "--gather-replies", "per-record")
    assert code == 0 and isinstance(aggregated, dict) and isinstance(per_record, dict)
    assert per_record["gather_replies"] == "per-record"
    gather = [next(r for r in data["rows"] if r["method"] == "gather-astar") for data in (aggregated, per_record)]
    assert gather[0]["mean_messages"] == 70.0 and gather[1]["mean_messages"] == 196.0
    assert aggregated["rows"][0] == per_record["rows"][0], "the learned firmware does not gather"


def test_several_scaffold_sizes_in_one_table(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    plot = tmp_path / "sizes.png"
    code, out, _ = compare(
        capsys, "--scenario", "paper-3mm,scaffold-2x2x2", "--faults", "0", "--episodes", "2", "--methods", "rl,gather-astar"
    )
    assert code == 0 and "scaffold-2x2x2" in out and "messages / rl" in out
    code, data, _ = compare(
        capsys, "--scenario", "paper-3mm,scaffold-2x2x2", "--faults", "0", "--episodes", "2", "--json", "--plot", str(plot)
    )
    assert isinstance(data, dict) and {r["catoms"] for r in data["rows"]} == {30, 81} and plot.is_file()
    gather = {r["scenario"]: r["mean_messages"] for r in data["rows"] if r["method"] == "gather-astar"}
    assert gather["scaffold-2x2x2"] > 2 * gather["paper-3mm"]


def test_the_same_seed_gives_the_same_table_on_both_transports(capsys: pytest.CaptureFixture[str]) -> None:
    """One episode whose fault appears on the way (the gather methods gather again), over 30 Zenoh processes.

    Equal but for what the order of arrival decides: the bytes of a gather (the shape of its echo tree,
    which decides how far each record travels; CI saw 0.2 % fewer and 16 % more than in memory, since
    msgpack integers also vary in size) and the rounds (measured in memory only).
    """
    args = ["--faults", "1", "--mid-episode", "1", "--episodes", "1", "--seed", "1", "--json"]
    _, memory, _ = compare(capsys, *args)
    code, zenoh, err = compare(capsys, *args, "--transport", "zenoh")
    assert code == 0, err
    assert isinstance(memory, dict) and isinstance(zenoh, dict) and zenoh["transport"] == "zenoh"
    regathered = {r["method"]: r["mean_messages"] for r in memory["rows"]}
    assert regathered["gather-astar"] == 140.0 and regathered["local-repair"] == 74.0
    for mine, theirs in zip(memory["rows"], zenoh["rows"], strict=True):
        assert theirs["mean_rounds"] is None and mine["mean_rounds"] is not None
        loose = {"mean_rounds"} | ({"mean_bytes"} if mine["method"] in GATHERS else set())
        assert {k: v for k, v in mine.items() if k not in loose} == {k: v for k, v in theirs.items() if k not in loose}


@pytest.mark.parametrize(
    "argv",
    [
        ["--methods", "rl,dijkstra"],
        ["--scenario", "nowhere"],
        ["--faults", "1,-1"],
        ["--episodes", "0"],
        ["--processes", "2"],
        ["--gather-radius", "0"],
        ["--mid-episode", "1.5"],
        ["--policy", "/no/such/policy.npz"],
    ],
)
def test_bad_input_is_one_line_and_exit_2(capsys: pytest.CaptureFixture[str], argv: list[str]) -> None:
    try:
        code = main(["compare", *argv])
    except SystemExit as exit:  # argparse's own errors
        code = exit.code  # type: ignore[assignment]
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "error" in err


def test_near_starts_are_the_goals_nearest_each_goal() -> None:
    """``--start near`` keeps navigations short on a large scaffold: every start is a goal at the least distance."""
    config = CompareConfig(scenarios=("scaffold-3x3x3",), start="near", episodes=12)
    env = NavigationEnv("scaffold-3x3x3", start=config.start_mode("scaffold-3x3x3"))
    episodes, unreachable = compare_episodes(env, config, 0)
    assert unreachable == 0 and len(episodes) == 12
    for episode in episodes:
        distances = [env.graph.distance(g, episode.goal) for g in env.goals if g != episode.goal]
        assert env.graph.distance(episode.start, episode.goal) == min(d for d in distances if d is not None)
