"""A Catom's route plan, hop by hop, and its progress along it: what the firmware follows.

The route planner (:class:`~catomnav.planner.mm_route.HopGraph`) turns a start and a goal into the
MMs to pass through. The plan handed to the Catom before the run is that route as hops: for each,
the MM it leads into and the cells to aim at there (the MM's entry cell first, then other cells of
that MM to try if a fault closes the entry; the final goal alone on the last hop), its planned length
in motions, and the scaffold's tiling (the seed cell of MM (0, 0, 0)), so that the Catom's own cell
tells it which MM it is in. :class:`RouteProgress` says which local goal it aims at now: the hop is
made as soon as the Catom stands in a cell of a later hop's MM (the furthest one counts), never by
reaching the final goal's MM (the episode ends at the goal itself). Its local goals are
``HopGraph.local_goals`` and its hops are made where ``HopGraph.arrived`` says, so that without
faults the firmware makes the hops ``evaluate --route mm`` makes (``tests/modules/test_route_launch.py``).
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass
from typing import Any

from ..sim.lattice import Cell
from ..sim.scaffold import MMCoord, Tiling
from .mm_route import HopGraph

ROUTES = ("direct", "mm")  # towards the goal itself, or hop by hop along the planner's meta-module route
Link = tuple[MMCoord, MMCoord]  # a hop between two MMs, from the first into the second


@dataclass(frozen=True)
class Hop:
    """One hop of a plan: into ``mm``, aiming at ``cells`` in turn (the entry cell first), ``motions`` planned."""

    mm: MMCoord
    cells: tuple[Cell, ...]
    motions: int


@dataclass(frozen=True)
class RoutePlan:
    """The hops from ``origin`` (the MM the plan starts in) to the goal, the last hop's only cell; ``first_seed``
    places the tiling."""

    origin: MMCoord
    hops: tuple[Hop, ...]
    first_seed: Cell

    def __post_init__(self) -> None:
        if not self.hops or len(self.hops[-1].cells) != 1 or any(not hop.cells for hop in self.hops):
            raise ValueError("a route plan needs at least one hop, each with a cell to aim at, the last with the goal alone")

    @property
    def goal(self) -> Cell:
        return self.hops[-1].cells[0]

    @property
    def links(self) -> list[Link]:
        mms = [self.origin, *(hop.mm for hop in self.hops)]
        return list(zip(mms, mms[1:], strict=False))

    def to_json(self) -> dict[str, Any]:
        return {
            "origin": list(self.origin),
            "first_seed": list(self.first_seed),
            "hops": [{"mm": list(h.mm), "cells": [list(c) for c in h.cells], "motions": h.motions} for h in self.hops],
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RoutePlan:
        hops = tuple(Hop(_cell(h["mm"]), tuple(_cell(c) for c in h["cells"]), int(h["motions"])) for h in data["hops"])
        return cls(_cell(data["origin"]), hops, _cell(data["first_seed"]))


def _cell(value: Sequence[int]) -> Cell:
    x, y, z = (int(v) for v in value)
    return (x, y, z)


def plan_route(hops: HopGraph, start: Cell, goal: Cell, *, closed: Collection[Link] = (), alternatives: int = 2) -> RoutePlan:
    """The plan from ``start`` to ``goal`` avoiding the ``closed`` links (a repair starts at the entry cell of its MM).

    The local goals are the ``hops.local_goals`` of the route (the evaluation's: one per MM box the
    planned corridor path enters), each hop's motions its stretch of that path, each hop but the
    last with up to ``alternatives`` other cells of its MM a lone Catom can stand in, nearest the
    local goal first. Raises :class:`~catomnav.planner.mm_route.NoRouteError` when no route avoids ``closed``.
    """
    path = hops.planned_path(start, goal, closed)
    cells = hops.local_goals(start, goal, closed)
    box = hops.scaffold.mm_of_cell
    origin = hops.mm_of(start)
    if cells == [goal] and box(goal) == box(start):
        return RoutePlan(origin, (Hop(box(goal), (goal,), len(path) - 1),), hops.scaffold.tiling.first_seed)
    planned, before = [], 0
    for k, cell in enumerate(cells):
        at = path.index(cell)  # a shortest path visits a cell once
        others = () if k == len(cells) - 1 else _other_cells(hops, box(cell), cell, alternatives)
        planned.append(Hop(box(cell), (cell, *others), at - before))
        before = at
    return RoutePlan(origin, tuple(planned), hops.scaffold.tiling.first_seed)


def _other_cells(hops: HopGraph, mm: MMCoord, entry: Cell, count: int) -> tuple[Cell, ...]:
    """Up to ``count`` cells of ``mm``'s box, other than ``entry``, that the lone mover can be in: nearest ``entry`` first."""
    if count <= 0:
        return ()
    tiling = hops.scaffold.tiling
    box = [c for c in hops.graph.nodes if c != entry and tiling.coord_of(c) == mm]
    box.sort(key=lambda c: (sum((a - b) ** 2 for a, b in zip(c, entry, strict=True)), c))
    return tuple(box[:count])


