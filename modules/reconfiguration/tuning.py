"""The reconfiguration's tunables, in one validated config: how close Catoms follow, how long they wait, how far they search.

Every field has a unit and a range, checked when the config is made; the defaults are the values
measured best on the built-in scenarios (the measurements that chose each one, and what other
values gave: docs/reconfiguration.md §7). A run carries one (``ReconfigureConfig.tuning``); every
Catom reads it from its set-up (``ReconfigurationSetup.tuning``), the placement search from the
run's ``PlanCache``.
"""

from __future__ import annotations

from dataclasses import dataclass

from ...planner.placement_search import SearchLimits


@dataclass(frozen=True)
class ReconfigurationTuning:
    """How the firmware carries out a plan (docs/reconfiguration.md §7.1; the search's limits: §7.3).

    Distances are in block sizes (two Catoms in contact are 1.0 apart); "rounds with motions"
    count only rounds in which some Catom moved; "looks" are the times a waiting Catom looks again
    (about one a round: it looks again when messages reach it mid-round).
    """

    clear_distance: float = 1.7
    """Block sizes (> 0): a Catom leaving an entry or a pore tells its leader it is clear once this far from
    it, and the next Catom sets out (two motions away, past the nearest such cells)."""
    hold_from_exit: float = 2.5
    """Block sizes (> 0): a held Catom comes no nearer its goal (the shell at 2.45 is taken from it)."""
    hold_from_mates: float = 2.7
    """Block sizes (> 0): a held Catom comes no nearer a unit-mate it has seen move (the shell at 2.65 too)."""
    in_flight: int = 2
    """Catoms (>= 1): Catoms of one hop on their way to its exit at once."""
    mover_memory: int = 40
    """Rounds with motions (>= 1): a unit-mate seen moving within this long may still be on its way (a held
    Catom keeps ``hold_from_mates`` from it)."""
    make_room_after: int = 12
    """Looks (>= 1): a held Catom that walls in, or alone holds on, the unit-mate ahead makes room after this
    many looks."""
    yield_after: int = 4
    """Looks without a way (>= 1): a Catom gives way to an earlier unit's Catom near it after this long; to
    any unit's after three times as long."""
    yield_pause: int = 6
    """Rounds (>= 0): how long a Catom keeps still after giving way or making room."""
    rl_slack: int = 2
    """Motions per block size (>= 1): a policy leg may take this many times the straight-line distance
    (rounded up), plus ``rl_extra``, before A* takes over."""
    rl_extra: int = 4
    """Motions (>= 0): see ``rl_slack``."""
    max_backoff: int = 32
    """Rounds with motions (>= 1): the longest wait before a failed placement search is tried again (the wait
    doubles from 1); once reached on the last placement, the hop starts over from the first."""
    closed_looks: int = 40
    """Looks (>= 1): a Catom the world refused a motion for a fault that has not reached its cell this many looks
    later (held looks not counted) tells its leader its hop is closed; the unit stops and the keeper re-plans."""
    search: SearchLimits = SearchLimits()
    """How far a placement search may go (its budget, ``long_way``, bridges, branching, the look-ahead)."""

    def __post_init__(self) -> None:
        for name in ("clear_distance", "hold_from_exit", "hold_from_mates"):
            value = getattr(self, name)
            if not value > 0:
                raise ValueError(f"{name} must be a positive distance in block sizes, got {value}")
        for name, least in (
            ("in_flight", 1),
            ("mover_memory", 1),
            ("make_room_after", 1),
            ("yield_after", 1),
            ("yield_pause", 0),
            ("rl_slack", 1),
            ("rl_extra", 0),
            ("max_backoff", 1),
            ("closed_looks", 1),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < least:
                raise ValueError(f"{name} must be an int >= {least}, got {value!r}")
        if not isinstance(self.search, SearchLimits):
            raise ValueError(f"search must be a SearchLimits, got {type(self.search).__name__}")


DEFAULT_TUNING = ReconfigurationTuning()  # the measured defaults
