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

Lost messages: a Catom sends again what it waits on (see ``modules.retry``), so the world meets
repeats. A repeated ``MotionRequest`` (same sender, same seq) is not judged again: the world sends
the answer it gave once more (the verdict, and for a motion the mover's contacts and
``MotionDone``). Hellos repeated during the run mean that its contacts or START were lost: every
second one, both are sent again (the first may have crossed the START on the way: a Catom repeats
its Hello only after a timeout far longer than a message takes). A repeated STOP changes nothing.
Each repeat heard is counted ``dropped["duplicate"]``, each answer sent again as a retry.
``shutdown_again`` tells modules still up after SHUTDOWN once more.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Collection, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from ..messaging import (
    WORLD_ID,
    DenyReason,
    DropReason,
    Endpoint,
    Envelope,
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
from .lattice import Cell, connected_without, direction_to, neighbours
from .local_view import broken_mask, contacts_mask
from .motion_rules import DEFAULT_RULE, motion_rules
from .world import Motion, World, feasible_motions

Verdict = Callable[[int, Motion | DenyReason, list[Fault]], None]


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
        self._answers: dict[int, tuple[int, list[Message]]] = {}  # module -> (seq judged last, what it was told)
        self._late_hellos: Counter[int] = Counter()  # Hellos repeated since the run started, by module
        self.on_verdict: Verdict | None = None  # hears every request judged (a trace): module, motion or denial, faults struck
        self.endpoint = transport.endpoint(WORLD_ID, self.handle)

    # --- what the world tells --------------------------------------------------------------
    def _send(self, msg: Message) -> None:
        self.endpoint.send(msg)

    def _contacts(self, module: int) -> NeighbourChanged:
        return contacts_message(self.world, module, self.endpoint.envelope(module))

    def start(self) -> None:
        """Tell every live module its contacts and start-up facts; the mover last, with its goal."""
        for module in sorted(self.live, key=lambda m: (m == self.mover, m)):
            for msg in self._startup(module):
                self._send(msg)
        self.running = True

    def _startup(self, module: int) -> list[Message]:
        """A module's contacts and its START (for the mover with its goal and budget)."""
        goal, max_steps = (self.goal, self.max_steps) if module == self.mover else (None, 0)
        return [self._contacts(module), start_message(self.world, module, self.endpoint.envelope(module), goal, max_steps)]

    def _resend(self, messages: Sequence[Message]) -> None:
        """Send again what was lost on the way, each counted as a retry."""
        for msg in messages:
            self.endpoint.transport.counter.count_retry(type(msg).__name__)
            self._send(msg)

    def _duplicate(self) -> None:
        self.endpoint.transport.counter.count_dropped(DropReason.DUPLICATE)

    def shutdown(self) -> None:
        """Tell every module still running to shut down (its process exits once all its Catoms did)."""
        self.running = False
        shut_down(self.endpoint, self.live)

    def shutdown_again(self, alive: Collection[int]) -> int:
        """Tell the live modules among ``alive`` (still up after SHUTDOWN) to shut down again; returns how many."""
        left = sorted(self.live & set(alive))
        self._resend([RunControl(RunCommand.SHUTDOWN, **self.endpoint.envelope(m)) for m in left])
        return len(left)

    # --- what the world hears --------------------------------------------------------------
    def handle(self, msg: Message) -> None:
        """The endpoint's handler: Hello, MotionRequest and a mover's STOP mean something; the rest is ignored."""
        if isinstance(msg, MotionRequest):
            self._on_request(msg)
        elif isinstance(msg, Hello) and msg.role is Role.MODULE and msg.sender in self.live:
            if msg.sender in self.ready:
                self._duplicate()
                if self.running:
                    self._late_hellos[msg.sender] += 1
                    if self._late_hellos[msg.sender] % 2 == 0:
                        self._resend(self._startup(msg.sender))
            self.ready.add(msg.sender)
        elif isinstance(msg, RunControl) and msg.command is RunCommand.STOP and msg.sender == self.mover:
            if self.finished:
                self._duplicate()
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
        last = self._answers.get(module)
        if last is not None and msg.seq <= last[0]:
            self._duplicate()
            if msg.seq == last[0]:
                self._resend(last[1])  # its answer was lost: the same answer again, not a new judgement
            return
        verdict = self._judge(module, msg.target, msg.pivot)
        if module == self.mover:
            self.tally.requests += 1
        reply = self.endpoint.envelope(module)
        if isinstance(verdict, DenyReason):
            if module == self.mover:
                self.tally.denials[verdict.name] += 1
            self._answer(module, msg.seq, [MotionDeny(msg.seq, verdict, **reply)])
            if self.on_verdict is not None:
                self.on_verdict(module, verdict, [])
            return
        self._send(MotionGrant(msg.seq, **reply))
        self.world.apply(verdict)
        struck = []
        if module == self.mover:
            self.tally.path.append(verdict.target)
            struck = [fault for when, fault in self.appearing if when == self.tally.motions]
            for fault in struck:
                self._strike(fault)
        if self.on_verdict is not None:
            self.on_verdict(module, verdict, struck)
        touched = {m for c in (verdict.source, verdict.target) for n in neighbours(c) if (m := self.world.module_at(n))}
        for other in sorted(touched & self.live - {module}):
            self._send(self._contacts(other))
        done = MotionDone(msg.seq, verdict.target, self.world.module(module).orientation, **reply)
        self._answer(module, msg.seq, [self._contacts(module), done], [MotionGrant(msg.seq, **reply)])

    def _answer(self, module: int, seq: int, messages: list[Message], sent: Sequence[Message] = ()) -> None:
        """Send ``messages`` and keep them (with ``sent`` before) as the answer to request ``seq`` of ``module``."""
        for msg in messages:
            self._send(msg)
        self._answers[module] = (seq, [*sent, *messages])

    def _strike(self, fault: Fault) -> None:
        self.live = strike(self.world, self.endpoint, self.live, self.dead, fault)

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
        return judge_motion(self.world, self.rule, module, target, pivot)


def strike(world: World, endpoint: Endpoint, live: frozenset[int], dead: set[int], fault: Fault) -> frozenset[int]:
    """A fault appears during the run: the modules it hits learn their new broken connectors, a dying one stops.

    Returns the modules still live (``dead`` gains the dying one).
    """
    before = {m: broken_mask(world.cell_of(m), world.resolved_faults) for m in live}
    world.add_fault(fault)
    if isinstance(fault, DeadModule) and fault.module in live:
        live -= {fault.module}
        dead.add(fault.module)
        shut_down(endpoint, [fault.module])
    for module in sorted(live):
        if broken_mask(world.cell_of(module), world.resolved_faults) != before[module]:
            endpoint.send(start_message(world, module, endpoint.envelope(module)))
    return live


def contacts_message(world: World, module: int, envelope: Envelope) -> NeighbourChanged:
    """What a module's body tells it of its contacts: its cell, which connectors touch a module, and whom."""
    cell = world.cell_of(module)
    around = [world.module_at(n) for n in neighbours(cell)]
    touching = tuple(m for m in around if m is not None)
    return NeighbourChanged(cell, contacts_mask(cell, world.is_occupied), touching, **envelope)


def start_message(world: World, module: int, envelope: Envelope, goal: Cell | None = None, max_steps: int = 0) -> RunControl:
    """START: the lattice size and the module's broken connectors, and for the mobile Catom its goal and budget."""
    mask = broken_mask(world.cell_of(module), world.resolved_faults)
    return RunControl(RunCommand.START, goal, max_steps, world.grid.size, mask, **envelope)


def shut_down(endpoint: Endpoint, modules: Iterable[int]) -> None:
    """Tell ``modules`` to leave the run, in id order."""
    for module in sorted(modules):
        endpoint.send(RunControl(RunCommand.SHUTDOWN, **endpoint.envelope(module)))


def judge_motion(world: World, rule: str, module: int, target: Cell, pivot: Cell) -> Motion | DenyReason:
    """The physics of one motion request: the motion to carry out (the named pivot if it can, else any
    intact one), or why there is none."""
    if world.is_occupied(target):
        return DenyReason.TARGET_OCCUPIED
    found = [m for m in world.motions(module, rule) if m.target == target]
    if found:
        return next((m for m in found if m.pivot == pivot), found[0])
    cell = world.cell_of(module)
    if any(m.target == target for m in feasible_motions(world.states, motion_rules(rule), module, cell, NO_FAULTS)):
        return DenyReason.FAULT
    if direction_to(cell, pivot) is None or not world.is_occupied(pivot):
        return DenyReason.BAD_PIVOT
    return DenyReason.RULES


# --- many movers: rounds ------------------------------------------------------------------------------


class MotionGuard(Protocol):
    """What keeps simultaneous motions apart (``sim.cell_guard.CellGuard`` is one)."""

    def claim_motion(self, motion: Motion) -> bool: ...

    def release(self, catom: int) -> list[int]: ...


def stays_connected(world: World, module: int) -> bool:
    """Whether the other modules stay one connected piece without ``module``: the test before it may move.

    The mover rotates around a neighbour, so it stays attached to the rest; what a motion can break
    is the rest itself, when the mover was the only link between its neighbours.
    """
    return connected_without(world.cell_of(module), world.is_occupied)


def is_connected(world: World) -> bool:
    """Whether all modules form one connected piece (the full check, for verification)."""
    cells = world.cells
    if not cells:
        return True
    seen = {cells[0]}
    frontier = [cells[0]]
    while frontier:
        for n in neighbours(frontier.pop()):
            if n not in seen and world.is_occupied(n):
                seen.add(n)
                frontier.append(n)
    return len(seen) == len(cells)


@dataclass
class RoundTally:
    """What the world saw of a round-based run."""

    rounds: int = 0
    motions: int = 0
    requests: int = 0
    denials: Counter[str] = field(default_factory=Counter)  # by DenyReason name
    collisions: int = 0  # motions carried out although they conflict with another one of the same round
    disconnected: int = 0  # rounds after which the structure was found in pieces (verify mode)
    faulted: list[tuple[Cell, Cell]] = field(default_factory=list)  # (source, target) of each motion refused for a fault


class RoundAuthority:
    """The world of a run where many modules move at once, in rounds (a meta-module reconfiguration).

    Motion requests are collected during a round and carried out together when the harness calls
    ``end_round``, in order of module id (so the outcome does not depend on the order the requests
    arrived in). Each request is judged by the motion rules and the faults on the occupancy left by
    the motions before it, then by ``guard`` (no two movers in one cell or in each other's sweep, a
    moving module is never a pivot; denial ``BUSY``) and by :func:`stays_connected` (denial
    ``DISCONNECTS``). At the end of the round every module whose contacts changed hears
    ``NeighbourChanged`` once, then each mover ``MotionDone``. With ``verify`` the world also checks,
    after every round, that no two motions of the round conflicted and that the structure is connected.
    """

    def __init__(
        self, transport: Transport, world: World, guard: MotionGuard, rule: str = DEFAULT_RULE, verify: bool = False
    ) -> None:
        if motion_rules(rule).variant.start_rule is not None:
            raise ValueError(f"rule {rule!r} is a graph-building variant, not a physical motion rule")
        self.world = world
        self.guard = guard
        self.rule = rule
        self.verify = verify
        self.dead: set[int] = {f.module for f in world.faults if isinstance(f, DeadModule)}
        self.live: frozenset[int] = frozenset(world.ids) - self.dead
        self.ready: set[int] = set()
        self.running = False
        self.tally = RoundTally()
        self.moved: list[Motion] = []  # the motions of the last round, in the order carried out
        self._pending: list[MotionRequest] = []
        self.endpoint = transport.endpoint(WORLD_ID, self.handle)

    def _send(self, msg: Message) -> None:
        self.endpoint.send(msg)

    def start(self) -> None:
        """Tell every live module its contacts, the lattice size and its broken connectors."""
        for module in sorted(self.live):
            envelope = self.endpoint.envelope(module)
            self._send(contacts_message(self.world, module, envelope))
            self._send(start_message(self.world, module, envelope))
        self.running = True

    def shutdown(self) -> None:
        self.running = False
        shut_down(self.endpoint, self.live)

    def handle(self, msg: Message) -> None:
        if isinstance(msg, MotionRequest):
            self._pending.append(msg)
        elif isinstance(msg, Hello) and msg.role is Role.MODULE and msg.sender in self.live:
            self.ready.add(msg.sender)

    @property
    def pending(self) -> int:
        """Motion requests waiting for the end of the round."""
        return len(self._pending)

    def end_round(self) -> list[Motion]:
        """Carry out the round's motions; returns them in the order they were carried out."""
        requests = sorted(self._pending, key=lambda m: m.sender)
        self._pending.clear()
        self.tally.rounds += 1
        world = self.world
        moved: list[Motion] = []
        for msg in requests:
            module = msg.sender
            self.tally.requests += 1
            verdict = (
                judge_motion(world, self.rule, module, msg.target, msg.pivot)
                if self.running and module in self.live
                else DenyReason.NOT_RUNNING
            )
            if isinstance(verdict, Motion) and not self.guard.claim_motion(verdict):
                verdict = DenyReason.BUSY
            elif isinstance(verdict, Motion) and not stays_connected(world, module):
                self.guard.release(module)
                verdict = DenyReason.DISCONNECTS
            if isinstance(verdict, DenyReason):
                self.tally.denials[verdict.name] += 1
                if verdict is DenyReason.FAULT:
                    self.tally.faulted.append((world.cell_of(module), msg.target))
                self._send(MotionDeny(msg.seq, verdict, **self.endpoint.envelope(module)))
                continue
            world.apply(verdict)
            moved.append(verdict)
        for motion in moved:
            self.guard.release(motion.module)
        if self.verify:
            self._check(moved)
        touched = {m for v in moved for c in (v.source, v.target) for n in neighbours(c) if (m := world.module_at(n))}
        touched |= {v.module for v in moved}
        for module in sorted(touched & self.live):
            self._send(contacts_message(world, module, self.endpoint.envelope(module)))
        seq = {msg.sender: msg.seq for msg in requests}
        for motion in moved:
            orientation = world.module(motion.module).orientation
            self._send(MotionDone(seq[motion.module], motion.target, orientation, **self.endpoint.envelope(motion.module)))
        self.tally.motions += len(moved)
        self.moved = moved
        return moved

    def strike(self, fault: Fault) -> None:
        """``fault`` appears now, between rounds (``strike``)."""
        self.live = strike(self.world, self.endpoint, self.live, self.dead, fault)

    def _check(self, moved: list[Motion]) -> None:
        """Count what the guard should have excluded: two motions of the round sharing a cell, or a moving pivot."""
        held: dict[Cell, int] = {}
        for motion in moved:
            for cell in (motion.source, motion.target):
                if cell in held and held[cell] != motion.module:
                    self.tally.collisions += 1
                held[cell] = motion.module
        self.tally.collisions += sum(1 for m in moved if held.get(m.pivot, m.module) != m.module)
        if not is_connected(self.world):
            self.tally.disconnected += 1
