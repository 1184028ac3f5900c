"""VisibleSim's one-step motion rules for a 3D Catom, precomputed per layer parity.

A motion rotates the mover M around one fixed neighbour P (the pivot) into a target cell T. The
120 pivot links of VisibleSim say, for each pair of pivot connectors ``i = dir(P, M)`` and
``j = dir(P, T)`` and each face kind, which cells must be empty on the pivot's surface (R2) and
around the mover (R3); octa links listed by ``getAllMotions`` also take the lock test on T (R4).
The rule, its tests and its variants are described in docs/motion-rules.md §3-§5; the tables ship
as package data (``data/catoms3d-motion-rules.json``).

Everything a rule looks at is a fixed set of cell offsets from M that depends only on M's layer
parity. :class:`MotionRules` therefore reduces a query to reading those cells into a byte string
(0 empty, 1 occupied, 2 outside the grid) and looking the answer up in a cache: in a scaffold the
same neighbourhoods recur, so almost every query is one dictionary hit.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from importlib import resources

import numpy as np

from .lattice import NEIGHBOUR_OFFSETS, Cell, opposite

EMPTY, OCCUPIED, OUTSIDE = 0, 1, 2


class UnknownRuleError(ValueError):
    """A motion rule name that is not one of :data:`RULE_NAMES`."""


@dataclass(frozen=True)
class MotionLink:
    """One row of VisibleSim's pivot link table (docs/motion-rules.md §4.1)."""

    index: int
    pivot_from: int  # dir(P -> M)
    pivot_to: int  # dir(P -> T)
    face: str  # "hexa" or "octa"
    kind: str  # "edge" (T neighbour of M) or "diagonal" (T in the second ring of M)
    pivot_must_be_empty: tuple[int, ...]  # directions from P (R2)
    mover_must_be_empty: tuple[int, ...]  # directions from M (R3)
    mover_dir_to_pivot: int
    latch_after: int  # mover connector (orientation-0 frame) touching P after the motion


@dataclass(frozen=True)
class RuleVariant:
    """Which of the tests R2-R4 a named rule applies, and GillesAA's extra tests (docs/motion-rules.md §5)."""

    name: str
    summary: str
    mover_side: bool = True  # R3
    lock_test: bool = True  # R4, octa links only
    target_between_pair: bool = False  # GillesAA: T between an occupied opposite pair forbids any face
    mover_between_pair: bool = False  # GillesAA: M between an occupied opposite pair forbids every motion
    start_rule: str | None = None  # loose graph: motions out of the mover's real cell use this rule


VARIANTS: dict[str, RuleVariant] = {
    v.name: v
    for v in (
        RuleVariant("listing", "VisibleSim master getAllMotions: R1-R3 and the lock test R4 on octa links"),
        RuleVariant("canmoveto", "VisibleSim master canMoveTo/moveTo: R1-R3, no lock test", lock_test=False),
        RuleVariant(
            "gillesaa",
            "GillesAA fork getAllMotions: listing plus its opposite-pair tests on T and on M",
            target_between_pair=True,
            mover_between_pair=True,
        ),
        RuleVariant(
            "loose-graph",
            "GillesAA AstarMMmvt motion graph: R2 and the opposite-pair test on T only;"
            " the mover stays in its cell while the graph is built and leaves it by the gillesaa rule",
            mover_side=False,
            lock_test=False,
            target_between_pair=True,
            start_rule="gillesaa",
        ),
    )
}
RULE_NAMES: tuple[str, ...] = tuple(VARIANTS)
DEFAULT_RULE = "listing"


def _rule_tables() -> dict:
    return json.loads(resources.files(__package__).joinpath("data/catoms3d-motion-rules.json").read_text())


@cache
def motion_links() -> tuple[MotionLink, ...]:
    rows = _rule_tables()["motion_links"]
    return tuple(
        MotionLink(
            index=k,
            pivot_from=r["pivot_from"],
            pivot_to=r["pivot_to"],
            face=r["face"],
            kind=r["kind"],
            pivot_must_be_empty=tuple(r["pivot_must_be_empty"]),
            mover_must_be_empty=tuple(r["mover_must_be_empty"]),
            mover_dir_to_pivot=r["mover_dir_to_pivot"],
            latch_after=r["mover_latch_connector_after"],
        )
        for k, r in enumerate(rows)
    )


@cache
def final_orientation_table() -> dict[tuple[int, int, int, str], int]:
    """``(mover code, dir(M,P), dir(P,T), face) -> new orientation code`` (docs/motion-rules.md §6)."""
    table = _rule_tables()["final_orientation"]
    out = {}
    for key, code in table.items():
        mover, m_to_p, p_to_t, face = key.split(",")
        out[(int(mover), int(m_to_p), int(p_to_t), face)] = code
    return out


