"""What every Catom knows before the run: the plan, the tiling, the units and their Catoms, the keeper, the method.

The set-up is derived from the plan alone, so every Catom computes the same one. It also answers
what a segment of a unit's path is as a placement-search task (:meth:`ReconfigurationSetup.task`):
where its Catoms come from and go to, and the cells they may use.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

from ...planner.mm_graph import mm_neighbours
from ...planner.plan import MoveKind, ReconfigurationPlan, UnitMove
from ...planner.stream_task import StreamTask
from ...sim.lattice import Cell, Grid
from ...sim.motion_rules import DEFAULT_RULE
from ...sim.scaffold import MM_DIRECTIONS, MMCoord, Scaffold, Tiling
from .step import MAX_ROOMS, Segment, borrowed
from .tuning import DEFAULT_TUNING, ReconfigurationTuning

METHODS = ("rl", "astar")  # the ways a Catom walks a leg: the learned policy, or A*
BOX = (range(-1, 3), range(-1, 2), range(0, 4))  # the 48-cell box an MM owns, as offsets from its seed

_DIRECTION_NAMES = {d: name for name, d in MM_DIRECTIONS.items()}


def box_cells(tiling: Tiling, mm: MMCoord) -> frozenset[Cell]:
    """The cells whose box is ``mm``'s (what ``Tiling.coord_of`` maps to ``mm``)."""
    x, y, z = tiling.seed(mm)
    return frozenset((x + dx, y + dy, z + dz) for dx in BOX[0] for dy in BOX[1] for dz in BOX[2])


def direction_name(a: MMCoord, b: MMCoord) -> str:
    return _DIRECTION_NAMES[(b[0] - a[0], b[1] - a[1], b[2] - a[2])]


@dataclass(frozen=True)
class Unit:
    """One unit move and the Catoms that make it (``cells``: where they stand at the start, same order)."""

    move: UnitMove
    members: tuple[int, ...]
    cells: tuple[Cell, ...]

    @property
    def leader(self) -> int:
        return self.members[0]


