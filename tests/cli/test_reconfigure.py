"""``catomnav reconfigure``: the JSON contract, the scenario list, MM-set files, pictures, and exit codes."""

from __future__ import annotations

import json

import pytest

from catomnav.cli import main
from catomnav.planner import placement_search
from catomnav.runners.reconfiguration import Reconfiguration, ReconfigureConfig
from catomnav.sim.reconfiguration_scenarios import get_reconfiguration, reconfiguration_names


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_list_prints_the_built_in_scenarios_smallest_first(capsys):
    code, out, _ = run(capsys, "reconfigure", "--list")
    names = out.split()
    assert code == 0 and names == reconfiguration_names()
    assert names[:2] == ["move-one-step", "tower-to-row"] and {"ltoc", "humanoid", "humanoid3d", "line"} <= set(names)


def test_json_has_the_issue_keys_and_says_the_target_was_reached(capsys):
    code, out, _ = run(capsys, "reconfigure", "--scenario", "move-one-step", "--json")
    data = json.loads(out)
    assert code == 0
    for key in ("success", "target_reached", "collisions", "deadlock", "iterations", "time_steps", "motions", "messages"):
        assert key in data
    assert data["success"] and data["target_reached"] and data["collisions"] == 0 and not data["deadlock"]
    assert data["units_moved"] == 1 and data["iterations"] == 1 and data["time_steps"] > 0
    assert data["messages"]["total"] == data["messages"]["module_to_module"] + data["messages"]["world"]


def test_flow_picks_the_plan_s_global_flow_and_the_json_says_which(capsys):
    for flow in ("spread", "edmonds-karp"):
        code, out, _ = run(capsys, "reconfigure", "--scenario", "move-one-step", "--flow", flow, "--json")
        assert code == 0 and json.loads(out)["flow"] == flow
    crossings = {}
    for flow in ("spread", "edmonds-karp"):
        run_ = Reconfiguration(ReconfigureConfig(scenario="ltoc", flow=flow))
        run_.prepare()
        assert run_.plan is not None
        crossings[flow] = sum((1, 0, 0) in move.path[1:-1] for move in run_.plan.moves)
    assert crossings == {"spread": 4, "edmonds-karp": 7}


def test_initial_and_target_may_be_mm_set_files(capsys, tmp_path):
    scenario = get_reconfiguration("move-one-step")
    for role, mms in (("a", scenario.initial), ("b", scenario.target)):
        document = {"first_seed": list(scenario.first_seed), "grid": list(scenario.grid.size), "mms": [list(m) for m in mms]}
        (tmp_path / f"{role}.json").write_text(json.dumps(document))
    code, out, _ = run(
        capsys, "reconfigure", "--initial", str(tmp_path / "a.json"), "--target", str(tmp_path / "b.json"), "--json"
    )
    assert code == 0 and json.loads(out)["success"]


def test_render_draws_the_shape_before_and_after(capsys, tmp_path):
    out = tmp_path / "before-after.png"
    code, _, _ = run(capsys, "reconfigure", "--scenario", "move-one-step", "--render", str(out))
    assert code == 0 and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "argv",
    [
        ["--scenario", "no-such-scenario"],
        ["--initial", "move-one-step"],
        ["--scenario", "move-one-step", "--target", "ltoc"],
        ["--scenario", "move-one-step", "--sessions", "2"],
        ["--scenario", "move-one-step", "--transport", "zenoh", "--sessions", "0"],
        ["--scenario", "move-one-step", "--processes", "2"],
        ["--scenario", "move-one-step", "--transport", "zenoh", "--processes", "0"],
        ["--scenario", "move-one-step", "--transport", "zenoh", "--processes", "2", "--sessions", "2"],
        ["--scenario", "move-one-step", "--transport", "zenoh", "--processes", "2", "--loss", "0.1"],
        ["--scenario", "move-one-step", "--faults", "-1"],
        ["--scenario", "move-one-step", "--fault-round", "5"],
        ["--scenario", "move-one-step", "--faults", "1", "--fault-round", "0"],
        ["--scenario", "move-one-step", "--faults", "1", "--fault-where", "nowhere"],
        ["--initial", "/no/such/file.json", "--target", "ltoc"],
    ],
)
def test_bad_input_exits_2_with_one_line(capsys, argv):
    code, out, err = run(capsys, "reconfigure", *argv)
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1


def test_a_malformed_mm_set_file_exits_2(capsys, tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"mms": [[0, 0]]}')
    code, _, err = run(capsys, "reconfigure", "--initial", str(bad), "--target", "move-one-step")
    assert code == 2 and "bad.json" in err


def test_a_stalled_run_exits_3_and_says_who_waits(capsys, monkeypatch):
    monkeypatch.setattr(placement_search, "plan_stream", lambda *args, **kwargs: None)
    code, out, err = run(capsys, "reconfigure", "--scenario", "move-one-step", "--json")
    data = json.loads(out)
    assert code == 3 and data["deadlock"] and not data["success"]
    assert "no placement found" in err


def test_a_target_faults_put_out_of_reach_exits_1_and_the_json_proves_it(capsys):
    code, out, err = run(capsys, "reconfigure", "--scenario", "tower-to-row", "--faults", "3", "--kind", "connector", "--json")
    data = json.loads(out)
    assert code == 1 and err == "" and not data["success"] and not data["deadlock"]
    assert data["target_reachable"] is False and data["replans"] == 1 and data["closed_links"]
    assert data["replan_log"][0]["flow"] < data["replan_log"][0]["demand"]


def test_the_table_shows_the_last_replans_flows_and_whether_the_faults_alone_close_the_target(capsys):
    code, out, _ = run(capsys, "reconfigure", "--scenario", "tower-to-row", "--faults", "3", "--kind", "connector")
    assert code == 1
    row = next(line for line in out.splitlines() if "free flow" in line)
    assert "0 / 0 / 2" in row and "the faults close the target" in row


def test_the_json_always_says_target_reachable_and_replans(capsys):
    code, out, _ = run(capsys, "reconfigure", "--scenario", "move-one-step", "--json")
    data = json.loads(out)
    assert code == 0 and data["target_reachable"] is True and data["replans"] == 0 and data["closed_links"] == []
    assert data["fault_log"] == [] and data["replan_log"] == []


def test_fault_round_and_fault_where_steer_the_faults(capsys):
    argv = ["reconfigure", "--scenario", "tower-to-row", "--faults", "1", "--fault-where", "anywhere", "--json"]
    code, out, _ = run(capsys, *argv, "--fault-round", "30")
    data = json.loads(out)
    assert code in (0, 1) and [f["appeared"] for f in data["fault_log"]] == [30]
