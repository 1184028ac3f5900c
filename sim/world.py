"""The world: 3D Catoms on a bounded FCC grid, with faults, and the motions they allow.

Occupancy is kept twice: a dict from cell to module id (for the API) and a padded dense array of
cell states (for the motion rules, which read a fixed set of cells around a mover; see
:mod:`catomnav.sim.motion_rules`). The padding is wide enough that every cell a rule reads from a
mover inside the grid (or inside the array's box) has an entry, marked ``OUTSIDE`` beyond the grid's border.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace

import numpy as np

from .faults import NO_FAULTS, Fault, ResolvedFaults, resolve
from .lattice import Cell, Grid
from .motion_rules import DEFAULT_RULE, EMPTY, OCCUPIED, OUTSIDE, MotionRules, final_orientation_table, motion_rules

PAD = 3  # a rule reads at most 3 layers (and 2 columns) away from the mover


class WorldError(ValueError):
    """A world that cannot exist: a module off the grid, two modules in one cell, an unknown id."""


class InvalidMotionError(ValueError):
    """A motion that the rules do not allow in the current world."""


@dataclass
class Module:
    """One 3D Catom: its id, cell, orientation code (0..23) and what a config file says of it."""

    id: int
    cell: Cell
    orientation: int = 0
    color: tuple[int, int, int] | None = None
    attributes: dict[str, str] = field(default_factory=dict)  # other config.xml attributes, e.g. isfree

    def __post_init__(self) -> None:
        self.cell = tuple(int(c) for c in self.cell)  # type: ignore[assignment]
        if not 0 <= self.orientation < 24:
            raise WorldError(f"module {self.id}: orientation code must be in 0..23, got {self.orientation}")


@dataclass(frozen=True)
class Motion:
    """One rotation of ``module`` from ``source`` to ``target`` around the module in ``pivot``."""

    module: int
    source: Cell
    pivot: Cell
    target: Cell
    link: int  # index into motion_rules.motion_links()


class StateArray:
    """Padded dense cell states of a grid, or of a box of it, addressed by flat index (what the rules read).

    Without ``box`` the array covers the whole grid; with ``box`` (its lowest and highest cells,
    inclusive) only that box, both padded by ``PAD`` cells on every side. Every reader indexes
    through :meth:`index`, so a box only moves the origin. A cell of the grid beyond the array
    reads as ``EMPTY`` (:meth:`get`), as nothing can have been written there.
    """

    def __init__(self, grid: Grid, box: tuple[Cell, Cell] | None = None) -> None:
        lo, hi = ((0, 0, 0), tuple(s - 1 for s in grid.size)) if box is None else box
        self.grid = grid
        self.origin: Cell = (lo[0] - PAD, lo[1] - PAD, lo[2] - PAD)
        self.shape = tuple(h - o + 1 + PAD for h, o in zip(hi, self.origin, strict=True))
        states = np.full(self.shape, OUTSIDE, dtype=np.uint8)
        inner = tuple(slice(max(0, -o), min(s, g - o)) for o, s, g in zip(self.origin, self.shape, grid.size, strict=True))
        states[inner] = EMPTY
        self.flat = states.reshape(-1)
        self._strides = (self.shape[1] * self.shape[2], self.shape[2], 1)
        self._base = -(self.origin[0] * self._strides[0] + self.origin[1] * self._strides[1] + self.origin[2])
        self._offsets: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    @property
    def layout(self) -> tuple[tuple[int, ...], Cell]:
        """Shape and origin: arrays of one layout give every cell the same flat index (what index caches key on)."""
        return self.shape, self.origin

    def index(self, cell: Cell) -> int:
        a, b, _ = self._strides
        return cell[0] * a + cell[1] * b + cell[2] + self._base

    def holds(self, cell: Cell) -> bool:
        """Whether ``cell`` has an entry (inside the box or its padding)."""
        (x, y, z), (ox, oy, oz), (sx, sy, sz) = cell, self.origin, self.shape
        return 0 <= x - ox < sx and 0 <= y - oy < sy and 0 <= z - oz < sz

    def covers(self, cell: Cell) -> bool:
        """Whether every cell the rules read from a mover in ``cell`` has an entry (``cell`` inside the box)."""
        (x, y, z), (ox, oy, oz), (sx, sy, sz) = cell, self.origin, self.shape
        return PAD <= x - ox < sx - PAD and PAD <= y - oy < sy - PAD and PAD <= z - oz < sz - PAD

    def in_grid(self, cells: Iterable[Cell], movers: bool = True) -> list[Cell]:
        """The cells of ``cells`` in the grid; each must be inside the box if a search may move a Catom
        there (``movers``), else have an entry (a cell the rules read)."""
        found = [c for c in cells if self.grid.contains(c)]
        inside = self.covers if movers else self.holds
        for c in found:
            if not inside(c):
                raise IndexError(f"cell {c} is outside the state array's box (origin {self.origin}, shape {self.shape})")
        return found

    def _checked(self, cell: Cell) -> int:
        if not self.holds(cell):
            raise IndexError(f"cell {cell} is outside the state array's box (origin {self.origin}, shape {self.shape})")
        return self.index(cell)

    def set(self, cell: Cell, state: int) -> None:
        self.flat[self._checked(cell)] = state

    def get(self, cell: Cell) -> int:
        if not self.holds(cell):
            return EMPTY if self.grid.contains(cell) else OUTSIDE
        return int(self.flat[self.index(cell)])

    @contextmanager
    def reading(self, occupied: Iterable[Cell] = (), empty: Iterable[Cell] = ()) -> Iterator[None]:
        """For a while, the empty ones of ``occupied`` read as occupied and the occupied ones of ``empty`` as empty.

        What a search asks "what if" on (a Catom gone from its cell, cells about to be filled); the
        states are as they were afterwards.
        """
        filled = [i for i in map(self._checked, occupied) if self.flat[i] == EMPTY]
        cleared = [i for i in map(self._checked, empty) if self.flat[i] == OCCUPIED]
        for i in filled:
            self.flat[i] = OCCUPIED
        for i in cleared:
            self.flat[i] = EMPTY
        try:
            yield
        finally:
            for i in filled:
                self.flat[i] = EMPTY
            for i in cleared:
                self.flat[i] = OCCUPIED

    def neighbourhood(self, rules: MotionRules, cell: Cell) -> bytes:
        """The states of the cells ``rules`` reads around ``cell``, as the rules' cache key."""
        offsets = self._offsets.get(rules.variant.name)
        if offsets is None:
            a, b, _ = self._strides
            offsets = tuple(np.array([dx * a + dy * b + dz for dx, dy, dz in rules.offsets(p)], dtype=np.intp) for p in (0, 1))
            self._offsets[rules.variant.name] = offsets
        return self.flat[offsets[cell[2] & 1] + self.index(cell)].tobytes()

    def copy(self) -> StateArray:
        other = object.__new__(StateArray)
        other.__dict__.update(self.__dict__)
        other.flat = self.flat.copy()
        other._offsets = self._offsets
        return other