@dataclass(frozen=True)
class RouteSettings:
    """How hop by hop navigation gives up on a local goal, and what the plan offers instead.

    A local goal not reached within ``patience_slack + patience_per_motion * m`` motion attempts
    (``m``: the hop's planned motions) counts as closed: the mover aims at the hop's next cell, of
    which the planner gives up to ``alternatives`` besides the entry cell; once they are all tried
    it reports the hop closed to the route planner (``repairs`` times at most in one run).
    """

    alternatives: int = 2
    patience_slack: int = 8  # motion attempts
    patience_per_motion: float = 3.0  # motion attempts per planned motion of the hop
    repairs: int = 8

    def __post_init__(self) -> None:
        if not 0 <= self.alternatives <= 16:
            raise ValueError(f"route alternatives must be in 0..16, got {self.alternatives}")
        if not 1 <= self.patience_slack <= 1000:
            raise ValueError(f"route patience slack must be in 1..1000 motion attempts, got {self.patience_slack}")
        if not 0.0 <= self.patience_per_motion <= 100.0:
            raise ValueError(f"route patience per motion must be in 0..100 attempts, got {self.patience_per_motion}")
        if not 0 <= self.repairs <= 1000:
            raise ValueError(f"route repairs must be in 0..1000, got {self.repairs}")

    def patience(self, hop: Hop) -> int:
        """Motion attempts allowed towards one local goal of ``hop``."""
        return self.patience_slack + int(self.patience_per_motion * hop.motions)


class RouteProgress:
    """Where a Catom is along its plan: the hop it makes now, which of that hop's cells it aims at, since when.

    The caller tells it of every motion (:meth:`moved`) and, before every decision, how many motion
    attempts the Catom has made (:meth:`patient`); both say whether the local goal changed. When the
    hop has no cell left to try, :attr:`closed` names it until a new plan is followed (:meth:`follow`).
    """

    def __init__(self, plan: RoutePlan, settings: RouteSettings | None = None) -> None:
        self.plan = plan
        self.settings = settings or RouteSettings()
        self.tiling = Tiling(plan.first_seed)
        self.hop = 0
        self.choice = 0  # index into the hop's cells
        self.here: MMCoord = plan.origin  # the MM the current hop leaves
        self.since = 0  # motion attempts made when the current local goal was set
        self.closed: Link | None = None

    @property
    def current(self) -> Hop:
        return self.plan.hops[self.hop]

    @property
    def local_goal(self) -> Cell:
        return self.current.cells[self.choice]

    @property
    def link(self) -> Link:
        """The hop it makes now, as a link between MMs."""
        return (self.here, self.current.mm)

    def moved(self, cell: Cell, steps: int) -> bool:
        """The Catom moved to ``cell`` (after ``steps`` attempts): whether that made a hop (towards the current MM
        of the plan or a later one), and so changed the local goal."""
        mm = self.tiling.coord_of(cell)
        made = [k for k in range(self.hop, len(self.plan.hops) - 1) if self.plan.hops[k].mm == mm]
        if not made:
            return False
        self.here, self.hop, self.choice, self.since = mm, made[-1] + 1, 0, steps
        return True

    def patient(self, steps: int) -> bool:
        """Whether, at ``steps`` attempts, the Catom still has a local goal: the current one, or the hop's next cell
        once the current one has outlived its patience. False when the hop has none left: :attr:`closed`. Within
        one MM (start and goal in the same one) there is no hop to close: it goes on until the step limit."""
        if self.here == self.current.mm:
            return True
        while steps - self.since >= self.settings.patience(self.current):
            if self.choice + 1 >= len(self.current.cells):
                self.closed = self.link
                return False
            self.choice, self.since = self.choice + 1, steps
        return True

    def follow(self, plan: RoutePlan, steps: int) -> None:
        """Follow ``plan`` (a repair from where the Catom is) from its first hop."""
        self.plan, self.hop, self.choice, self.here, self.since, self.closed = plan, 0, 0, plan.origin, steps, None
