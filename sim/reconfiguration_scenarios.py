"""Meta-module reconfiguration scenarios: an initial and a target set of MMs on one tiling.

The built-in scenarios ship as package data (``data/reconfigurations.json``): two small cases of
this project, the inputs of the original RePoSt/ASAPs code, each with its source, and a scale test
generated from two of those shapes and a large block (``ltoc1-on-block``, about 10,000 Catoms). Users give
their own MM sets as JSON files in the format below; ``--initial`` and ``--target`` may also name a
built-in scenario, whose initial (resp. target) set is then used.

MM-set file format (JSON)::

    {"first_seed": [x, y, z], "grid": [X, Y, Z], "mms": [[X, Y, Z], [X, Y, Z, filled], ...]}

* ``mms`` (required, non-empty): integer MM coordinates, optionally followed by a filled flag
  (``0``/``1`` or ``false``/``true``; default not filled). A coordinate may appear only once.
* ``first_seed`` (optional): the cell of MM (0,0,0)'s seed; its z must be even.
* ``grid`` (optional): the VisibleSim grid size in cells; every frame and filling cell of every MM
  of both sets must lie inside it.
* Each set must be connected (MMs face to face) and the two must share an MM: units move over MMs
  that stay. Coordinates, the number of MMs and the grid they imply are bounded
  (:class:`~.input_files.InputLimits`) before anything is allocated; the file's size and JSON nesting too.
* A bare list ``[[X, Y, Z(, filled)], ...]`` is accepted as shorthand for ``{"mms": [...]}``.

Without ``first_seed``/``grid`` the placement is fitted around both sets with a margin.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path

from .input_files import LIMITS, InputFileError, check_grid, load_json, read_bounded
from .lattice import Cell, Grid
from .scaffold import FRAME_SIZE, MM_DIRECTIONS, MMCoord, Scaffold, Tiling


class ReconfigurationError(ValueError):
    """A reconfiguration input that cannot be used: unknown name, unreadable or malformed file, bad placement."""


class UnknownReconfigurationError(ReconfigurationError):
    """A name that is not a built-in reconfiguration scenario."""


MMSetMap = dict[MMCoord, bool]


@dataclass(frozen=True)
class ReconfigurationScenario:
    """Turn ``initial`` into ``target`` (``{MM coordinate: filled}``), MM (0,0,0) seeded at ``first_seed``."""

    name: str
    initial: MMSetMap
    target: MMSetMap
    first_seed: Cell
    grid: Grid
    source: str = ""

    @property
    def n_catoms(self) -> int:
        """Catoms of the initial structure (10 per MM, 10 more per filled MM)."""
        return FRAME_SIZE * sum(2 if filled else 1 for filled in self.initial.values())

    @property
    def n_sources(self) -> int:
        """MMs of the initial set that are not in the target: the units that must move."""
        return len(self.initial.keys() - self.target.keys())

    def initial_scaffold(self) -> Scaffold:
        return Scaffold.build(self.initial, self.first_seed, self.grid)

    def target_scaffold(self) -> Scaffold:
        return Scaffold.build(self.target, self.first_seed, self.grid)


@dataclass(frozen=True)
class MMSet:
    """One MM set as read from a file or a built-in scenario, with the placement it brings (if any)."""

    mms: MMSetMap
    first_seed: Cell | None = None
    grid: Grid | None = None


_FILE_KEYS = frozenset({"mms", "first_seed", "grid"})


@cache
def _data() -> dict:
    return json.loads(resources.files(__package__).joinpath("data/reconfigurations.json").read_text())


#: Largest |X|, |Y|, |Z| of an MM coordinate: an MM spans 4 cells along x and z, 3 along y.
MAX_MM_COORD = LIMITS.grid_axis // 4


def _mm_list(entries: object, where: str) -> MMSetMap:
    if not isinstance(entries, list) or not entries:
        raise ReconfigurationError(f"{where}: expected a non-empty list of [X, Y, Z] or [X, Y, Z, filled]")
    if len(entries) > LIMITS.mm_set_mms:
        raise ReconfigurationError(f"{where}: {len(entries):,} meta-modules, more than the limit of {LIMITS.mm_set_mms:,}")
    mms: MMSetMap = {}
    for k, entry in enumerate(entries):
        if not isinstance(entry, list) or len(entry) not in (3, 4) or not all(_is_int(v) for v in entry[:3]):
            raise ReconfigurationError(
                f"{where}: entry {k} is {_short(entry)}, expected [X, Y, Z] or [X, Y, Z, filled] with integers"
            )
        if any(abs(v) > MAX_MM_COORD for v in entry[:3]):
            raise ReconfigurationError(f"{where}: entry {k} has a coordinate outside -{MAX_MM_COORD}..{MAX_MM_COORD}")
        filled = entry[3] if len(entry) == 4 else False
        if filled not in (0, 1) or isinstance(filled, float):
            raise ReconfigurationError(f"{where}: entry {k} has filled flag {_short(filled)}, expected 0, 1, false or true")
        coord = (entry[0], entry[1], entry[2])
        if coord in mms:
            raise ReconfigurationError(f"{where}: meta-module {coord} is listed twice")
        mms[coord] = bool(filled)
    return mms


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _short(value: object) -> str:
    """``repr`` cut to a length that fits an error line."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _triple(value: object, what: str, where: str) -> tuple[int, int, int]:
    if not isinstance(value, list) or len(value) != 3 or not all(_is_int(v) for v in value):
        raise ReconfigurationError(f"{where}: {what} must be a list of three integers, got {_short(value)}")
    if any(abs(v) > LIMITS.grid_axis for v in value):
        raise ReconfigurationError(f"{where}: {what} has a value outside -{LIMITS.grid_axis}..{LIMITS.grid_axis}")
    return (value[0], value[1], value[2])