def feasible_motions(
    states: StateArray,
    rules: MotionRules,
    module: int,
    cell: Cell,
    faults: ResolvedFaults,
) -> list[Motion]:
    """Motions of a mover in ``cell`` over ``states``, with ``faults`` applied to the pivots."""
    p = cell[2] & 1
    found = []
    pivots, targets = rules.pivot_offsets[p], rules.target_offsets[p]
    links = rules.links
    x, y, z = cell
    for k in rules.feasible_links(p, states.neighbourhood(rules, cell)):
        po, to = pivots[k], targets[k]
        pivot = (x + po[0], y + po[1], z + po[2])
        target = (x + to[0], y + to[1], z + to[2])
        if faults and not faults.allows(pivot, links[k].pivot_from, links[k].pivot_to, cell, target):
            continue
        found.append(Motion(module, cell, pivot, target, k))
    return found


class World:
    """Modules on a grid, the faults that affect them, and the one-step motions they allow."""

    def __init__(self, grid: Grid | tuple[int, int, int], modules: Iterable[Module] = (), faults: Iterable[Fault] = ()):
        self.grid = grid if isinstance(grid, Grid) else Grid(tuple(grid))  # type: ignore[arg-type]
        self._modules: dict[int, Module] = {}
        self._at: dict[Cell, int] = {}
        self.states = StateArray(self.grid)
        for module in modules:
            self.add(module)
        self._faults: tuple[Fault, ...] = ()
        self._resolved = NO_FAULTS
        self.set_faults(faults)

    # --- modules -------------------------------------------------------------------------
    def add(self, module: Module) -> None:
        if module.id in self._modules:
            raise WorldError(f"two modules have id {module.id}")
        if not self.grid.contains(module.cell):
            raise WorldError(
                "cell {},{},{} of module {} is outside the grid {}x{}x{}".format(*module.cell, module.id, *self.grid.size)
            )
        if module.cell in self._at:
            raise WorldError(
                "two modules in cell {},{},{} (ids {} and {})".format(*module.cell, self._at[module.cell], module.id)
            )
        self._modules[module.id] = module
        self._at[module.cell] = module.id
        self.states.set(module.cell, OCCUPIED)

    def remove(self, module_id: int) -> Module:
        module = self.module(module_id)
        del self._modules[module_id]
        del self._at[module.cell]
        self.states.set(module.cell, EMPTY)
        self._resolve_faults()
        return module

    def module(self, module_id: int) -> Module:
        try:
            return self._modules[module_id]
        except KeyError:
            raise WorldError(f"no module with id {module_id}") from None

    def module_at(self, cell: Cell) -> int | None:
        return self._at.get(cell)

    def is_occupied(self, cell: Cell) -> bool:
        return cell in self._at

    def cell_of(self, module_id: int) -> Cell:
        return self.module(module_id).cell

    @property
    def modules(self) -> list[Module]:
        return list(self._modules.values())

    @property
    def ids(self) -> list[int]:
        return list(self._modules)

    @property
    def cells(self) -> list[Cell]:
        return list(self._at)

    def __len__(self) -> int:
        return len(self._modules)

    def __iter__(self) -> Iterator[Module]:
        return iter(self._modules.values())

    def copy(self) -> World:
        other = object.__new__(World)
        other.grid = self.grid
        other._modules = {i: replace(m, attributes=dict(m.attributes)) for i, m in self._modules.items()}
        other._at = dict(self._at)
        other.states = self.states.copy()
        other._faults = self._faults
        other._resolved = self._resolved
        return other

    # --- faults --------------------------------------------------------------------------
    @property
    def faults(self) -> tuple[Fault, ...]:
        return self._faults

    def set_faults(self, faults: Iterable[Fault]) -> None:
        self._faults = tuple(dict.fromkeys(faults))
        self._resolve_faults()

    def add_fault(self, fault: Fault) -> None:
        self.set_faults((*self._faults, fault))

    @property
    def resolved_faults(self) -> ResolvedFaults:
        return self._resolved

    def _resolve_faults(self) -> None:
        self._resolved = resolve(self._faults, {i: m.cell for i, m in self._modules.items()}) if self._faults else NO_FAULTS

    # --- motions -------------------------------------------------------------------------
    def motions(self, module_id: int, rule: str = DEFAULT_RULE) -> list[Motion]:
        """Every (pivot, link) motion of one module, all others static (one entry per link)."""
        rules = motion_rules(rule)
        if rules.variant.start_rule:
            rules = motion_rules(rules.variant.start_rule)
        return feasible_motions(self.states, rules, module_id, self.cell_of(module_id), self._resolved)

    def targets(self, module_id: int, rule: str = DEFAULT_RULE) -> list[Cell]:
        """The sorted distinct target cells of one module's motions."""
        return sorted({m.target for m in self.motions(module_id, rule)})

    def all_motions(self, rule: str = DEFAULT_RULE) -> dict[int, list[Motion]]:
        """Every module's one-step motions, the others static (what VisibleSim lists module by module)."""
        return {i: self.motions(i, rule) for i in self._modules}

    def find_motion(self, module_id: int, target: Cell, rule: str = DEFAULT_RULE) -> Motion:
        """The first motion (VisibleSim's order: pivot search, hexa before octa) to ``target``."""
        for motion in self.motions(module_id, rule):
            if motion.target == target:
                return motion
        src = self.cell_of(module_id)
        raise InvalidMotionError(
            "module {} cannot move from {},{},{} to {},{},{} under rule {}".format(module_id, *src, *target, rule)
        )

    def apply(self, motion: Motion) -> None:
        """Carry out a motion found by :meth:`motions` or :meth:`find_motion` in this state."""
        module = self.module(motion.module)
        if module.cell != motion.source:
            raise InvalidMotionError(f"module {motion.module} is not in the motion's source cell")
        if motion.target in self._at or not self.grid.contains(motion.target):
            raise InvalidMotionError("the motion's target cell {},{},{} is not free".format(*motion.target))
        link = motion_rules().links[motion.link]
        module.orientation = final_orientation_table()[(module.orientation, link.mover_dir_to_pivot, link.pivot_to, link.face)]
        del self._at[module.cell]
        self.states.set(module.cell, EMPTY)
        module.cell = motion.target
        self._at[motion.target] = module.id
        self.states.set(motion.target, OCCUPIED)
        if self._faults:
            self._resolve_faults()

    def move(self, module_id: int, target: Cell, rule: str = DEFAULT_RULE) -> Motion:
        """Move a module to ``target`` if the rule allows it; returns the motion used."""
        motion = self.find_motion(module_id, target, rule)
        self.apply(motion)
        return motion
