"""A Catom's route plan, hop by hop, and its progress along it: what the firmware follows.

The route planner (:class:`~catomnav.planner.mm_route.HopGraph`) turns a start and a goal into the
MMs to pass through. The plan handed to the Catom before the run is that route as hops: for each,
the box it leads into and the local goal there (``HopGraph.local_goals``: the corridor path's last
cell in that box; the final goal on the last hop), and the scaffold's tiling (the seed cell of MM
(0, 0, 0)), so that the Catom's own cell tells it which box it is in. :class:`RouteProgress` follows
a plan with the evaluation's own :class:`~catomnav.sim.hop_plan.HopPlan`, over the planner's model
of the structure as built (the hop graph, handed over with the plan; it knows no fault): the same
hops made, the same budget per hop and the same other cells of a box tried, best first, when a
fault closes its local goal. So without faults the firmware makes the hops ``evaluate --route mm``
makes, and with faults the same retries (``tests/modules/test_route_launch.py``); what only the
firmware adds is the repair once a hop has no cell left (``modules/route_repair.py``).
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass, replace
from typing import Any, ClassVar

from ..sim.hop_plan import HopPlan
from ..sim.lattice import Cell
from ..sim.scaffold import MMCoord
from .mm_route import HopGraph, RetryConfig

ROUTES = ("direct", "mm")  # towards the goal itself, or hop by hop along the planner's meta-module route
Link = tuple[MMCoord, MMCoord]  # a hop between two MMs, from the first into the second


@dataclass(frozen=True)
class Hop:
    """One hop of a plan: into box ``mm``, aiming at ``cell`` there (the final goal on the last hop)."""

    mm: MMCoord
    cell: Cell


@dataclass(frozen=True)
class RoutePlan:
    """The hops from ``origin`` (the box the plan starts in) to the goal, the last hop's cell; ``first_seed``
    places the tiling."""

    origin: MMCoord
    hops: tuple[Hop, ...]
    first_seed: Cell

    def __post_init__(self) -> None:
        if not self.hops:
            raise ValueError("a route plan needs at least one hop")

    @property
    def goal(self) -> Cell:
        return self.hops[-1].cell

    @property
    def local_goals(self) -> list[Cell]:
        return [hop.cell for hop in self.hops]

    @property
    def links(self) -> list[Link]:
        mms = [self.origin, *(hop.mm for hop in self.hops)]
        return list(zip(mms, mms[1:], strict=False))

    def to_json(self) -> dict[str, Any]:
        return {
            "origin": list(self.origin),
            "first_seed": list(self.first_seed),
            "hops": [{"mm": list(h.mm), "cell": list(h.cell)} for h in self.hops],
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RoutePlan:
        hops = tuple(Hop(_cell(h["mm"]), _cell(h["cell"])) for h in data["hops"])
        return cls(_cell(data["origin"]), hops, _cell(data["first_seed"]))


def _cell(value: Sequence[int]) -> Cell:
    x, y, z = (int(v) for v in value)
    return (x, y, z)


def plan_route(hops: HopGraph, start: Cell, goal: Cell, *, closed: Collection[Link] = ()) -> RoutePlan:
    """The plan from ``start`` to ``goal`` avoiding the ``closed`` links: the ``hops.local_goals`` of the route
    (the evaluation's, one per box the planned corridor path enters) and their boxes.

    Raises :class:`~catomnav.planner.mm_route.NoRouteError` when no route avoids ``closed``.
    """
    box = hops.scaffold.mm_of_cell
    cells = hops.local_goals(start, goal, closed)
    return RoutePlan(hops.mm_of(start), tuple(Hop(box(c), c) for c in cells), hops.scaffold.tiling.first_seed)


@dataclass(frozen=True)
class RouteSettings:
    """How hop by hop navigation gives up on a local goal (``retry``, the evaluation's rule: see
    :class:`~catomnav.planner.mm_route.RetryConfig`) and how many times a run may ask for a route repair
    once a hop has no cell left (``repairs``)."""

    retry: RetryConfig = RetryConfig()
    repairs: int = 8

    def __post_init__(self) -> None:
        if not 0 <= self.repairs <= 1000:
            raise ValueError(f"route repairs must be in 0..1000, got {self.repairs}")

    def to_json(self) -> dict[str, Any]:
        r = self.retry
        return {
            "budget_factor": r.budget_factor,
            "budget_extra": r.budget_extra,
            "alternatives": r.alternatives,
            "repairs": self.repairs,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RouteSettings:
        retry = RetryConfig(float(data["budget_factor"]), int(data["budget_extra"]), int(data["alternatives"]))
        return cls(retry, int(data["repairs"]))


@dataclass(frozen=True)
class PlannedRouter:
    """The :class:`~catomnav.sim.hop_plan.Router` of a plan handed over: its local goals, and the hop graph's rule
    for when a hop is made, its budget and the other cells of a box (the evaluation's router is the hop graph)."""

    hops: HopGraph
    plan: RoutePlan
    name: ClassVar[str] = "mm"

    def __call__(self, start: Cell, goal: Cell) -> list[Cell]:
        return self.plan.local_goals

    def arrived(self, cell: Cell, local_goal: Cell) -> bool:
        return self.hops.arrived(cell, local_goal)

    def hop_budget(self, cell: Cell, local_goal: Cell) -> int:
        return self.hops.hop_budget(cell, local_goal)

    def alternative_goals(self, local_goal: Cell, cell: Cell, after: Cell) -> list[Cell]:
        return self.hops.alternative_goals(local_goal, cell, after)


class RouteProgress:
    """Where a Catom is along its plan (a :class:`~catomnav.sim.hop_plan.HopPlan` of it): the local goal, the box
    it is in, and the hop it found closed.

    The caller tells it of every motion (:meth:`moved`) and every denied attempt (:meth:`refused`), as the
    environment tells its plan after every step; both say whether the local goal changed. When the plan
    gives a hop up (its local goal and every other cell tried past their budget), :attr:`closed` names it
    until the Catom follows a new plan (:meth:`follow`) or goes on without (:meth:`carry_on`, as the
    evaluation does: towards the next local goal).
    """

    def __init__(self, plan: RoutePlan, hops: HopGraph, start: Cell, settings: RouteSettings | None = None) -> None:
        self.settings = settings or RouteSettings()
        self.hops = hops if hops.retry == self.settings.retry else replace(hops, retry=self.settings.retry)
        self.plan = plan
        self.here: MMCoord = plan.origin  # the box the current hop leaves
        self.progress = HopPlan(PlannedRouter(self.hops, plan), start, plan.goal)
        self.closed: Link | None = None
        self._retries_before = 0  # made along the plans followed before this one

    def follow(self, plan: RoutePlan, cell: Cell) -> None:
        """Follow ``plan`` (a repair from where the Catom is, ``cell``) from its first hop."""
        self._retries_before += self.progress.retries
        self.plan, self.here, self.closed = plan, plan.origin, None
        self.progress = HopPlan(PlannedRouter(self.hops, plan), cell, plan.goal)

    @property
    def local_goal(self) -> Cell:
        return self.progress.local_goal

    @property
    def retries(self) -> int:
        """Local goals replaced by another cell of their box (over every plan followed, as the evaluation's
        ``hop_retries`` counts them)."""
        return self._retries_before + self.progress.retries

    @property
    def link(self) -> Link:
        """The hop it makes now, as a link between boxes."""
        return (self.here, self.hops.scaffold.mm_of_cell(self.local_goal))

    def advance(self, cell: Cell) -> bool:
        """The Catom moved to ``cell``: whether that made a hop (into this hop's box or a later one's)."""
        if not self.progress.advance(cell):
            return False
        self.here = self.hops.scaffold.mm_of_cell(cell)
        return True

    def moved(self, cell: Cell) -> bool:
        """The Catom moved to ``cell``: whether the local goal changed (a hop made, or one more attempt of the hop
        put it past its budget)."""
        return self.advance(cell) or self.refused(cell)

    def refused(self, cell: Cell) -> bool:
        """One more attempt from ``cell`` that made no hop: whether the local goal changed (another cell of the box,
        or, the hop given up, the next local goal: then :attr:`closed` names the hop)."""
        link, retries = self.link, self.progress.retries
        if not self.progress.attempted(cell):
            return False
        if self.progress.retries == retries:
            self.closed = link
        return True

    def carry_on(self) -> None:
        """Go on without a repair: towards the local goal after the hop given up."""
        self.closed = None
