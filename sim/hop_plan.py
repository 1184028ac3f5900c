"""A route's plan inside one navigation: the local goal the Catom aims at, and when it moves on to the next.

The planner (``catomnav.planner.mm_route``) computes the plan before the run: local goals, one per
meta-module the route enters, the last being the goal. The Catom aims its question at the first
local goal still ahead and drops every local goal up to the latest one whose hop it has made (the
router says when: standing in that local goal's meta-module). A hop that takes more attempts than
the router's budget has met a fault that closes its local goal: the Catom aims at the router's
next other cell of the same meta-module, and once none is left gives the hop up and aims at the
local goal after it. The environment and the evaluation follow the plan with this one class, so a
policy is trained on the very hops it is evaluated on.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

from .lattice import Cell


class Router(Protocol):
    """A planner's route for one navigation: the local goals from ``start``, the last one being ``goal``."""

    name: str

    def __call__(self, start: Cell, goal: Cell) -> Sequence[Cell]: ...

    def arrived(self, cell: Cell, local_goal: Cell) -> bool:
        """Whether a Catom in ``cell`` has made the hop towards ``local_goal`` (not asked of the final goal)."""

    def hop_budget(self, cell: Cell, local_goal: Cell) -> int:
        """Attempts a hop from ``cell`` towards ``local_goal`` may take before the goal counts as closed."""

    def alternative_goals(self, local_goal: Cell, cell: Cell, after: Cell) -> Sequence[Cell]:
        """Other cells to aim at, best first, when a Catom in ``cell`` finds ``local_goal`` closed."""


class HopPlan:
    """The local goals still ahead of a Catom on its route; ``hops`` is how many the plan had, ``retries`` how many
    times a closed local goal was replaced by another cell."""

    def __init__(self, router: Router | None, start: Cell, goal: Cell) -> None:
        self.router = router
        self.ahead: list[Cell] = list(router(start, goal)) if router is not None else [goal]
        self.hops = len(self.ahead)
        self.retries = 0
        self._begin(start)

    @property
    def local_goal(self) -> Cell:
        return self.ahead[0]

    def _begin(self, cell: Cell) -> None:
        """A new hop (or a new local goal) from ``cell``: its attempt count and budget start over."""
        self._attempts = 0
        self._others: list[Cell] | None = None
        self._budget = self.router.hop_budget(cell, self.ahead[0]) if self.router is not None and len(self.ahead) > 1 else 0

    def advance(self, cell: Cell) -> bool:
        """The Catom moved to ``cell``: drop the hops it has made; whether the local goal changed."""
        if self.router is None:
            return False
        done = [k for k, hop in enumerate(self.ahead[:-1]) if self.router.arrived(cell, hop)]
        if done:
            del self.ahead[: done[-1] + 1]
            self._begin(cell)
        return bool(done)

    def attempted(self, cell: Cell) -> bool:
        """One more attempt of the hop, the Catom in ``cell``; past the budget, the next other cell (True if changed)."""
        if self.router is None or len(self.ahead) < 2:
            return False
        self._attempts += 1
        if self._attempts <= self._budget:
            return False
        others = self._others
        if others is None:
            others = list(self.router.alternative_goals(self.ahead[0], cell, self.ahead[1]))
        if others:
            self.ahead[0] = others.pop(0)
            self.retries += 1
            self._begin(cell)
            self._others = others
        else:
            del self.ahead[0]
            self._begin(cell)
        return True
