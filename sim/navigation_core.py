"""What the single- and the multi-agent navigation environments share, so that both pose the same task.

* :func:`cell_view` and :class:`ViewCache`: a Catom's local view (believed motions, occupancy input)
  in a cell. A view is a function of the cell, of the occupancy of the cells within two lattice steps
  (what the Catom and its neighbours sense) and of the faults there (:func:`local_faults`), so it is
  cached under these: in a static structure the cell alone decides; with other Catoms moving, their
  occupancy joins the key.
* :func:`navigation_observation_space` and :func:`action_index`: the policy's input space, and its actions checked.
* :class:`GoalDistances` and :func:`shaped_reward`: the shaped reward (docs/learning.md §1.4).
* :class:`TripLog` and its ``info``: the metrics every episode reports, per Catom.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces

from .faults import Fault, ResolvedFaults
from .lattice import Cell, Grid, neighbours
from .local_view import BelievedMotion, view_in
from .motion_graph import UNREACHABLE, MotionGraph
from .motion_rules import MotionRules
from .observation import CUT_OFF, LAYOUTS, Observer
from .planned_distance import SensedFault, sensed_faults


@dataclass(frozen=True)
class RewardConfig:
    """Constants of the shaped reward (docs/learning.md §1.4)."""

    step_penalty: float = 0.1  # c1
    revisit_penalty: float = 0.5  # c2
    goal_reward: float = 150.0  # R_goal


def shaped_reward(config: RewardConfig, before: int, after: int, revisit: bool, reached: bool) -> float:
    """``(d(s_prev) - d(s)) - c1 - c2 * [s visited before] + R_goal * [s = goal]``."""
    reward = (before - after) - config.step_penalty - config.revisit_penalty * revisit
    return float(reward + config.goal_reward if reached else reward)


def action_index(action: Any, n: int) -> int:
    """``action`` as an index into ``n`` actions; anything else (a float, an out-of-range number) is a ValueError."""
    try:
        index = int(action)
    except (TypeError, ValueError):
        raise ValueError(f"action must be an integer in 0..{n - 1}, got {action!r}") from None
    if not 0 <= index < n or index != action:
        raise ValueError(f"action must be an integer in 0..{n - 1}, got {action!r}")
    return index


def navigation_observation_space(layout: str, grid: Grid) -> spaces.Dict:
    """Float32 boxes of the layout's keys; bounds wide enough for any cell of ``grid``."""
    extent = float(max(grid.size))
    bounds = {"goal": (-2 * extent, 2 * extent), "candidates": (0, extent), "planned": (-1.0, CUT_OFF)}
    return spaces.Dict(
        {key: spaces.Box(*bounds.get(key, (0.0, 1.0)), shape, np.float32) for key, shape in LAYOUTS[layout].keys}
    )


@dataclass(frozen=True)
class CellView:
    """What a Catom in one cell believes it can do, and the occupancy part of its observation."""

    believed: tuple[BelievedMotion, ...]
    occupancy: np.ndarray
    sensed: frozenset[SensedFault] = frozenset()  # the faults the view shows (for the hop-v1 planned distances)


def local_faults(cell: Cell, resolved: ResolvedFaults) -> frozenset:
    """The faults within two lattice steps of ``cell``: the only ones its view can show."""
    if not resolved:
        return frozenset()
    around = neighbours(cell)
    near = set(around)
    for n in around:
        near.update(neighbours(n))
    keep = [("dead", c) for c in resolved.dead_cells if c in near]
    keep += [("broken", c, d) for c, d in resolved.broken if c in near]
    keep += [("faulty", c) for c in resolved.faulty_cells if c in near]
    return frozenset(keep)


class ViewCache:
    """Views by key (``get``, and ``put`` on a miss); the key must hold everything the view depends on.

    Bounded: when full it starts over, which costs a few recomputations, never a wrong view.
    """

    def __init__(self, limit: int = 200_000) -> None:
        self.limit = limit
        self._views: dict[Hashable, CellView] = {}

    def get(self, key: Hashable) -> CellView | None:
        return self._views.get(key)

    def put(self, key: Hashable, view: CellView) -> CellView:
        if len(self._views) >= self.limit:
            self._views.clear()
        self._views[key] = view
        return view


def cell_view(
    cell: Cell,
    grid: Grid,
    is_occupied: Callable[[Cell], bool],
    resolved: ResolvedFaults,
    rules: MotionRules,
    observer: Observer,
) -> CellView:
    """The view a Catom assembles from its neighbours' answers (``local_view``, as the firmware does)."""
    view = view_in(cell, grid, is_occupied, resolved)
    return CellView(tuple(view.believed_motions(rules)), observer.occupancy(view), sensed_faults(view))


@dataclass(frozen=True)
class GoalDistances:
    """Motions to one goal from every cell of a motion graph: the reward's oracle, never observed.

    A cell from which the goal cannot be reached counts as one motion further than the farthest
    reachable cell, so that entering it is penalised like any step away.
    """

    graph: MotionGraph
    table: np.ndarray
    far: int

    @classmethod
    def to(cls, graph: MotionGraph, goal: Cell, faults: Sequence[Fault]) -> GoalDistances:
        table = graph.distances_to(goal, faults)
        reachable = table[table != UNREACHABLE]
        return cls(graph, table, int(reachable.max()) + 1 if len(reachable) else 1)

    def __call__(self, cell: Cell) -> int:
        d = int(self.table[self.graph.index[cell]])
        return self.far if d == UNREACHABLE else d

    def exact(self, cell: Cell) -> int | None:
        d = int(self.table[self.graph.index[cell]])
        return None if d == UNREACHABLE else d


@dataclass
class TripLog:
    """The metrics of one Catom's episode that ``info`` reports (its memory proper lives elsewhere)."""

    goal: Cell
    path: list[Cell]
    astar_length: int | None
    motions: int = 0
    denials: int = 0

    def info(self, distance: int | None, steps: int, stuck: bool, invalid: bool, faults: Sequence[Fault]) -> dict[str, Any]:
        cell = self.path[-1]
        return {
            "distance": distance,
            "path": list(self.path),
            "success": cell == self.goal,
            "motions": self.motions,
            "steps": steps,
            "denied": self.denials,
            "stuck": stuck,
            "invalid_action": invalid,
            "goal": self.goal,
            "astar_length": self.astar_length,
            "unreachable": self.astar_length is None,
            "faults": list(faults),
        }
