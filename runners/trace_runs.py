"""What a reconfiguration and a navigation put in their trace (``runners.trace``): headers and time steps.

The runners call these tracers once per time step -- a reconfiguration once per round
(``ReconfigurationTracer.round``), a navigation once per motion attempt the world judges
(``NavigationTracer.attempt``) -- and once at the end; everything else (what a header holds, how a
step's messages are counted) lives here.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

from ..messaging import CounterSnapshot, DenyReason, MessageCounter
from ..sim.faults import Fault
from ..sim.lattice import Cell
from ..sim.scaffold import MMCoord, Tiling
from ..sim.world import Motion, World
from .trace import TraceWriter, by_kind_delta, catoms_json, cells_json, fault_json

if TYPE_CHECKING:
    from ..modules.reconfiguration import ReconfigurationSetup
    from .episode import Episode


def mm_json(tiling: Tiling, coord: MMCoord, filled: bool) -> dict[str, Any]:
    """An MM as a trace names it: its coordinate, whether it is filled, its frame and filling cells."""
    mm = tiling.meta_module(coord, filled)
    return {
        "mm": list(coord),
        "filled": filled,
        "frame": cells_json(mm.frame_cells),
        "filling": cells_json(mm.filling_cells if filled else ()),
    }


class ReconfigurationTracer:
    """Follows a reconfiguration round by round: writes its trace (with a ``writer``: the plan's MMs and units in
    the header, then one step per round) and, with ``keep_paths``, keeps every Catom's cells (for ``--render``)."""

    def __init__(self, writer: TraceWriter | None, seed: int, keep_paths: bool = False) -> None:
        self.writer = writer
        self.seed = seed
        self.keep_paths = keep_paths
        self.paths: dict[int, list[Cell]] = {}  # Catom -> its cells, the start first (Catoms that moved)
        self.setup: ReconfigurationSetup | None = None
        self._by_kind: dict[str, int] = {}
        self._denials: dict[str, int] = {}
        self._motions = 0

    def begin(
        self, name: str, method: str, transport: str, world: World, setup: ReconfigurationSetup, faults: Sequence[Fault]
    ) -> None:
        self.setup = setup
        if self.writer is None:
            return
        plan, tiling = setup.plan, setup.tiling
        units = [
            {
                "unit": u.move.index,
                "kind": str(u.move.kind),
                "members": list(u.members),
                "path": [list(m) for m in u.move.path],
            }
            for u in setup.units
        ]
        self.writer.header(
            "reconfigure",
            "round",
            scenario=name,
            seed=self.seed,
            method=method,
            transport=transport,
            catoms=catoms_json(world),
            mms={
                "initial": [mm_json(tiling, c, f) for c, f in sorted(plan.initial.items())],
                "target": [mm_json(tiling, c, f) for c, f in sorted(plan.final.items())],
            },
            units=units,
            faults=[fault_json(f) for f in faults],
            step_messages="all",
        )

    def round(
        self,
        t: int,
        moved: Sequence[Motion],
        snapshot: Callable[[], CounterSnapshot],
        denials: Mapping[str, int],
        units_moved: int,
    ) -> None:
        """Round ``t``: its motions, the messages sent in it by kind (``snapshot``: the run's counts so far, asked only
        when a trace is written), the denials of its requests, the counters so far."""
        self._motions += len(moved)
        if self.keep_paths:
            for motion in moved:
                self.paths.setdefault(motion.module, [motion.source]).append(motion.target)
        if self.writer is None:
            return
        counts = snapshot()
        counters = {
            "motions": self._motions,
            "messages": counts["total"],
            "module_to_module": counts["module_to_module"],
            "units_moved": units_moved,
        }
        denied = by_kind_delta(denials, self._denials)
        self.writer.step(t, moved, by_kind_delta(counts["by_kind"], self._by_kind), counters, denied=denied)
        self._by_kind = dict(counts["by_kind"])
        self._denials = dict(denials)

    def end(self, result: Mapping[str, Any]) -> None:
        if self.writer is not None:
            self.writer.result(result)


class NavigationTracer:
    """Writes a navigation's trace: the world, the mover and its goal in the header, then one step per motion attempt.

    ``command`` names what ran (``launch``, ``compare``: one episode after the other in one file). Over Zenoh
    the Catoms count their messages in their own processes: a step then holds only the messages this
    process (the world) sent; the header says which (``step_messages``).
    """

    def __init__(self, writer: TraceWriter, command: str) -> None:
        self.writer = writer
        self.command = command
        self.counter: MessageCounter | None = None
        self._by_kind: dict[str, int] = {}
        self._t = 0
        self._motions = 0

    def begin(self, method: str, transport: str, seed: int, episode: Episode, counter: MessageCounter) -> None:
        self.counter = counter
        self._by_kind, self._t, self._motions = {}, 0, 0
        scenario = episode.scenario
        world = episode.world()
        fields: dict[str, Any] = {}
        if scenario.scaffold is not None:
            tiling = scenario.scaffold.tiling
            fields["mms"] = {
                "initial": [mm_json(tiling, c, mm.filled) for c, mm in sorted(scenario.scaffold.meta_modules.items())]
            }
        self.writer.header(
            self.command,
            "attempt",
            scenario=scenario.name,
            seed=seed,
            method=method,
            transport=transport,
            catoms=catoms_json(world),
            mover=scenario.mover,
            start=list(world.cell_of(scenario.mover)),
            goal=list(episode.goal),
            faults=[fault_json(f) for f in episode.faults] + [fault_json(f, when) for when, f in episode.appearing],
            step_messages="all" if transport == "memory" else "world",
            **fields,
        )

    def attempt(self, module: int, verdict: Motion | DenyReason, struck: Sequence[Fault]) -> None:
        """The world judged a motion request of ``module``: ``verdict`` is the motion carried out or the denial;
        ``struck``: the faults that appeared after it."""
        assert self.counter is not None
        self._t += 1
        moved = isinstance(verdict, Motion)
        self._motions += moved
        counts = self.counter.snapshot()
        self.writer.step(
            self._t,
            [verdict] if isinstance(verdict, Motion) else [],
            by_kind_delta(counts["by_kind"], self._by_kind),
            {"motions": self._motions, "messages": counts["total"], "module_to_module": counts["module_to_module"]},
            faults=[fault_json(f, self._motions) for f in struck],
            denied={} if isinstance(verdict, Motion) else {verdict.name: 1},
        )
        self._by_kind = dict(counts["by_kind"])

    def end(self, result: Mapping[str, Any]) -> None:
        self.writer.result(result)
