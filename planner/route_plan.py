"""A Catom's route plan, hop by hop, and its progress along it: what the firmware and the evaluation both follow.

The route planner (:class:`~catomnav.planner.mm_route.HopGraph`) turns a start and a goal into the
MMs to pass through. The plan handed to the Catom before the run is that route as hops: for each,
the MM it leads into and the cells to aim at there (the MM's entry cell first, then other cells of
that MM to try if a fault closes the entry; the final goal alone on the last hop), its planned length
in motions, and the scaffold's tiling (the seed cell of MM (0, 0, 0)), so that the Catom's own cell
tells it which MM it is in. :class:`RouteProgress` is the one definition of "which local goal now":
the hop is made as soon as the Catom stands in a cell of a later hop's MM (the furthest one counts),
never by reaching the final goal's MM (the episode ends at the goal itself).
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

    The local goals are the ``hops.local_goals`` of the route (the evaluation's), each hop but the
    last with up to ``alternatives`` other cells of its MM a lone Catom can stand in, nearest the
    entry cell first. Raises :class:`~catomnav.planner.mm_route.NoRouteError` when no route avoids ``closed``.
    """
    mms = hops.route(hops.mm_of(start), hops.mm_of(goal), closed=closed)
    cells = hops.local_goals(start, goal, closed=closed)
    if len(mms) == 1:
        return RoutePlan(mms[0], (Hop(mms[0], (goal,), 0),), hops.scaffold.tiling.first_seed)
    planned = []
    for k, (mm, cell) in enumerate(zip(mms[1:], cells, strict=True)):
        others = () if k == len(cells) - 1 else _other_cells(hops, mm, cell, alternatives)
        planned.append(Hop(mm, (cell, *others), hops.hops[mms[k]][mm]))
    return RoutePlan(mms[0], tuple(planned), hops.scaffold.tiling.first_seed)


def _other_cells(hops: HopGraph, mm: MMCoord, entry: Cell, count: int) -> tuple[Cell, ...]:
    """Up to ``count`` cells of ``mm``'s box, other than ``entry``, that the lone mover can be in: nearest ``entry`` first."""
    if count <= 0:
        return ()
    tiling = hops.scaffold.tiling
    box = [c for c in hops.graph.nodes if c != entry and tiling.coord_of(c) == mm]
    box.sort(key=lambda c: (sum((a - b) ** 2 for a, b in zip(c, entry, strict=True)), c))
    return tuple(box[:count])


class RouteProgress:
    """Where a Catom is along its plan: the hop it makes now, and which of that hop's cells it aims at."""

    def __init__(self, plan: RoutePlan) -> None:
        self.plan = plan
        self.tiling = Tiling(plan.first_seed)
        self.hop = 0
        self.choice = 0  # index into the hop's cells
        self.here: MMCoord = plan.origin  # the MM the current hop leaves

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

    def advance(self, cell: Cell) -> bool:
        """The Catom moved to ``cell``: whether that made a hop (towards the current or a later MM of the plan)."""
        mm = self.tiling.coord_of(cell)
        made = [k for k in range(self.hop, len(self.plan.hops) - 1) if self.plan.hops[k].mm == mm]
        if not made:
            return False
        self.here = mm
        self.hop = made[-1] + 1
        self.choice = 0
        return True

    def try_another(self) -> bool:
        """Aim at the hop's next cell; False when none is left (the hop is closed)."""
        if self.choice + 1 >= len(self.current.cells):
            return False
        self.choice += 1
        return True

    def replace(self, plan: RoutePlan) -> None:
        """Follow ``plan`` (a repair from where the Catom is) from its first hop."""
        self.plan = plan
        self.hop = 0
        self.choice = 0
        self.here = plan.origin
