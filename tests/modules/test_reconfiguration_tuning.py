"""The reconfiguration's tuning: validated on creation, carried by the run's config down to the firmware and the search."""

from __future__ import annotations

import pytest

from catomnav.modules.reconfiguration import ReconfigurationTuning
from catomnav.planner.placement_search import SearchLimits
from catomnav.runners.reconfiguration import ReconfigureConfig, run_reconfiguration


def test_the_default_tuning_is_the_measured_one():
    tuning = ReconfigureConfig(scenario="move-one-step").tuning
    assert tuning == ReconfigurationTuning()
    assert (tuning.clear_distance, tuning.hold_from_exit, tuning.hold_from_mates) == (1.7, 2.5, 2.7)
    assert (tuning.in_flight, tuning.mover_memory, tuning.make_room_after) == (2, 40, 12)
    assert (tuning.yield_after, tuning.yield_pause, tuning.rl_slack, tuning.rl_extra, tuning.max_backoff) == (4, 6, 2, 4, 32)
    limits = tuning.search
    assert (limits.budget, limits.long_way, limits.max_bridges, limits.branching) == (60_000, 6, 3, 30)
    assert (limits.lookahead_budget, limits.lookahead_bridges) == (20_000, 2)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("clear_distance", 0.0),
        ("hold_from_mates", -1.0),
        ("in_flight", 0),
        ("yield_pause", -1),
        ("max_backoff", 0),
        ("rl_slack", 1.5),
        ("make_room_after", True),
    ],
)
def test_a_tuning_out_of_range_is_refused_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        ReconfigurationTuning(**{field: value})


@pytest.mark.parametrize(
    ("field", "value"),
    [("budget", 0), ("long_way", -1), ("max_bridges", 6), ("lookahead_bridges", 4), ("branching", 0)],
)
def test_search_limits_out_of_range_are_refused_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        SearchLimits(**{field: value})


def test_the_run_s_tuning_reaches_the_firmware_and_the_placement_search():
    def outcome(tuning: ReconfigurationTuning) -> tuple[int, int]:
        result = run_reconfiguration(ReconfigureConfig(scenario="tower-to-row", tuning=tuning))
        assert result.success
        return result.time_steps, result.motions

    assert outcome(ReconfigurationTuning()) == (140, 292)
    assert outcome(ReconfigurationTuning(clear_distance=2.5)) == (149, 292)  # followers set out later
    assert outcome(ReconfigurationTuning(search=SearchLimits(long_way=0))) == (144, 283)  # plans with more bridges
