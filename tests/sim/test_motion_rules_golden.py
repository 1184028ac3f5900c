"""Golden tests: one-step motions recorded from VisibleSim itself (master 50829ea1).

Every module of 12 recorded configurations is taken as the mover; the listing rule must give the
exact set of ``target/final orientation`` entries of ``getAllMotions`` and the canMoveTo rule the
exact target set of ``canMoveTo``.
"""

import pytest

from catomnav.sim.lattice import Grid
from catomnav.sim.motion_rules import final_orientation_table, motion_rules
from catomnav.sim.world import Module, World

CASES = "testdata/visiblesim/one_step_cases.json"


def _world(case: dict) -> World:
    return World(Grid(tuple(case["gridSize"])), [Module(i + 1, tuple(b[:3]), b[3]) for i, b in enumerate(case["blocks"])])


def _cases(shared_json):
    return shared_json(CASES)["cases"]


@pytest.mark.parametrize("index", range(12))
def test_listing_rule_reproduces_visiblesim_get_all_motions_with_orientations(shared_json, index):
    case = _cases(shared_json)[index]
    world = _world(case)
    links = motion_rules().links
    for module in world:
        got = set()
        for motion in world.motions(module.id, "listing"):
            link = links[motion.link]
            code = final_orientation_table()[(module.orientation, link.mover_dir_to_pivot, link.pivot_to, link.face)]
            got.add("{},{},{}/{}".format(*motion.target, code))
        key = "{},{},{}".format(*module.cell)
        assert got == set(case["visiblesim_targets"][key]), f"{case['config']} mover {key}"


@pytest.mark.parametrize("index", range(12))
def test_canmoveto_rule_reproduces_visiblesim_can_move_to(shared_json, index):
    case = _cases(shared_json)[index]
    world = _world(case)
    for module in world:
        key = "{},{},{}".format(*module.cell)
        got = ["{},{},{}".format(*t) for t in world.targets(module.id, "canmoveto")]
        assert sorted(got) == sorted(case["visiblesim_canMoveTo"][key]), f"{case['config']} mover {key}"


def test_applying_a_listed_motion_sets_visiblesim_final_orientation(shared_json):
    case = _cases(shared_json)[6]  # random orientation codes
    world = _world(case)
    module = next(m for m in world if case["visiblesim_targets"]["{},{},{}".format(*m.cell)])
    key = "{},{},{}".format(*module.cell)
    motion = world.motions(module.id)[0]
    world.apply(motion)
    assert "{},{},{}/{}".format(*motion.target, world.module(module.id).orientation) in case["visiblesim_targets"][key]
