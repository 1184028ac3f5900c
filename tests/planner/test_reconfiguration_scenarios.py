"""Reconfiguration scenarios: built-in data, the MM-set file format, and its errors."""

import json

import pytest

from catomnav.sim.lattice import Grid
from catomnav.sim.reconfiguration_scenarios import (
    ReconfigurationError,
    UnknownReconfigurationError,
    get_reconfiguration,
    load_mm_set,
    reconfiguration_from,
    reconfiguration_names,
)


def test_names_run_from_the_smallest_scenario_to_the_largest():
    names = reconfiguration_names()
    assert names[:2] == ["move-one-step", "tower-to-row"]
    assert set(names) == {
        "move-one-step", "tower-to-row", "ltoc1", "ltoc2", "ltoc3", "ltoc4", "ltoc", "line", "humanoid", "humanoid3d",
        "ltoc1-on-block",
    }  # fmt: skip
    sizes = [get_reconfiguration(n).n_catoms for n in names]
    assert sizes == sorted(sizes) and sizes[-2:] == [1800, 10_220]


def test_built_ins_are_the_shared_inputs_of_the_original_code(shared_json):
    shared = shared_json("testdata/repost/reconfigurations.json")["scenarios"]
    for name, entry in shared.items():
        scenario = get_reconfiguration(name)
        assert scenario.initial == {tuple(m[:3]): bool(m[3]) for m in entry["initial"]}
        assert scenario.target == {tuple(m[:3]): bool(m[3]) for m in entry["target"]}
        assert scenario.first_seed == tuple(entry["first_seed"]) and scenario.grid == Grid(tuple(entry["grid"]))
        assert scenario.source == entry["source"]


@pytest.mark.parametrize("name", reconfiguration_names())
def test_every_built_in_fits_its_grid(name):
    scenario = get_reconfiguration(name)
    for scaffold in (scenario.initial_scaffold(), scenario.target_scaffold()):
        assert all(scenario.grid.contains(c) for mm in scaffold.meta_modules.values() for c in mm.cells)


def test_small_built_ins():
    one = get_reconfiguration("move-one-step")
    assert one.n_catoms == 30 and one.n_sources == 1 and set(one.initial) - set(one.target) == {(0, 0, 1)}
    tower = get_reconfiguration("tower-to-row")
    assert set(tower.initial) == {(0, 0, 0), (0, 0, 1), (0, 0, 2)} and set(tower.target) == {(0, 0, 0), (1, 0, 0), (2, 0, 0)}


def test_the_scale_test_turns_ltoc1s_l_into_its_c_beside_a_block_that_stays():
    scale, ltoc1 = get_reconfiguration("ltoc1-on-block"), get_reconfiguration("ltoc1")
    staying = set(scale.initial) - set(ltoc1.initial)
    assert staying == set(scale.target) - set(ltoc1.target) and len(staying) == 1_002  # a 10x10x10 block and a stalk
    assert set(scale.initial) - staying == set(ltoc1.initial) and set(scale.target) - staying == set(ltoc1.target)
    assert scale.n_catoms == 10_220 and scale.n_sources == ltoc1.n_sources == 6
    assert not any(scale.initial.values()) and not any(scale.target.values())


def test_unknown_name_lists_the_built_ins():
    with pytest.raises(UnknownReconfigurationError, match="built in: move-one-step, tower-to-row"):
        get_reconfiguration("nope")


def test_files_in_both_forms_and_names_combine(tmp_path):
    start = tmp_path / "start.json"
    start.write_text(json.dumps({"first_seed": [8, 8, 4], "grid": [40, 30, 30], "mms": [[0, 0, 0], [0, 0, 1, 1]]}))
    goal = tmp_path / "goal.json"
    goal.write_text(json.dumps([[0, 0, 0, 0], [1, 0, 0, True]]))
    assert load_mm_set(start).mms == {(0, 0, 0): False, (0, 0, 1): True}
    scenario = reconfiguration_from(start, goal)
    assert scenario.name == "start->goal" and scenario.first_seed == (8, 8, 4) and scenario.grid == Grid((40, 30, 30))
    assert scenario.target == {(0, 0, 0): False, (1, 0, 0): True} and scenario.n_catoms == 30
    fitted = reconfiguration_from(goal, goal)
    assert all(fitted.grid.contains(c) for c in fitted.initial_scaffold().cells())
    mixed = reconfiguration_from("ltoc", "ltoc1")
    assert mixed.initial == get_reconfiguration("ltoc").initial and mixed.target == get_reconfiguration("ltoc1").target


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("{", "invalid JSON"),
        ('"mms"', "expected a JSON object"),
        ("{}", "missing 'mms'"),
        ('{"mms": [], "x": 1}', "unknown key"),
        ('{"mms": []}', "non-empty list"),
        ('{"mms": [[0, 0]]}', "entry 0"),
        ('{"mms": [[0, 0, 0.5]]}', "entry 0"),
        ('{"mms": [[0, 0, true]]}', "entry 0"),
        ('{"mms": [[0, 0, 0, 2]]}', "filled flag"),
        ('{"mms": [[0, 0, 0], [0, 0, 0, 1]]}', "listed twice"),
        ('{"mms": [[0, 0, 0]], "first_seed": [8, 8, 5]}', "even layer"),
        ('{"mms": [[0, 0, 0]], "grid": [10, 0, 10]}', "positive"),
    ],
)
def test_bad_files_are_refused_with_a_reason(tmp_path, content, message):
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(ReconfigurationError, match=message):
        load_mm_set(path)


def test_bad_placements_are_refused(tmp_path):
    with pytest.raises(ReconfigurationError, match="cannot read"):
        load_mm_set(tmp_path / "missing.json")
    small = tmp_path / "small.json"
    small.write_text(json.dumps({"grid": [10, 10, 10], "mms": [[0, 0, 0], [3, 0, 0]]}))
    with pytest.raises(ReconfigurationError, match="do not fit in grid"):
        reconfiguration_from(small, small)
    seeded = tmp_path / "seeded.json"
    seeded.write_text(json.dumps({"first_seed": [2, 2, 2], "mms": [[0, 0, 0]]}))
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"first_seed": [4, 4, 4], "mms": [[0, 0, 0]]}))
    with pytest.raises(ReconfigurationError, match="first_seed differs"):
        reconfiguration_from(seeded, other)
    assert reconfiguration_from("ltoc", other).first_seed == (4, 4, 4)  # a file's placement beats a built-in's default
    assert issubclass(ReconfigurationError, ValueError)
