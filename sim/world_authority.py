"""The world authority of a distributed run: the physics, in VisibleSim's role.

It alone holds the true occupancy and the faults. It tells each Catom at start what the Catom
knows of itself physically (its cell, which connectors touch a module and which module is behind
each, its broken connectors, the lattice size) and, for the mobile Catom, its goal and step budget.
Afterwards it only judges motions: a ``MotionRequest`` is granted or denied with the motion rules
and the faults, a granted motion is applied at once and every module whose contacts it changed
hears ``NeighbourChanged``. It answers nothing else, so whatever a Catom learns beyond its own
contacts it must ask its neighbours, through module-to-module traffic that never passes here.

Dead modules (faults) are not running: the authority sends them nothing. A module whose process
goes away during the run becomes a dead-module fault from then on (``on_departed``).

Faults may also appear during the run (``appearing``: after a given number of the mover's granted
motions, at once after that motion, before anyone hears of it). The world then tells what each
module's body would tell it: a module whose broken connectors changed gets a START without a goal
carrying its new ``broken_mask`` (nothing else changes for it), and a module that dies is shut down
(its firmware stops and it leaves the run, as a dead module does).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field

from ..messaging import (
    WORLD_ID,
    DenyReason,
    Hello,
    Message,
    MotionDeny,
    MotionDone,
    MotionGrant,
    MotionRequest,
    NeighbourChanged,
    Role,
    RunCommand,
    RunControl,
    Transport,
)
from .faults import NO_FAULTS, DeadModule, Fault
from .lattice import Cell, direction_to, neighbours
from .local_view import broken_mask, contacts_mask
from .motion_rules import DEFAULT_RULE, motion_rules
from .world import Motion, World, feasible_motions


@dataclass
class Tally:
    """What happened to the mobile Catom, as the world saw it."""

    path: list[Cell]
    requests: int = 0  # motion attempts: grants and denials
    denials: Counter[str] = field(default_factory=Counter)  # by DenyReason name

    @property
    def motions(self) -> int:
        return len(self.path) - 1


class WorldAuthority:
    """Owns ``world`` (faults included) for run ``transport.run``, as node ``WORLD_ID`` of ``transport``.

    ``mover`` heads for ``goal`` with at most ``max_steps`` attempts (0: no limit); each fault of
    ``appearing`` strikes after its number of granted motions. The harness calls ``start`` once every
    live module said ``Hello``, ``on_departed`` for nodes that went away, and ``shutdown`` at the end;
    ``finished`` turns true when the mover sends STOP.
    """

    def __init__(
        self,
        transport: Transport,
        world: World,
        mover: int,
        goal: Cell,
        max_steps: int,
        rule: str = DEFAULT_RULE,
        appearing: Iterable[tuple[int, Fault]] = (),
    ) -> None:
        rules = motion_rules(rule)
        if rules.variant.start_rule is not None:
            raise ValueError(f"rule {rule!r} is a graph-building variant, not a physical motion rule")
        self.appearing = tuple(appearing)
        if DeadModule(mover) in (f for _, f in self.appearing):
            raise ValueError(f"the mobile Catom {mover} cannot die during its own run")
        self.world = world
        self.rules = rules
        self.rule = rule
        self.mover = mover
        self.goal = goal
        self.max_steps = max_steps
        self.dead: set[int] = {f.module for f in world.faults if isinstance(f, DeadModule)}
        self.live: frozenset[int] = frozenset(world.ids) - self.dead
        if mover not in self.live:
            raise ValueError(f"the mobile Catom {mover} is not a live module of the world")
        self.ready: set[int] = set()
        self.departed: list[int] = []
        self.running = False
        self.finished = False
        self.tally = Tally([world.cell_of(mover)])
        self.endpoint = transport.endpoint(WORLD_ID, self.handle)

    # --- what the world tells --------------------------------------------------------------
    def _send(self, msg: Message) -> None:
        self.endpoint.send(msg)

    def _contacts(self, module: int) -> NeighbourChanged:
        cell = self.world.cell_of(module)
        world = self.world
        around = [world.module_at(n) for n in neighbours(cell)]
        return NeighbourChanged(
            cell,
            contacts_mask(cell, world.is_occupied),
            tuple(m for m in around if m is not None),
            **self.endpoint.envelope(module),
        )

    def start(self) -> None:
        """Tell every live module its contacts and start-up facts; the mover last, with its goal."""
        grid = self.world.grid.size
        for module in sorted(self.live, key=lambda m: (m == self.mover, m)):
            self._send(self._contacts(module))
            mobile = module == self.mover
            self._send(
                RunControl(
                    RunCommand.START,
                    self.goal if mobile else None,
                    self.max_steps if mobile else 0,
                    grid,
                    broken_mask(self.world.cell_of(module), self.world.resolved_faults),
                    **self.endpoint.envelope(module),
                )
            )
        self.running = True

    def shutdown(self) -> None:
        """Tell every module still running to shut down (its process exits once all its Catoms did)."""
        self.running = False
        for module in sorted(self.live):
            self._send(RunControl(RunCommand.SHUTDOWN, **self.endpoint.envelope(module)))

    # --- what the world hears --------------------------------------------------------------
    def handle(self, msg: Message) -> None:
        """The endpoint's handler: Hello, MotionRequest and a mover's STOP mean something; the rest is ignored."""
        if isinstance(msg, MotionRequest):
            self._on_request(msg)
        elif isinstance(msg, Hello) and msg.role is Role.MODULE and msg.sender in self.live:
            self.ready.add(msg.sender)
        elif isinstance(msg, RunControl) and msg.command is RunCommand.STOP and msg.sender == self.mover:
            self.finished = True

    def on_departed(self, node: int) -> None:
        """A module's process went away: from now on it is a dead module (it still fills its cell)."""
        if node not in self.live:
            return
        self.live -= {node}
        self.dead.add(node)
        self.departed.append(node)
        self.world.add_fault(DeadModule(node))

    @property
    def mover_lost(self) -> bool:
        """The mobile Catom went away before it stopped: the run cannot complete."""
        return self.mover in self.dead and not self.finished

    @property
    def success(self) -> bool:
        return self.world.cell_of(self.mover) == self.goal

    # --- motions ---------------------------------------------------------------------------
    def _on_request(self, msg: MotionRequest) -> None:
        module = msg.sender
        verdict = self._judge(module, msg.target, msg.pivot)
        if module == self.mover:
            self.tally.requests += 1
        reply = self.endpoint.envelope(module)
        if isinstance(verdict, DenyReason):
            if module == self.mover:
                self.tally.denials[verdict.name] += 1
            self._send(MotionDeny(msg.seq, verdict, **reply))
            return
        self._send(MotionGrant(msg.seq, **reply))
        self.world.apply(verdict)
        if module == self.mover:
            self.tally.path.append(verdict.target)
            for when, fault in self.appearing:
                if when == self.tally.motions:
                    self._strike(fault)
        touched = {m for c in (verdict.source, verdict.target) for n in neighbours(c) if (m := self.world.module_at(n))}
        for other in sorted(touched & self.live - {module}):
            self._send(self._contacts(other))
        self._send(self._contacts(module))
        self._send(MotionDone(msg.seq, verdict.target, self.world.module(module).orientation, **reply))

    def _strike(self, fault: Fault) -> None:
        """A scheduled fault appears: the modules it hits learn their new broken connectors, a dying one stops."""
        world = self.world
        before = {m: broken_mask(world.cell_of(m), world.resolved_faults) for m in self.live}
        world.add_fault(fault)
        if isinstance(fault, DeadModule) and fault.module in self.live:
            self.live -= {fault.module}
            self.dead.add(fault.module)
            self._send(RunControl(RunCommand.SHUTDOWN, **self.endpoint.envelope(fault.module)))
        for module in sorted(self.live):
            mask = broken_mask(world.cell_of(module), world.resolved_faults)
            if mask != before[module]:
                self._send(RunControl(RunCommand.START, None, 0, world.grid.size, mask, **self.endpoint.envelope(module)))

    def _judge(self, module: int, target: Cell, pivot: Cell) -> Motion | DenyReason:
        """The motion to carry out, or why not.

        The Catom names the pivot it believes in. If that pivot cannot carry the motion but another
        neighbour can, the world uses that one: the navigation task's actions are target cells, and
        ``NavigationEnv`` grants a target whenever some intact motion reaches it.
        """
        if not self.running:
            return DenyReason.NOT_RUNNING
        if module not in self.live:
            return DenyReason.OTHER
        if module == self.mover and self.max_steps and self.tally.requests >= self.max_steps:
            return DenyReason.STEP_LIMIT
        if self.world.is_occupied(target):
            return DenyReason.TARGET_OCCUPIED
        found = [m for m in self.world.motions(module, self.rule) if m.target == target]
        if found:
            return next((m for m in found if m.pivot == pivot), found[0])
        cell = self.world.cell_of(module)
        if any(m.target == target for m in feasible_motions(self.world.states, self.rules, module, cell, NO_FAULTS)):
            return DenyReason.FAULT
        if direction_to(cell, pivot) is None or not self.world.is_occupied(pivot):
            return DenyReason.BAD_PIVOT
        return DenyReason.RULES
