"""The navigation task's observation and action layouts, shared by the environment and the firmware.

Both build the policy's input from a :class:`~catomnav.sim.local_view.LocalView` with the same
:class:`Observer`, so a policy trained in the environment sees exactly what it will see inside a
Catom. Two layouts exist:

* ``local-v1`` (default): 18 fixed action slots, one per candidate direction (the 12 neighbour
  directions, then the 6 square-face directions), whose world meaning is the same in both layer
  parities. Observation keys: ``mask`` (believed feasible slots), ``goal`` (goal minus own centre,
  in block units), ``occupancy`` (known modules among the 54 cells within two lattice steps)
  and ``visited`` (how often the slot's target cell was visited earlier in the episode: 0, 1/3,
  2/3, or 1 for three visits or more; a count rather than a flag, so that a deterministic policy
  caught in a loop sees its observation change and can leave it).
* ``hop-v1``: ``local-v1`` plus ``planned``: for each slot, the change in motions to the goal on
  the structure as designed (:class:`~catomnav.sim.planned_distance.PlannedDistance`, part of the
  plan): -1 nearer, 0 as near, +1 further, 2 cut off (a cell the designed structure lets a lone
  Catom enter but not leave towards the goal: a trap); 0 for a masked slot. It shows the short way
  through the hop; faults, which the design does not know, show only through ``mask``.
* ``padded-v1`` (the paper's): actions index a list of 20 candidates; ``candidates`` holds the
  feasible target cells (absolute coordinates) padded with zeros, the last row holds the goal and
  is always masked; ``goal`` is the absolute goal cell.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .lattice import DIRECTION_VECTORS, SECOND_RING_OFFSETS, Cell, cell_at, world_position
from .local_view import BelievedMotion, LocalView

N_SLOTS = 18
PADDED_SLOTS = 20
VISIT_CAP = 3
CUT_OFF = 2.0  # the ``planned`` value of a slot whose target cell has no way to the goal on the designed structure


def _slot_vectors() -> tuple[tuple[float, float, float], ...]:
    ring = []
    for offset in SECOND_RING_OFFSETS:
        a, b = world_position((0, 0, 0), 1.0), world_position(offset, 1.0)
        ring.append((b[0] - a[0], b[1] - a[1], b[2] - a[2]))
    return (*DIRECTION_VECTORS, *ring)


SLOT_VECTORS = _slot_vectors()


def _offsets_of(vectors: Sequence[tuple[float, float, float]]) -> tuple[tuple[Cell, ...], tuple[Cell, ...]]:
    out = []
    for p in (0, 1):
        origin = (0, 0, p)
        ox, oy, oz = world_position(origin, 1.0)
        cells = [cell_at((ox + v[0], oy + v[1], oz + v[2]), 1.0) for v in vectors]
        out.append(tuple((c[0], c[1], c[2] - p) for c in cells))
    return out[0], out[1]


SLOT_OFFSETS = _offsets_of(SLOT_VECTORS)
_SLOT_OF_OFFSET = ({o: s for s, o in enumerate(SLOT_OFFSETS[0])}, {o: s for s, o in enumerate(SLOT_OFFSETS[1])})


def _two_hop_vectors() -> tuple[tuple[float, float, float], ...]:
    found = {}
    for a in DIRECTION_VECTORS:
        found[tuple(round(x, 6) for x in a)] = a
        for b in DIRECTION_VECTORS:
            v = (a[0] + b[0], a[1] + b[1], a[2] + b[2])
            key = tuple(round(x, 6) for x in v)
            if any(abs(x) > 1e-9 for x in v):
                found[key] = v
    return tuple(found[k] for k in sorted(found))


TWO_HOP_VECTORS = _two_hop_vectors()
TWO_HOP_OFFSETS = _offsets_of(TWO_HOP_VECTORS)


def slot_of(cell: Cell, target: Cell) -> int | None:
    """The action slot that moves from ``cell`` to ``target``, if it is a candidate."""
    return _SLOT_OF_OFFSET[cell[2] & 1].get((target[0] - cell[0], target[1] - cell[1], target[2] - cell[2]))


class LayoutMismatchError(ValueError):
    """A policy trained on one observation layout loaded for another."""


@dataclass(frozen=True)
class ObservationLayout:
    """Names and shapes of the observation keys (sorted, as SB3 flattens them) and the action count."""

    name: str
    keys: tuple[tuple[str, tuple[int, ...]], ...]
    n_actions: int

    @property
    def input_size(self) -> int:
        return sum(int(np.prod(shape)) for _, shape in self.keys)

    def describe(self) -> dict:
        return {"name": self.name, "keys": [[k, list(s)] for k, s in self.keys], "n_actions": self.n_actions}

    def check(self, other: dict) -> None:
        if other != self.describe():
            raise LayoutMismatchError(
                f"policy expects observation layout {other.get('name')!r} {other.get('keys')}, "
                f"but this environment produces {self.name!r} {self.describe()['keys']}"
            )


LAYOUTS: dict[str, ObservationLayout] = {
    "local-v1": ObservationLayout(
        "local-v1",
        (("goal", (3,)), ("mask", (N_SLOTS,)), ("occupancy", (len(TWO_HOP_VECTORS),)), ("visited", (N_SLOTS,))),
        N_SLOTS,
    ),
    "hop-v1": ObservationLayout(
        "hop-v1",
        (
            ("goal", (3,)),
            ("mask", (N_SLOTS,)),
            ("occupancy", (len(TWO_HOP_VECTORS),)),
            ("planned", (N_SLOTS,)),
            ("visited", (N_SLOTS,)),
        ),
        N_SLOTS,
    ),
    "padded-v1": ObservationLayout("padded-v1", (("candidates", (PADDED_SLOTS, 3)), ("goal", (3,))), PADDED_SLOTS),
}
DEFAULT_LAYOUT = "local-v1"


@dataclass(frozen=True)
class Choices:
    """The actions offered in one state: the target cell of each action, and which are valid."""

    targets: tuple[Cell | None, ...]
    mask: np.ndarray  # bool, one per action


class Observer:
    """Turns a local view plus the Catom's own memory into the policy's input and its action list."""

    def __init__(self, layout: str = DEFAULT_LAYOUT) -> None:
        if layout not in LAYOUTS:
            raise ValueError(f"unknown observation layout {layout!r}; known: {', '.join(LAYOUTS)}")
        self.layout = LAYOUTS[layout]

    def choices(self, cell: Cell, believed: Sequence[BelievedMotion], denied: Collection[Cell] = ()) -> Choices:
        """Actions for believed motions, without targets the world already denied from this cell."""
        slots: list[Cell | None] = [None] * N_SLOTS
        for m in believed:
            if m.target not in denied:
                slots[_SLOT_OF_OFFSET[cell[2] & 1][(m.target[0] - cell[0], m.target[1] - cell[1], m.target[2] - cell[2])]] = (
                    m.target
                )
        if self.layout.name == "padded-v1":  # the same targets in slot order, packed at the front
            packed = [t for t in slots if t is not None][: PADDED_SLOTS - 1]
            targets = (*packed, *([None] * (PADDED_SLOTS - len(packed))))
        else:
            targets = tuple(slots)
        return Choices(targets, np.array([t is not None for t in targets], dtype=bool))

    def occupancy(self, view: LocalView) -> np.ndarray:
        x, y, z = view.cell
        return np.array(
            [view.is_occupied((x + dx, y + dy, z + dz)) for dx, dy, dz in TWO_HOP_OFFSETS[z & 1]], dtype=np.float32
        )

    def observe(
        self,
        cell: Cell,
        goal: Cell,
        choices: Choices,
        occupancy: np.ndarray | None,
        visited: Mapping[Cell, int] | Collection[Cell] = (),
        planned: Callable[[Cell], int | None] | None = None,
    ) -> dict[str, np.ndarray]:
        """The policy input; ``visited`` counts visits per cell (a plain collection counts each once);
        ``planned`` (``hop-v1`` only, required there): a cell's motions to ``goal`` on the designed structure."""
        if self.layout.name == "padded-v1":
            candidates = np.zeros((PADDED_SLOTS, 3), dtype=np.float32)
            for k, t in enumerate(choices.targets):
                if t is not None:
                    candidates[k] = t
            candidates[-1] = goal
            return {"candidates": candidates, "goal": np.asarray(goal, dtype=np.float32)}
        here, there = world_position(cell, 1.0), world_position(goal, 1.0)
        rel = np.array([there[0] - here[0], there[1] - here[1], there[2] - here[2]], dtype=np.float32)
        counts = visited if isinstance(visited, Mapping) else dict.fromkeys(visited, 1)
        seen = np.zeros(N_SLOTS, dtype=np.float32)
        for k, t in enumerate(choices.targets):
            if t is not None and t in counts:
                seen[k] = min(counts[t], VISIT_CAP) / VISIT_CAP
        assert occupancy is not None
        obs = {"goal": rel, "mask": choices.mask.astype(np.float32), "occupancy": occupancy, "visited": seen}
        if self.layout.name == "hop-v1":
            if planned is None:
                raise ValueError("observation layout hop-v1 needs the planned distances of the structure as designed")
            obs["planned"] = planned_changes(cell, choices.targets, planned)
        return obs


def planned_changes(cell: Cell, targets: Sequence[Cell | None], planned: Callable[[Cell], int | None]) -> np.ndarray:
    """Per slot, the change in planned motions to the goal its motion makes, in -1..1, or ``CUT_OFF`` (0: masked, or
    ``cell`` itself cut off)."""
    out = np.zeros(len(targets), dtype=np.float32)
    here = planned(cell)
    if here is None:
        return out
    for k, t in enumerate(targets):
        if t is not None:
            there = planned(t)
            out[k] = CUT_OFF if there is None else float(np.clip(there - here, -1, 1))
    return out
