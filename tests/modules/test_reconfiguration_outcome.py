"""The outcome of the small built-in reconfigurations, pinned: a change of structure must not change behaviour.

Rounds, rotations, message counts and bytes, and units moved, with both methods, in memory with
seed 0, through the public run API. A change to these numbers is a change of the firmware's
behaviour (or of the messages' encoding), never of its layout.
"""

from __future__ import annotations

import pytest

from catomnav.runners.reconfiguration import ReconfigureConfig, run_reconfiguration

# (scenario, method): (rounds, motions, messages, module_to_module, bytes, units_moved)
OUTCOMES = {
    ("move-one-step", "astar"): (87, 171, 1768, 568, 49949, 1),
    ("move-one-step", "rl"): (85, 175, 1811, 586, 51055, 1),
    ("tower-to-row", "astar"): (140, 292, 2875, 913, 82517, 2),
    ("tower-to-row", "rl"): (149, 304, 3022, 970, 86635, 2),
    ("ltoc1", "astar"): (418, 1854, 20489, 7281, 726748, 6),
    ("ltoc1", "rl"): (432, 1880, 21256, 7738, 753943, 6),
}


@pytest.mark.parametrize(("scenario", "method"), list(OUTCOMES))
def test_a_built_in_reconfiguration_gives_its_pinned_rounds_motions_and_messages(scenario, method):
    result = run_reconfiguration(ReconfigureConfig(scenario=scenario, method=method))
    messages = result.to_json()["messages"]
    got = (
        result.time_steps,
        result.motions,
        messages["total"],
        messages["module_to_module"],
        messages["bytes"],
        result.units_moved,
    )
    assert result.success
    assert got == OUTCOMES[scenario, method]


def test_light_messages_for_no_unit_or_not_from_its_leader_are_dropped_and_the_run_goes_on():
    from catomnav.messaging import Level, LightRelease, LightRequest
    from catomnav.runners.reconfiguration import Reconfiguration

    run = Reconfiguration(ReconfigureConfig(scenario="move-one-step", method="astar"))
    forged = []

    def forge(rounds: int, moved: int, units: int) -> None:
        if forged:
            return
        keeper = next(c for c in run.catoms if c.keeper is not None)
        other = next(c for c in run.catoms if c.leader is None and c is not keeper)
        seed = run.scaffold.meta_modules[run.plan.moves[0].source].seed
        for msg in (
            LightRequest(Level.MM, 99, seed, **other.endpoint.envelope(keeper.node_id)),  # no such unit
            LightRelease(Level.MM, 0, seed, **other.endpoint.envelope(keeper.node_id)),  # not unit 0's leader
        ):
            other.endpoint.send(msg)
            forged.append(msg)

    result = run.run(progress=forge)
    assert len(forged) == 2
    assert result.success and result.to_json()["messages"]["dropped"] == {"contradicts": 2}
    assert (result.time_steps, result.motions) == OUTCOMES["move-one-step", "astar"][:2]