def _add(a: Cell, b: Cell) -> Cell:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _step(cell: Cell, direction: int) -> Cell:
    return _add(cell, NEIGHBOUR_OFFSETS[cell[2] & 1][direction])


def _opposite_pairs(centre: Cell) -> list[tuple[Cell, Cell]]:
    return [(_step(centre, d), _step(centre, opposite(d))) for d in range(6)]


@dataclass(frozen=True)
class _LinkCheck:
    """A link with its cells turned into indices of the parity's neighbourhood string."""

    link: int
    pivot: int
    target: int
    must_be_empty: tuple[int, ...]
    pairs: tuple[tuple[int, int], ...]  # opposite pairs around T that must not both be occupied

    def holds(self, s: bytes) -> bool:
        """Whether the neighbourhood ``s`` allows this link (the mover-side pair test aside)."""
        if s[self.pivot] != OCCUPIED or s[self.target] != EMPTY or any(s[k] == OCCUPIED for k in self.must_be_empty):
            return False
        return not any(s[a] == OCCUPIED and s[b] == OCCUPIED for a, b in self.pairs)


class MotionRules:
    """The one-step motion rule of one variant, as tables over a mover's neighbourhood.

    ``offsets(parity)`` lists the cells (relative to M) that the rule may read; the caller reads
    their states into a byte string in that order and asks :meth:`feasible_links`, which returns
    the indices of the links (into :func:`motion_links`) that are possible. Faults are not part
    of the rule: the world filters the returned links by the pivot's state.
    """

    def __init__(self, variant: RuleVariant) -> None:
        self.variant = variant
        self.links = motion_links()
        origin: Cell = (0, 0, 0)
        self._offsets: list[tuple[Cell, ...]] = []
        self._checks: list[tuple[_LinkCheck, ...]] = []
        self._mover_pairs: list[tuple[tuple[int, int], ...]] = []
        self.pivot_offsets: list[tuple[Cell, ...]] = []
        self.target_offsets: list[tuple[Cell, ...]] = []
        for p in (0, 1):
            mover: Cell = (0, 0, p)  # any cell of this parity; offsets are taken relative to it
            index: dict[Cell, int] = {}

            def bit(cell: Cell, mover: Cell = mover, index: dict[Cell, int] = index) -> int:
                rel = (cell[0] - mover[0], cell[1] - mover[1], cell[2] - mover[2])
                if rel not in index:
                    index[rel] = len(index)
                return index[rel]

            checks, pivots, targets = [], [], []
            for link in self.links:
                pivot = _step(mover, link.mover_dir_to_pivot)
                target = _step(pivot, link.pivot_to)
                empty = [_step(pivot, k) for k in link.pivot_must_be_empty]
                if variant.mover_side:
                    empty += [_step(mover, k) for k in link.mover_must_be_empty]
                pairs: list[tuple[Cell, Cell]] = []
                if variant.target_between_pair or (variant.lock_test and link.face == "octa"):
                    pairs = [(a, b) for a, b in _opposite_pairs(target) if mover not in (a, b)]
                checks.append(
                    _LinkCheck(
                        link=link.index,
                        pivot=bit(pivot),
                        target=bit(target),
                        must_be_empty=tuple(sorted({bit(c) for c in empty if c != mover})),
                        pairs=tuple((bit(a), bit(b)) for a, b in pairs),
                    )
                )
                pivots.append(_rel(pivot, mover))
                targets.append(_rel(target, mover))
            mover_pairs = ()
            if variant.mover_between_pair:
                mover_pairs = tuple((bit(a), bit(b)) for a, b in _opposite_pairs(mover))
            assert origin not in index, "a rule never reads the mover's own cell"
            self._offsets.append(tuple(sorted(index, key=index.__getitem__)))
            self._checks.append(tuple(checks))
            self._mover_pairs.append(mover_pairs)
            self.pivot_offsets.append(tuple(pivots))
            self.target_offsets.append(tuple(targets))
        self._cache: list[dict[bytes, tuple[int, ...]]] = [{}, {}]
        self._tables = [_LinkTables.of(self._checks[p], self._mover_pairs[p], len(self._offsets[p])) for p in (0, 1)]

    def clear_cache(self) -> None:
        """Forget every evaluated neighbourhood (for cold-start measurements)."""
        for table in self._cache:
            table.clear()

    def offsets(self, parity: int) -> tuple[Cell, ...]:
        return self._offsets[parity]

    def feasible_links(self, parity: int, states: bytes) -> tuple[int, ...]:
        """Indices of the links allowed by the neighbourhood ``states`` (one byte per offset)."""
        cache = self._cache[parity]
        found = cache.get(states)
        if found is None:
            found = self._evaluate(parity, states)
            if len(cache) >= 1 << 18:
                cache.clear()
            cache[states] = found
        return found

    def allows(self, parity: int, states: bytes, link: int) -> bool:
        """Whether the one link ``link`` is possible in ``states``, uncached: for one motion asked about in
        neighbourhoods that rarely recur (many Catoms moving), where :meth:`feasible_links` would test all."""
        return not self._mover_blocked(parity, states) and self._checks[parity][link].holds(states)

    def _mover_blocked(self, parity: int, s: bytes) -> bool:
        return any(s[a] == OCCUPIED and s[b] == OCCUPIED for a, b in self._mover_pairs[parity])

    def _evaluate(self, parity: int, s: bytes) -> tuple[int, ...]:
        return self._tables[parity].feasible(np.frombuffer(s, dtype=np.uint8)[None, :])[0]

    def feasible_links_many(self, parity: int, states: np.ndarray) -> list[tuple[int, ...]]:
        """:meth:`feasible_links` of every row of ``states`` (neighbourhoods of one parity, one byte per offset)
        in one go, uncached: for the many neighbourhoods a search meets at once."""
        return self._tables[parity].feasible(states)


