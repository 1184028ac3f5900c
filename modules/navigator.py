"""The mobile Catom's navigation task: from a local view to the next motion, as ``NavigationEnv`` poses it.

The policy was trained in the environment, so the firmware puts the same question to it: the
believed motions of a :class:`~catomnav.sim.local_view.LocalView` built like ``view_in`` builds it,
turned into choices and an observation by the same :class:`~catomnav.sim.observation.Observer`
over the same :class:`~catomnav.sim.navigation_memory.NavigationMemory`. No messaging here: the
firmware builds the view from its neighbours' replies and carries the decision out.

With a route (a :class:`~catomnav.planner.route_plan.RouteProgress` over the plan handed over before
the run, and the hop graph of the structure as built that comes with it) the question is put towards
the current local goal instead of the goal, and the local goal moves on as the evaluation's
``run_episode`` moves it (the same ``HopPlan``, told of every attempt as the environment tells it):
when the Catom's own cell is in a later hop's box, or, past the hop's budget, to another cell of the
box. When the hop has none left, the navigator says which hop is closed (:attr:`Navigator.closed`)
and waits for a new plan (:meth:`Navigator.follow`) or goes on without (:meth:`Navigator.carry_on`).
A policy of layout ``hop-v1`` also reads the planned distances of the structure as designed
(``planned``, part of the plan), round the faults its views have shown.
"""

from __future__ import annotations

from collections.abc import Collection
from typing import Protocol

import numpy as np

from ..planner.mm_route import HopGraph
from ..planner.route_plan import Link, RoutePlan, RouteProgress, RouteSettings
from ..sim.lattice import Cell
from ..sim.local_view import BelievedMotion, LocalView
from ..sim.motion_rules import DEFAULT_RULE, motion_rules
from ..sim.navigation_memory import NavigationMemory
from ..sim.observation import ObservationLayout, Observer
from ..sim.planned_distance import PlannedDistance, sensed_faults


class Policy(Protocol):
    """What the navigator needs of a policy (``NumpyPolicy`` is one)."""

    layout: ObservationLayout

    def act(self, obs: dict[str, np.ndarray], mask: np.ndarray) -> int: ...


class Navigator:
    """One episode from ``start`` to ``goal`` with at most ``max_steps`` attempts (0: no limit)."""

    def __init__(
        self,
        policy: Policy,
        start: Cell,
        goal: Cell,
        max_steps: int,
        rule: str = DEFAULT_RULE,
        allowed: Collection[Cell] | None = None,
        route: RoutePlan | None = None,
        route_settings: RouteSettings | None = None,
        hops: HopGraph | None = None,
        planned: PlannedDistance | None = None,
    ) -> None:
        self.policy = policy
        self.allowed = allowed  # None: anywhere; else only motions into these cells are offered
        self.observer = Observer(policy.layout.name)
        self.rules = motion_rules(rule)
        self.goal = goal
        if route is not None and hops is None:
            raise ValueError("a route plan comes with the hop graph it was planned on")
        self.route = None if route is None or hops is None else RouteProgress(route, hops, start, route_settings)
        self.memory = NavigationMemory(start, goal if self.route is None else self.route.local_goal)
        self.max_steps = max_steps
        self.planned = planned  # the designed structure's distances, for a policy of layout hop-v1

    @property
    def outcome(self) -> str | None:
        """Why the episode is over (``goal``, ``step-limit``), or None while it goes on."""
        memory = self.memory
        if memory.cell == self.goal:
            return "goal"
        if self.max_steps and memory.steps >= self.max_steps:
            return "step-limit"
        return None

    def decide(self, view: LocalView) -> BelievedMotion | None:
        """The motion the policy picks in ``view`` (of the Catom's current cell), or None when no choice is left
        or the hop is closed (then :attr:`closed` names it)."""
        if self.route is not None and self.route.closed is not None:
            return None
        believed = view.believed_motions(self.rules)
        if self.allowed is not None:
            believed = [m for m in believed if m.target in self.allowed]
        sensed = sensed_faults(view) if self.planned is not None else frozenset()
        choices, obs = self.memory.question(self.observer, believed, self.observer.occupancy(view), self.planned, sensed)
        if not choices.mask.any():
            return None
        target = choices.targets[self.policy.act(obs, choices.mask)]
        return next(m for m in believed if m.target == target)

    @property
    def closed(self) -> Link | None:
        """The hop found closed (every cell tried), while it waits for a new plan."""
        return None if self.route is None else self.route.closed

    def follow(self, plan: RoutePlan) -> None:
        """Follow a new plan (the route planner's repair) from its first hop."""
        assert self.route is not None
        self.route.follow(plan, self.memory.cell)
        self.memory.goal = self.route.local_goal

    def carry_on(self) -> None:
        """Go on without a repair, towards the local goal after the closed hop (as the evaluation does)."""
        assert self.route is not None
        self.route.carry_on()

    def moved(self, cell: Cell) -> None:
        self.memory.moved(cell)
        if self.route is not None and self.route.moved(cell):
            self.memory.goal = self.route.local_goal

    def refused(self, target: Cell) -> None:
        self.memory.refused(target)
        if self.route is not None and self.route.refused(self.memory.cell):
            self.memory.goal = self.route.local_goal