def _seed(value: object, where: str) -> Cell:
    seed = _triple(value, "first_seed", where)
    if seed[2] & 1:
        raise ReconfigurationError(f"{where}: first_seed {seed} must lie on an even layer (z even)")
    return seed


def _grid(value: object, where: str) -> Grid:
    size = _triple(value, "grid", where)
    if min(size) <= 0:
        raise ReconfigurationError(f"{where}: grid must be three positive integers, got {list(size)}")
    try:
        check_grid(size, where)
    except InputFileError as error:
        raise ReconfigurationError(str(error)) from None
    return Grid(size)


def parse_mm_set(document: object, where: str = "<MM set>") -> MMSet:
    """An MM set from decoded JSON (an object in the module's format, or a bare list of MMs)."""
    if isinstance(document, list):
        return MMSet(_mm_list(document, where))
    if not isinstance(document, Mapping):
        raise ReconfigurationError(f"{where}: expected a JSON object with 'mms' or a list of MMs")
    unknown = sorted(set(document) - _FILE_KEYS)
    if unknown:
        raise ReconfigurationError(f"{where}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(_FILE_KEYS))}")
    if "mms" not in document:
        raise ReconfigurationError(f"{where}: missing 'mms'")
    return MMSet(
        _mm_list(document["mms"], f"{where}: mms"),
        _seed(document["first_seed"], where) if "first_seed" in document else None,
        _grid(document["grid"], where) if "grid" in document else None,
    )


def load_mm_set(path: str | os.PathLike[str]) -> MMSet:
    """Read an MM-set file (format in the module docstring)."""
    where = str(path)
    try:
        text = read_bounded(path, LIMITS.mm_set_bytes, "MM-set file").decode()
        document = load_json(text, where)
    except InputFileError as error:
        raise ReconfigurationError(str(error)) from None
    except UnicodeDecodeError:
        raise ReconfigurationError(f"{where}: not a text (UTF-8) file") from None
    return parse_mm_set(document, where)


def _box(x0: int, x1: int, y0: int, y1: int, z0: int, z1: int) -> list[list[int]]:
    """The unfilled MMs of a box of MM coordinates, bounds included."""
    return [[x, y, z, 0] for x in range(x0, x1 + 1) for y in range(y0, y1 + 1) for z in range(z0, z1 + 1)]


def _shapes(entry: dict) -> tuple[list, list]:
    """A built-in's initial and target MM lists: as listed, or generated.

    A generated entry (``"generated": {"from": NAME, "boxes": [[x0, x1, y0, y1, z0, z1], ...], "mms": [...]}``)
    takes the two shapes of the built-in ``NAME`` and adds to both the MMs that stay: the boxes of
    MM coordinates (bounds included) and the listed MMs.
    """
    spec = entry.get("generated")
    if spec is None:
        return entry["initial"], entry["target"]
    base = _data()["scenarios"][spec["from"]]
    staying = [m for box in spec["boxes"] for m in _box(*box)] + [[*m, 0] for m in spec["mms"]]
    return base["initial"] + staying, base["target"] + staying


def _built_in(name: str) -> ReconfigurationScenario:
    entry = _data()["scenarios"][name]
    where = f"built-in scenario {name}"
    initial, target = _shapes(entry)
    return ReconfigurationScenario(
        name,
        _mm_list(initial, f"{where}: initial"),
        _mm_list(target, f"{where}: target"),
        _seed(entry["first_seed"], where),
        _grid(entry["grid"], where),
        entry["source"],
    )


def reconfiguration_names() -> list[str]:
    """Built-in scenario names, smallest first (Catoms, then units to move, then name)."""
    scenarios = [_built_in(name) for name in _data()["scenarios"]]
    return [s.name for s in sorted(scenarios, key=lambda s: (s.n_catoms, s.n_sources, s.name))]


