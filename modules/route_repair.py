"""Hop-by-hop navigation in the firmware: the plan handed over before the run, and the route planner's role.

With ``--route mm`` the launcher hands the mobile Catom its :class:`~catomnav.planner.route_plan.RoutePlan`
before the run (as the reconfiguration hands its roles the max-flow plan), and one static Catom, the
route planner (the live Catom of lowest id other than the mover), holds the planner's model of the
structure: the :class:`~catomnav.planner.mm_route.HopGraph` of the scaffold as built, without its
faults, which nobody knows. The mover holds it too, as its plan's model: for each hop's budget and
the other cells of a box to try, the evaluation's rule (:class:`~catomnav.planner.route_plan.RouteProgress`).
When a fault closes a hop (its local goal and every other cell tried past their budget), the mover
sends the planner a ``HopClosed``; the planner adds that link to the ones it knows closed and answers
with a ``RouteUpdate``: a plan from the box the mover is in (which may lie beside the structure)
avoiding all of them, or none when no route is left. Both are counted module-to-module messages (one
each: the relaying through the structure between the two is not modelled, as for the traffic lights'
messages). A repeated ``HopClosed`` (its answer was lost) gets the same answer again.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from ..messaging import DropReason, HopClosed, RouteUpdate
from ..planner.mm_route import HopGraph, NoRouteError
from ..planner.route_plan import Hop, Link, RoutePlan, RouteSettings, plan_route
from ..sim.lattice import Cell
from ..sim.motion_graph import MotionGraph
from ..sim.scaffold import MMCoord
from ..sim.scenarios import get_scenario

if TYPE_CHECKING:
    from ..messaging import Endpoint


@dataclass(frozen=True)
class RouteSetup:
    """What a run with a route hands the Catoms before it starts: who moves, who plans, the mover's plan."""

    mover: int
    planner: int
    plan: RoutePlan
    settings: RouteSettings = RouteSettings()

    def to_json(self) -> dict[str, Any]:
        return {"mover": self.mover, "planner": self.planner, "plan": self.plan.to_json(), "settings": self.settings.to_json()}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RouteSetup:
        plan, settings = RoutePlan.from_json(data["plan"]), RouteSettings.from_json(data["settings"])
        return cls(int(data["mover"]), int(data["planner"]), plan, settings)


def plan_entries(plan: RoutePlan) -> tuple[tuple[MMCoord, Cell], ...]:
    """A plan's hops as ``RouteUpdate`` entries: one ``(mm, local goal)`` per hop."""
    return tuple((hop.mm, hop.cell) for hop in plan.hops)


def plan_of_entries(origin: MMCoord, entries: tuple[tuple[MMCoord, Cell], ...], first_seed: Cell) -> RoutePlan:
    """The inverse of :func:`plan_entries` (``ValueError`` if the entries make no plan)."""
    return RoutePlan(origin, tuple(Hop(mm, cell) for mm, cell in entries), first_seed)


@dataclass
class RoutePlanner:
    """The route planner's role on its Catom: the hop graph as built, the mover's goal, the hops reported closed."""

    endpoint: Endpoint
    hops: HopGraph
    setup: RouteSetup
    closed: set[Link] = field(default_factory=set)
    answered: dict[int, RouteUpdate] = field(default_factory=dict)  # by HopClosed seq, to answer a repeat alike
    followed: RoutePlan | None = None  # the plan the mover follows: the setup's, then the last one sent

    def start_in(self, here: MMCoord) -> Cell | None:
        """Where a repair from box ``here`` starts: the MM's entry cell, or for a box beside the structure (the
        planned corridor path may cut through the free space) the cell the plan followed aims at there."""
        if here in self.hops.hops:
            return self.hops.entry(here)
        plan = self.followed or self.setup.plan
        return next((hop.cell for hop in plan.hops if hop.mm == here), None)

    def on_hop_closed(self, msg: HopClosed, drop: Any) -> None:
        """Answer the mover with a route from ``msg.here`` avoiding every hop reported closed."""
        if msg.sender != self.setup.mover:
            drop(DropReason.CONTRADICTS)  # only the mover follows a plan of this planner
            return
        again = self.answered.get(msg.seq)
        if again is not None:
            drop(DropReason.DUPLICATE)
            self.endpoint.send(again)
            return
        start = self.start_in(msg.here)
        if start is None or msg.here == msg.into:
            drop(DropReason.CONTRADICTS)  # no such MM in the plan's model, nor a box of the plan followed
            return
        self.closed.add((msg.here, msg.into))
        try:
            plan = plan_route(self.hops, start, self.setup.plan.goal, closed=self.closed)
            entries = plan_entries(plan)
            self.followed = plan
        except NoRouteError:
            entries = ()
        reply = RouteUpdate(msg.seq, msg.here, entries, **self.endpoint.envelope(msg.sender))
        self.answered[msg.seq] = reply
        self.endpoint.send(reply)


@functools.cache
def hop_graph_of(scenario: str) -> HopGraph:
    """The hop graph of a built-in scenario's scaffold as built (no faults), for its mover: the route planner's model."""
    built = get_scenario(scenario)
    if built.scaffold is None:
        raise ValueError(f"--route mm needs a scenario made of meta-modules; {scenario} has none")
    return HopGraph.build(built.scaffold, MotionGraph(built.world(), built.mover))
