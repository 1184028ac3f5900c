"""The face-centred cubic lattice of VisibleSim's 3D Catoms world.

Cells are integer triples ``(x, y, z)``: ``z`` indexes square layers stacked vertically and odd
layers are shifted by half a module in +x and +y. The integer offset of a neighbour therefore
depends on the parity of the cell's own layer, while its world vector does not; every table here
is indexed by that parity (``z & 1``, which is also right for negative ``z``).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass

Cell = tuple[int, int, int]

N_DIRECTIONS = 12
DIRECTION_NAMES: tuple[str, ...] = (
    "C0East",
    "C1North",
    "C2TopNE",
    "C3TopNW",
    "C4TopSW",
    "C5TopSE",
    "C6West",
    "C7South",
    "C8BottomSW",
    "C9BottomSE",
    "C10BottomNE",
    "C11BottomNW",
)

#: ``NEIGHBOUR_OFFSETS[parity][d]``: integer offset of the neighbour in direction ``d``.
NEIGHBOUR_OFFSETS: tuple[tuple[Cell, ...], tuple[Cell, ...]] = (
    (
        (1, 0, 0), (0, 1, 0), (0, 0, 1), (-1, 0, 1), (-1, -1, 1), (0, -1, 1),
        (-1, 0, 0), (0, -1, 0), (-1, -1, -1), (0, -1, -1), (0, 0, -1), (-1, 0, -1),
    ),
    (
        (1, 0, 0), (0, 1, 0), (1, 1, 1), (0, 1, 1), (0, 0, 1), (1, 0, 1),
        (-1, 0, 0), (0, -1, 0), (0, 0, -1), (1, 0, -1), (1, 1, -1), (0, 1, -1),
    ),
)  # fmt: skip

#: The 6 cells reached through a square face (distance sqrt 2); same offsets in both parities.
SECOND_RING_OFFSETS: tuple[Cell, ...] = ((-1, -1, 0), (-1, 1, 0), (1, -1, 0), (1, 1, 0), (0, 0, 2), (0, 0, -2))

_HALF_SQRT2 = math.sqrt(2.0) / 2.0

#: World vector of each direction in units of the block size (identical in both parities).
DIRECTION_VECTORS: tuple[tuple[float, float, float], ...] = (
    (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.5, 0.5, _HALF_SQRT2), (-0.5, 0.5, _HALF_SQRT2),
    (-0.5, -0.5, _HALF_SQRT2), (0.5, -0.5, _HALF_SQRT2), (-1.0, 0.0, 0.0), (0.0, -1.0, 0.0),
    (-0.5, -0.5, -_HALF_SQRT2), (0.5, -0.5, -_HALF_SQRT2), (0.5, 0.5, -_HALF_SQRT2), (-0.5, 0.5, -_HALF_SQRT2),
)  # fmt: skip

DEFAULT_BLOCK_SIZE = 10.0

_DIRECTION_OF_OFFSET: tuple[dict[Cell, int], dict[Cell, int]] = (
    {offset: d for d, offset in enumerate(NEIGHBOUR_OFFSETS[0])},
    {offset: d for d, offset in enumerate(NEIGHBOUR_OFFSETS[1])},
)


def parity(z: int) -> int:
    """Layer parity of a cell's ``z`` (0 even, 1 odd)."""
    return z & 1


def opposite(direction: int) -> int:
    return (direction + 6) % N_DIRECTIONS


def neighbour(cell: Cell, direction: int) -> Cell:
    dx, dy, dz = NEIGHBOUR_OFFSETS[cell[2] & 1][direction]
    return (cell[0] + dx, cell[1] + dy, cell[2] + dz)


def neighbours(cell: Cell) -> list[Cell]:
    """The 12 neighbours of ``cell`` in direction order 0..11."""
    x, y, z = cell
    return [(x + dx, y + dy, z + dz) for dx, dy, dz in NEIGHBOUR_OFFSETS[z & 1]]


def second_ring(cell: Cell) -> list[Cell]:
    x, y, z = cell
    return [(x + dx, y + dy, z + dz) for dx, dy, dz in SECOND_RING_OFFSETS]


