"""The mobile Catom's navigation task: from a local view to the next motion, as ``NavigationEnv`` poses it.

The policy was trained in the environment, so the firmware puts the same question to it: the
believed motions of a :class:`~catomnav.sim.local_view.LocalView` built like ``view_in`` builds it,
turned into choices and an observation by the same :class:`~catomnav.sim.observation.Observer`
over the same :class:`~catomnav.sim.navigation_memory.NavigationMemory`. No messaging here: the
firmware builds the view from its neighbours' replies and carries the decision out.
"""

from __future__ import annotations

from collections.abc import Collection
from typing import Protocol

import numpy as np

from ..sim.lattice import Cell
from ..sim.local_view import BelievedMotion, LocalView
from ..sim.motion_rules import DEFAULT_RULE, motion_rules
from ..sim.navigation_memory import NavigationMemory
from ..sim.observation import ObservationLayout, Observer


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
    ) -> None:
        self.policy = policy
        self.allowed = allowed  # None: anywhere; else only motions into these cells are offered
        self.observer = Observer(policy.layout.name)
        self.rules = motion_rules(rule)
        self.memory = NavigationMemory(start, goal)
        self.max_steps = max_steps

    @property
    def outcome(self) -> str | None:
        """Why the episode is over (``goal``, ``step-limit``), or None while it goes on."""
        memory = self.memory
        if memory.cell == memory.goal:
            return "goal"
        if self.max_steps and memory.steps >= self.max_steps:
            return "step-limit"
        return None

    def decide(self, view: LocalView) -> BelievedMotion | None:
        """The motion the policy picks in ``view`` (of the Catom's current cell), or None when no choice is left."""
        believed = view.believed_motions(self.rules)
        if self.allowed is not None:
            believed = [m for m in believed if m.target in self.allowed]
        choices, obs = self.memory.question(self.observer, believed, self.observer.occupancy(view))
        if not choices.mask.any():
            return None
        target = choices.targets[self.policy.act(obs, choices.mask)]
        return next(m for m in believed if m.target == target)

    def moved(self, cell: Cell) -> None:
        self.memory.moved(cell)

    def refused(self, target: Cell) -> None:
        self.memory.refused(target)
