"""``RouteProgress``: which local goal a Catom aims at along its plan, and when a hop counts as closed."""

from __future__ import annotations

from catomnav.planner.route_plan import Hop, RoutePlan, RouteProgress, RouteSettings
from catomnav.sim.scaffold import Tiling

SEED = (5, 6, 4)
TILING = Tiling(SEED)


def cell_in(mm: tuple[int, int, int]) -> tuple[int, int, int]:
    cell = TILING.seed(mm)
    assert TILING.coord_of(cell) == mm
    return cell


def plan() -> RoutePlan:
    b, c, d = (1, 0, 0), (2, 0, 0), (3, 0, 0)
    hops = (Hop(b, (cell_in(b), (99, 0, 0), (98, 0, 0)), 4), Hop(c, (cell_in(c),), 2), Hop(d, ((50, 50, 50),), 3))
    return RoutePlan((0, 0, 0), hops, SEED)


def test_a_hop_is_made_in_any_cell_of_a_later_mm_and_the_furthest_counts() -> None:
    progress = RouteProgress(plan())
    assert progress.local_goal == cell_in((1, 0, 0)) and progress.link == ((0, 0, 0), (1, 0, 0))
    assert not progress.moved(cell_in((0, 0, 0)), 1)
    assert progress.moved(cell_in((2, 0, 0)), 2)  # skipped (1, 0, 0): on to the last hop at once
    assert progress.local_goal == (50, 50, 50) and progress.link == ((2, 0, 0), (3, 0, 0))
    assert not progress.moved(cell_in((3, 0, 0)), 3), "the final goal's MM is not a hop made: the goal is"


def test_a_local_goal_past_its_patience_gives_way_to_the_hops_next_cell_then_the_hop_is_closed() -> None:
    progress = RouteProgress(plan(), RouteSettings(patience_slack=2, patience_per_motion=0.5))  # 4 attempts a cell
    assert progress.patient(3) and progress.local_goal == cell_in((1, 0, 0))
    assert progress.patient(4) and progress.local_goal == (99, 0, 0)
    assert progress.patient(8) and progress.local_goal == (98, 0, 0)
    assert not progress.patient(12) and progress.closed == ((0, 0, 0), (1, 0, 0))
    progress.follow(RoutePlan((0, 0, 0), (Hop((0, 1, 0), ((1, 1, 1),), 1), Hop((3, 0, 0), ((50, 50, 50),), 1)), SEED), 12)
    assert progress.closed is None and progress.local_goal == (1, 1, 1) and progress.patient(13)


def test_within_one_mm_there_is_no_hop_to_close() -> None:
    progress = RouteProgress(RoutePlan((1, 0, 0), (Hop((1, 0, 0), ((7, 7, 7),), 0),), SEED), RouteSettings(patience_slack=1))
    assert progress.patient(1000) and progress.closed is None
