"""The command line of the simulator core: the JSON contracts other checks drive, and bad input."""

import json
from pathlib import Path

import pytest

from catomnav.cli import main
from catomnav.sim.config_xml import read_config


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture()
def paper_xml(tmp_path, capsys) -> Path:
    path = tmp_path / "paper.xml"
    assert run(capsys, "scenario", "export", "paper-3mm", str(path))[0] == 0
    return path


def test_motions_json_lists_sorted_distinct_targets_of_every_module_per_file(capsys, paper_xml):
    code, out, _ = run(capsys, "motions", str(paper_xml), str(paper_xml), "--json")
    data = json.loads(out)
    assert code == 0 and data["schema"] == "catomnav.motions/1" and data["rule"] == "listing"
    data = data["configs"]
    assert list(data) == [str(paper_xml)]
    world = read_config(paper_xml).world
    motions = data[str(paper_xml)]
    assert len(motions) == len(world) == 30
    assert motions["10,6,4"] == ["{},{},{}".format(*t) for t in world.targets(world.module_at((10, 6, 4)))]
    for targets in motions.values():
        assert targets == sorted(set(targets), key=lambda t: tuple(int(v) for v in t.split(",")))


def test_motions_rule_option_selects_the_canmoveto_variant(capsys, tmp_path):
    block = tmp_path / "block.xml"
    run(capsys, "scenario", "export", "scaffold-2x2x2", str(block))
    listing = json.loads(run(capsys, "motions", str(block), "--json")[1])["configs"][str(block)]
    canmoveto = json.loads(run(capsys, "motions", str(block), "--json", "--rule", "canmoveto")[1])["configs"][str(block)]
    assert all(set(listing[c]) <= set(canmoveto[c]) for c in listing)
    assert sum(listing[c] != canmoveto[c] for c in listing) == 5  # octa motions into locked cells


def test_astar_json_reports_paths_lengths_and_mean_for_the_paper_goals(capsys):
    code, out, _ = run(capsys, "astar", "--scenario", "paper-3mm", "--json")
    data = json.loads(out)
    assert code == 0 and data["start"] == [10, 6, 4] and len(data["goals"]) == 11
    lengths = [g["length"] for g in data["goals"]]
    assert data["mean_length"] == pytest.approx(sum(lengths) / 11) == pytest.approx(70 / 11)
    for g in data["goals"]:
        assert g["path"][0] == [10, 6, 4] and g["path"][-1] == g["goal"] and len(g["path"]) == g["length"] + 1


def test_astar_on_a_config_reports_unreachable_goals_as_null(capsys, paper_xml):
    code, out, _ = run(
        capsys, "astar", "--config", str(paper_xml), "--mover", "10,6,4", "--goal", "0,0,0", "--goal", "8,5,6", "--json"
    )
    data = json.loads(out)
    assert code == 0
    assert data["goals"][0] == {"goal": [0, 0, 0], "length": None, "path": []}
    assert data["goals"][1]["length"] == 3 and data["mean_length"] == 3


def test_scenario_list_names_paper_and_generated_blocks(capsys):
    names = run(capsys, "scenario", "list")[1].split()
    assert names[0] == "paper-3mm" and "scaffold-4x4x4" in names


def test_exported_scenario_marks_the_mover_and_its_goals(paper_xml):
    config = read_config(paper_xml)
    mover = config.world.module(config.world.module_at((10, 6, 4)))
    assert mover.attributes["isfree"] == "true" and len(config.goal_cells) == 11


def test_render_writes_a_png(capsys, tmp_path):
    out = tmp_path / "scene.png"
    assert run(capsys, "render", "--scenario", "paper-3mm", "--path", "astar", "--path", "policy", str(out))[0] == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "argv, message",
    [
        (["astar", "--goal", "1,2"], "is not a cell"),
        (["astar", "--goal", "99,0,0"], "outside the grid"),
        (["astar", "--scenario", "paper-9mm"], "unknown scenario"),
        (["motions", "nowhere.xml"], "cannot read"),
        (["astar", "--rule", "fast"], "invalid choice"),
    ],
)
def test_bad_input_is_one_line_exit_2(capsys, argv, message):
    try:
        code = main(argv)
    except SystemExit as stop:  # argparse's own errors exit from inside parse_args
        code = stop.code
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


BLOCKS = "<vs><world gridSize='10,10,10'><blockList>{}</blockList></world></vs>"


@pytest.mark.parametrize(
    "document, message",
    [
        ("<vs><world gridSize='10,10,10'><blockList><block position='1,1,1'/>", "malformed"),
        (BLOCKS.format("<block position='1,1,1'/><block position='1,1,1'/>"), "two modules"),
        (BLOCKS.format("<block position='12,1,1'/>"), "outside"),
        ('<?xml version="1.0"?><!DOCTYPE x [<!ENTITY a "aaaa"><!ENTITY b "&a;&a;&a;">]><vs>&b;</vs>', ""),
    ],
)
def test_bad_config_files_are_rejected_with_exit_2_and_nothing_written(capsys, tmp_path, document, message):
    bad = tmp_path / "bad.xml"
    bad.write_text(document)
    code, out, err = run(capsys, "motions", str(bad), "--json")
    assert code == 2 and out == "" and message in err.lower() and len(err.strip().splitlines()) == 1


def test_failed_render_leaves_no_file(capsys, tmp_path):
    out = tmp_path / "nothing.png"
    code, _, err = run(capsys, "render", "--scenario", "nope", str(out))
    assert code == 2 and not out.exists()