@dataclass(frozen=True, eq=False)
class ReconfigurationSetup:
    """What every Catom knows before the run: the plan, the tiling, the units, the keeper, the method, the tuning."""

    plan: ReconfigurationPlan
    tiling: Tiling
    units: tuple[Unit, ...]
    keeper: int
    grid: Grid
    initial_cells: frozenset[Cell]  # the initial shape: every cell a Catom stands in at the start
    method: str = "astar"
    rule: str = DEFAULT_RULE
    tuning: ReconfigurationTuning = DEFAULT_TUNING
    _tasks: dict[tuple[int, Segment], StreamTask] = field(default_factory=dict, init=False, repr=False)
    _rooms: dict[tuple[int, int, int], tuple[MMCoord, ...]] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")

    @classmethod
    def of(
        cls,
        plan: ReconfigurationPlan,
        scaffold: Scaffold,
        dead: frozenset[int] = frozenset(),
        method: str = "astar",
        rule: str = DEFAULT_RULE,
        tuning: ReconfigurationTuning = DEFAULT_TUNING,
    ) -> ReconfigurationSetup:
        """The setup of ``plan`` on its initial ``scaffold`` (module ids as in ``scaffold.world()``)."""
        world = scaffold.world()
        carried = plan.catom_moves(scaffold)
        members: dict[int, list[int]] = defaultdict(list)
        for module, move in sorted(carried.items()):
            members[move].append(module)
        units = tuple(
            Unit(move, tuple(members[move.index]), tuple(world.cell_of(m) for m in members[move.index])) for move in plan.moves
        )
        owner = {c: coord for coord, mm in scaffold.meta_modules.items() for c in mm.cells}
        staying = sorted(m.id for m in world if m.id not in carried and m.id not in dead and owner[m.cell] in plan.target)
        keeper = staying[0] if staying else units[0].leader
        return cls(plan, scaffold.tiling, units, keeper, world.grid, frozenset(world.cells), method, rule, tuning)

    @cached_property
    def unit_of(self) -> dict[int, int]:
        """Catom id -> index of the unit move it belongs to."""
        return {m: u.move.index for u in self.units for m in u.members}

    def entry(self, path: tuple[MMCoord, ...], hop: int) -> Cell:
        """Where the unit's Catoms enter ``path[hop]`` (coming from ``path[hop - 1]``)."""
        return self.tiling.meta_module(path[hop]).entry_cell(direction_name(path[hop - 1], path[hop]))

    def task(self, index: int, segment: Segment) -> StreamTask:
        """``segment`` of unit ``index``'s path, ``path[a]`` into ``path[b]``, inside the boxes of the MMs between.

        From the source cells (``a == 0``), the filling cells of ``path[a]`` (``from_pore``: the unit
        gathered there) or the entry of ``path[a]``; to the entry of ``path[b]``, its filling cells
        (``to_pore``), or the target's frame (filling) cells when ``path[b]`` is the target. The boxes
        of the :meth:`rooms` it borrows (:func:`~.step.borrowed`) are part of the region too.
        """
        key = (index, segment)
        a, b = segment.a, segment.b
        found = self._tasks.get(key)
        if found is not None:
            return found
        unit = self.units[index]
        path, tiling = unit.move.path, self.tiling
        finals: tuple[Cell, ...] = ()
        if b == len(path) - 1:
            target = tiling.meta_module(path[-1], filled=unit.move.kind is MoveKind.FILL)
            finals = target.frame_cells if unit.move.kind is MoveKind.BUILD else target.filling_cells
        elif segment.placement.to_pore:
            finals = tiling.meta_module(path[b], filled=True).filling_cells
        sources = unit.cells if a == 0 else tiling.meta_module(path[a], filled=True).filling_cells if segment.from_pore else ()
        room = borrowed(segment.placement, self.rooms(index, a, b))
        found = self._tasks[key] = StreamTask(
            tiling.seed(path[a]),
            frozenset().union(*(box_cells(tiling, m) for m in (*path[a : b + 1], *room))),
            sources=sources,
            entry=None if sources else self.entry(path, a),
            exit=None if finals else self.entry(path, b),
            finals=finals,
            count=len(unit.members),
        )
        return found

    def rooms(self, index: int, a: int, b: int) -> tuple[MMCoord, ...]:
        """Free space next to the segment of unit ``index`` from ``path[a]`` to ``path[b]``, that it may borrow.

        At the border of the structure the boxes of the MMs a unit crosses can be too tight for a
        hop (the Catoms' way goes round the outside). These are the MMs next to the segment that
        no shape holds and no unit crosses: only a unit borrowing them goes there, under their light.
        """
        key = (index, a, b)
        found = self._rooms.get(key)
        if found is None:
            path = self.units[index].move.path
            near = {n for m in path[a : b + 1] for n in mm_neighbours(m)}
            found = self._rooms[key] = tuple(sorted(near - self._taken))[:MAX_ROOMS]
        return found

    @cached_property
    def _taken(self) -> frozenset[MMCoord]:
        """MMs a shape holds or a unit crosses: never a room."""
        plan = self.plan
        return frozenset(plan.initial) | frozenset(plan.target) | {m for move in plan.moves for m in move.path}

    @cached_property
    def box(self) -> tuple[Cell, Cell]:
        """The lowest and highest cells (inside the grid) of the boxes of every MM a unit may use: the shapes, the
        paths and the rooms next to them. No Catom of the plan stands elsewhere, nor does a search move one there."""
        mms = self._taken | {n for move in self.plan.moves for m in move.path for n in mm_neighbours(m)}
        cells = [*self.initial_cells, *(c for mm in mms for c in box_cells(self.tiling, mm))]
        top = tuple(s - 1 for s in self.grid.size)
        lo = tuple(max(0, min(c[k] for c in cells)) for k in range(3))
        hi = tuple(min(top[k], max(c[k] for c in cells)) for k in range(3))
        return lo, hi  # type: ignore[return-value]

    def n_hops(self, index: int) -> int:
        return len(self.units[index].move.path) - 1

    @cached_property
    def finals(self) -> tuple[frozenset[Cell], ...]:
        """The cells each unit ends in (a Catom there never moves again)."""
        return tuple(frozenset(self.task(u.move.index, Segment(0, self.n_hops(u.move.index))).finals) for u in self.units)

    def transient(self, cell_of: Callable[[int], Cell | None], index: int, held: set[MMCoord]) -> frozenset[Cell]:
        """Cells of other units' Catoms that may still move while unit ``index`` holds ``held``: not pivots for it.

        A Catom in its final cell stays; so does one in the frame of a source in or next to an MM
        the unit holds (the keeper lets no such source start emptying, see :class:`LightKeeper`).
        ``cell_of`` says where a Catom is believed to stand (None: not known).
        """
        out = []
        for unit in self.units:
            if unit.move.index == index:
                continue
            source = unit.move.source
            standing = source in held or any(n in held for n in mm_neighbours(source))
            finals = self.finals[unit.move.index]
            for member, start in zip(unit.members, unit.cells, strict=True):
                cell = cell_of(member)
                if cell is not None and cell not in finals and not (standing and cell == start):
                    out.append(cell)
        return frozenset(out)