def get_reconfiguration(name: str) -> ReconfigurationScenario:
    """The built-in scenario of that name."""
    if name not in _data()["scenarios"]:
        raise UnknownReconfigurationError(
            f"unknown reconfiguration scenario {name!r}; built in: {', '.join(reconfiguration_names())}"
        )
    return _built_in(name)


def _mm_set(spec: str | os.PathLike[str], role: str) -> tuple[MMSet, bool]:
    """A built-in scenario's ``role`` set ("initial" or "target") if ``spec`` names one, else the file at
    ``spec``; and whether it is a built-in (whose placement is only a default)."""
    if isinstance(spec, str) and spec in _data()["scenarios"]:
        scenario = _built_in(spec)
        mms = scenario.initial if role == "initial" else scenario.target
        return MMSet(mms, scenario.first_seed, scenario.grid), True
    return load_mm_set(spec), False


def _placement(given: object, sets: list[tuple[str, MMSet, bool]], what: str) -> tuple[object, bool]:
    """The value to use for ``what`` and whether it is a built-in's default: given here, else the files'
    (which must agree), else the first built-in's."""
    if given is not None:
        return given, False
    files = [(where, getattr(s, what)) for where, s, built_in in sets if not built_in and getattr(s, what) is not None]
    for where, value in files[1:]:
        if value != files[0][1]:
            raise ReconfigurationError(f"{what} differs between {files[0][0]} ({files[0][1]}) and {where} ({value})")
    if files:
        return files[0][1], False
    defaults = [getattr(s, what) for _, s, built_in in sets if built_in]
    return (defaults[0], True) if defaults else (None, False)


def _check_connected(sets: list[tuple[str, MMSet, bool]]) -> None:
    """Each set in one piece (MMs face to face), and the two sharing an MM for the units to move over."""
    for where, mm_set, _ in sets:
        first = next(iter(mm_set.mms))
        seen, todo = {first}, [first]
        while todo:
            x, y, z = todo.pop()
            for dx, dy, dz in MM_DIRECTIONS.values():
                near = (x + dx, y + dy, z + dz)
                if near in mm_set.mms and near not in seen:
                    seen.add(near)
                    todo.append(near)
        if len(seen) < len(mm_set.mms):
            apart = min(mm_set.mms.keys() - seen)
            raise ReconfigurationError(f"{where}: the MM set is not connected: meta-module {apart} is apart from {first}")
    if not sets[0][1].mms.keys() & sets[1][1].mms.keys():
        raise ReconfigurationError(f"{sets[0][0]} and {sets[1][0]} share no meta-module: units move over MMs that stay")


def _fits(grid: Grid, tiling: Tiling, coords: list[MMCoord]) -> list[MMCoord]:
    """The MMs (with their filling) that stick out of ``grid``."""
    return [coord for coord in coords if not all(grid.contains(c) for c in tiling.meta_module(coord, True).cells)]


def reconfiguration_from(
    initial: str | os.PathLike[str],
    target: str | os.PathLike[str],
    *,
    first_seed: Cell | None = None,
    grid: Grid | tuple[int, int, int] | None = None,
    name: str | None = None,
) -> ReconfigurationScenario:
    """A scenario from two MM sets, each a built-in name (its initial resp. target set) or a file.

    Placement (``first_seed``, ``grid``): given here, else the files' own (they must agree), else
    the built-in's (the initial's first; its grid grows if the other set needs it), else fitted
    around both sets.
    """
    sets = [(str(initial), *_mm_set(initial, "initial")), (str(target), *_mm_set(target, "target"))]
    seed, _ = _placement(first_seed, sets, "first_seed")  # type: ignore[arg-type]
    size, default_size = _placement(grid, sets, "grid")  # type: ignore[arg-type]
    union = sorted(sets[0][1].mms.keys() | sets[1][1].mms.keys())
    try:
        fitted = Scaffold.build(union, seed) if seed is not None else Scaffold.build(union)  # type: ignore[arg-type]
        chosen = fitted.grid if size is None else size if isinstance(size, Grid) else Grid(tuple(size))  # type: ignore[arg-type]
    except ValueError as error:
        raise ReconfigurationError(str(error)) from None
    tiling = fitted.tiling
    if default_size and _fits(chosen, tiling, union):
        chosen = Grid(tuple(max(a, b) for a, b in zip(chosen.size, fitted.grid.size, strict=True)))  # type: ignore[arg-type]
    try:
        check_grid(chosen.size, f"{initial} and {target}")
    except InputFileError as error:
        raise ReconfigurationError(str(error)) from None
    outside = _fits(chosen, tiling, union)
    if outside:
        raise ReconfigurationError(f"meta-module(s) {', '.join(map(str, outside[:5]))} do not fit in grid {list(chosen.size)}")
    _check_connected(sets)
    return ReconfigurationScenario(
        name or f"{Path(initial).stem}->{Path(target).stem}",
        sets[0][1].mms,
        sets[1][1].mms,
        tiling.first_seed,
        chosen,
        f"initial: {initial}; target: {target}",
    )