@dataclass(frozen=True)
class _LinkTables:
    """Every link's tests of one parity as arrays, to test all links of many neighbourhoods in a few numpy operations.

    A link holds when its pivot cell is occupied, its target empty, none of its must-be-empty cells
    occupied and none of its opposite pairs around T both occupied (nor, for the variants that test
    it, an opposite pair around M). The last tests count, per link, the occupied cells and pairs it
    forbids: one product of the neighbourhoods' occupied cells and pairs by a (cells + pairs) x
    links incidence matrix.
    """

    links: np.ndarray  # link index per column
    pivot: np.ndarray  # neighbourhood position of each link's pivot
    target: np.ndarray
    pair_a: np.ndarray  # the distinct opposite pairs (around T, then around M), first and second positions
    pair_b: np.ndarray
    forbidden: np.ndarray  # (positions + pairs) x links, 1.0 where the link needs that cell empty or that pair not full

    @classmethod
    def of(cls, checks: tuple[_LinkCheck, ...], mover_pairs: tuple[tuple[int, int], ...], width: int) -> _LinkTables:
        distinct = sorted({pair for c in checks for pair in c.pairs} | set(mover_pairs))
        row = {pair: width + k for k, pair in enumerate(distinct)}
        forbidden = np.zeros((width + len(distinct), len(checks)), dtype=np.float32)
        for col, c in enumerate(checks):
            forbidden[list(c.must_be_empty), col] = 1.0
            forbidden[[row[pair] for pair in c.pairs], col] = 1.0
        for pair in mover_pairs:
            forbidden[row[pair], :] = 1.0  # M between a full opposite pair: no link at all
        return cls(
            np.array([c.link for c in checks], dtype=np.intp),
            np.array([c.pivot for c in checks], dtype=np.intp),
            np.array([c.target for c in checks], dtype=np.intp),
            np.array([p[0] for p in distinct], dtype=np.intp),
            np.array([p[1] for p in distinct], dtype=np.intp),
            forbidden,
        )

    def feasible(self, states: np.ndarray) -> list[tuple[int, ...]]:
        """The links each neighbourhood (a row of ``states``, one byte per offset) allows, in increasing order."""
        occupied = (states == OCCUPIED).astype(np.float32)
        present = np.concatenate((occupied, occupied[:, self.pair_a] * occupied[:, self.pair_b]), axis=1)
        ok = (present @ self.forbidden == 0) & (occupied[:, self.pivot] > 0) & (states[:, self.target] == EMPTY)
        found: list[list[int]] = [[] for _ in range(len(states))]
        rows, cols = np.nonzero(ok)
        for r, link in zip(rows.tolist(), self.links[cols].tolist(), strict=True):
            found[r].append(link)
        return [tuple(links) for links in found]


def _rel(cell: Cell, origin: Cell) -> Cell:
    return (cell[0] - origin[0], cell[1] - origin[1], cell[2] - origin[2])


def motion_rules(name: str = DEFAULT_RULE) -> MotionRules:
    """The shared, precomputed rule of that name (its cache is shared by every world)."""
    try:
        return _shared_rules[name]
    except KeyError:
        if name not in VARIANTS:
            raise UnknownRuleError(f"unknown motion rule {name!r}; known rules: {', '.join(RULE_NAMES)}") from None
        rules = _shared_rules[name] = MotionRules(VARIANTS[name])
        return rules


_shared_rules: dict[str, MotionRules] = {}