def direction_to(a: Cell, b: Cell) -> int | None:
    """The direction ``d`` with ``neighbour(a, d) == b``, or None if the cells are not adjacent."""
    return _DIRECTION_OF_OFFSET[a[2] & 1].get((b[0] - a[0], b[1] - a[1], b[2] - a[2]))


def are_adjacent(a: Cell, b: Cell) -> bool:
    return direction_to(a, b) is not None


def world_position(cell: Cell, block_size: float = DEFAULT_BLOCK_SIZE) -> tuple[float, float, float]:
    """Centre of a cell in world units, VisibleSim's convention (odd layers shifted by +s/2)."""
    x, y, z = cell
    shift = 1.0 if z & 1 else 0.5
    return ((x + shift) * block_size, (y + shift) * block_size, (z + 0.5) * _HALF_SQRT2 * block_size)


def cell_at(position: tuple[float, float, float], block_size: float = DEFAULT_BLOCK_SIZE) -> Cell:
    """The cell whose centre is nearest to a world position on the lattice."""
    wx, wy, wz = position
    z = math.floor(wz / (_HALF_SQRT2 * block_size) - 0.5 + 0.05)
    shift = 1.0 if z & 1 else 0.5
    return (round(wx / block_size - shift), round(wy / block_size - shift), z)


@dataclass(frozen=True)
class Grid:
    """The bounded box of cells ``0 <= c < size`` that a VisibleSim world holds."""

    size: tuple[int, int, int]

    def __post_init__(self) -> None:
        if len(self.size) != 3 or any(int(s) != s or s <= 0 for s in self.size):
            raise ValueError(f"grid size must be three positive integers, got {self.size!r}")

    def contains(self, cell: Cell) -> bool:
        x, y, z = cell
        sx, sy, sz = self.size
        return 0 <= x < sx and 0 <= y < sy and 0 <= z < sz

    def cells(self) -> Iterator[Cell]:
        sx, sy, sz = self.size
        for z in range(sz):
            for y in range(sy):
                for x in range(sx):
                    yield (x, y, z)

    @property
    def n_cells(self) -> int:
        return self.size[0] * self.size[1] * self.size[2]


def connected_without(cell: Cell, occupied: Callable[[Cell], bool], escapes: Callable[[Cell], bool] | None = None) -> bool:
    """Whether the occupied neighbours of ``cell`` stay connected to each other through occupied cells but ``cell``.

    This is whether a module may leave ``cell`` without breaking the structure in two. One search
    grows from each neighbour in turn and searches that meet merge; a piece cut off is the first to
    run out of cells, so the answer usually costs a few cells, not the whole structure. With
    ``escapes``, the occupied cells it accepts are taken as connected to each other by the part of
    the structure not looked at (for a test confined to a window: the window's border).
    """
    starts = [n for n in neighbours(cell) if occupied(n)]
    if len(starts) <= 1:
        return True
    outside = len(starts)  # the group of everything beyond the border; it never runs out of cells
    group = {n: k for k, n in enumerate(starts)}
    root = list(range(len(starts) + 1))
    frontiers = [deque([n]) for n in starts]

    def find(k: int) -> int:
        while root[k] != k:
            root[k] = root[root[k]]
            k = root[k]
        return k

    alive = len(starts)  # groups not merged yet, the outside not counted until something joins it
    joined_outside = False

    def merge(a: int, b: int) -> None:
        nonlocal alive, joined_outside
        ra, rb = find(a), find(b)
        if ra == rb:
            return
        if rb == outside:
            ra, rb = rb, ra
        if ra == outside and not joined_outside:
            joined_outside = True  # the first group to reach the border becomes the outside group
        else:
            alive -= 1
        root[rb] = ra
        if ra != outside:
            frontiers[ra].extend(frontiers[rb])
        frontiers[rb].clear()

    if escapes is not None:
        for k, n in enumerate(starts):
            if escapes(n):
                merge(outside, k)
    while alive > 1:
        for k in range(len(starts)):
            if root[k] != k:
                continue
            if not frontiers[k]:
                return False
            here = frontiers[k].popleft()
            for n in neighbours(here):
                if n == cell or not occupied(n):
                    continue
                g = group.get(n)
                if g is None:
                    group[n] = k
                    frontiers[k].append(n)
                    if escapes is not None and escapes(n):
                        merge(outside, k)
                else:
                    merge(k, g)
                if alive <= 1:
                    return True
    return True
