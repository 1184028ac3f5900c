"""``compare --route mm``: the learned firmware hop by hop, and the gather baselines per section or whole."""

from __future__ import annotations

import json
from typing import Any

import pytest

from catomnav.cli import main


def compare(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, Any, str]:
    code = main(["compare", *argv])
    out, err = capsys.readouterr()
    return code, (json.loads(out) if "--json" in argv and code == 0 else out), err


def test_a_gather_per_section_costs_fewer_messages_than_a_whole_gather_on_a_big_scaffold(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """scaffold-5x5x5 (1,251 Catoms), nearest goals: the section's gather reaches a few MMs, the whole one every Catom."""
    argv = ["--scenario", "scaffold-5x5x5", "--route", "mm", "--faults", "0", "--episodes", "2", "--start", "near"]
    argv += ["--methods", "rl,gather-astar", "--gather-region", "section,whole", "--max-steps", "100", "--json"]
    code, data, _ = compare(capsys, *argv)
    assert code == 0 and data["route"] == "mm" and data["gather_regions"] == ["section", "whole"]
    rows = {(r["method"], r["gather_region"]): r for r in data["rows"]}
    assert set(rows) == {("rl", None), ("gather-astar", "section"), ("gather-astar", "whole")}
    assert rows[("rl", None)]["route"] == rows[("gather-astar", "section")]["route"] == "mm"
    assert rows[("gather-astar", "whole")]["route"] == "direct"
    section, whole = rows[("gather-astar", "section")], rows[("gather-astar", "whole")]
    assert section["success_rate"] == whole["success_rate"] == 1.0
    assert 0 < section["mean_messages"] < whole["mean_messages"] / 3
    assert rows[("rl", None)]["mean_messages"] < section["mean_messages"]


def test_direct_is_the_default_route_and_every_row_says_it(capsys: pytest.CaptureFixture[str]) -> None:
    code, data, _ = compare(capsys, "--faults", "0", "--episodes", "2", "--methods", "rl,gather-astar", "--json")
    assert code == 0 and data["route"] == "direct" and data["gather_regions"] == ["whole"]
    assert [(r["method"], r["route"], r["gather_region"]) for r in data["rows"]] == [
        ("rl", "direct", None),
        ("gather-astar", "direct", "whole"),
    ]
    assert all(r["route_repairs"] == 0 for r in data["rows"])


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--gather-region", "section"], "section goes with route mm"),
        (["--gather-region", "nearby"], "unknown gather region"),
        (["--route", "ring"], "invalid choice"),
    ],
)
def test_bad_route_flags_exit_2_with_one_line(capsys: pytest.CaptureFixture[str], argv: list[str], message: str) -> None:
    try:
        code = main(["compare", "--episodes", "1", *argv])
    except SystemExit as exited:  # argparse's own refusals
        code = exited.code
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_launch_route_mm_says_its_route_and_hops(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["launch", "--scenario", "scaffold-3x3x3", "--transport", "memory", "--route", "mm", "--max-steps", "100"]
    code = main([*argv, "--seed", "1", "--json"])
    data = json.loads(capsys.readouterr().out)
    assert code == 0 and data["success"] and data["route"] == "mm" and data["hops"] >= 1
    assert main([*argv[:-4], "--max-steps", "100", "--seed", "1", "--json"]) == 0
    direct = json.loads(capsys.readouterr().out)
    assert direct["route"] == "direct" and direct["hops"] is None


def test_fault_curves_route_mm_routes_the_policies_only(capsys: pytest.CaptureFixture[str], tmp_path) -> None:
    argv = ["fault-curves", "--scenario", "scaffold-2x2x2", "--route", "mm", "--start", "goals", "--faults", "0,1"]
    code = main([*argv, "--kinds", "connector", "--episodes", "4", "--max-steps", "100", "--out", str(tmp_path)])
    capsys.readouterr()
    data = json.loads((tmp_path / "fault_curves.json").read_text())
    assert code == 0 and data["route"] == "mm"
    assert {(r["agent"], r["route"]) for r in data["rows"]} == {
        ("default", "mm"),
        ("astar-blind", "direct"),
        ("astar-oracle", "direct"),
    }
