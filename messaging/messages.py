"""Typed, versioned messages between Catoms and the world authority.

A message is a frozen dataclass: the envelope (``run``, ``sender``, ``receiver``) is keyword-only and
common to all kinds, the payload fields are positional. Each kind has a stable small integer id on
the wire and says whether it is module-to-module traffic (what a real Catom would send through its
connectors) or world traffic (physics and run control), because the research claim counts the first
apart from the second. Adding a kind is one class with ``@register``: its ``Annotated`` field types
carry the wire descriptors that the codec uses.

Id 0 is the world authority; modules have ids >= 1. Bump ``PROTOCOL_VERSION`` whenever a field list
or a kind id changes, so that mixed builds drop each other's messages instead of misreading them.
"""

import typing
from dataclasses import dataclass, fields
from enum import IntEnum, StrEnum
from typing import Annotated, ClassVar, TypeVar

from . import wire
from .step import STEP, Step
from .wire import Cell, Record

PROTOCOL_VERSION = 4
WORLD_ID = 0  # the world authority; module ids are >= 1
MAX_KIND = 127  # kind ids stay a one-byte msgpack fixint
MAX_RECORDS = 16384  # longest GatherReply: a gathered region of a large ensemble
N_CONNECTORS = 12  # a 3D Catom's connectors, one per lattice direction


class Traffic(StrEnum):
    """Which counter a kind belongs to."""

    MODULE = "module_to_module"
    WORLD = "world"


class DenyReason(IntEnum):
    """Why the world authority refused a motion."""

    OTHER = 0
    RULES = 1  # the motion rules do not allow this motion from here
    TARGET_OCCUPIED = 2
    BAD_PIVOT = 3  # the pivot is not a neighbour that can carry the motion
    FAULT = 4  # a faulty cell or broken connector is in the way
    BUSY = 5  # a motion nearby is still in progress
    NOT_RUNNING = 6  # the run is not started or already stopped
    STEP_LIMIT = 7  # the mover used up its step budget
    DISCONNECTS = 8  # the rest of the structure would fall apart without the mover


class Role(IntEnum):
    """What kind of node announces itself with ``Hello``."""

    WORLD = 0
    MODULE = 1
    LAUNCHER = 2


class RunCommand(IntEnum):
    """Run-control commands."""

    START = 1
    STOP = 2
    SHUTDOWN = 3


class Relay(IntEnum):
    """How a gather's records travel back to its origin."""

    AGGREGATED = 0  # one reply per link of the echo tree, carrying the records of the subtree below it
    PER_RECORD = 1  # every record on its own, one message per record and hop


class Level(IntEnum):
    """Traffic-light level: between meta-modules, or between Catoms inside one."""

    MM = 0
    CATOM = 1


class ClosedReason(IntEnum):
    """Why a reconfiguration hop is closed."""

    NO_WAY = 1  # a Catom of the hop, refused by the world for a fault, has not reached its cell within the bound


Seq = Annotated[int, wire.U32]
Count = Annotated[int, wire.U32]
Ttl = Annotated[int, wire.U16]
NodeId = Annotated[int, wire.NODE_ID]
Mask = Annotated[int, wire.MASK]
Orientation = Annotated[int, wire.IntRange(0, 23)]
CellField = Annotated[Cell, wire.CELL]
StepField = Annotated[Step, STEP]
MaybeCellField = Annotated[Cell | None, wire.Nullable(wire.CELL)]
NeighbourIds = Annotated[tuple[int, ...], wire.ListOf(wire.NODE_ID, N_CONNECTORS)]
RecordsField = Annotated[tuple[Record, ...], wire.ListOf(wire.Struct(wire.CELL, wire.MASK, wire.MASK), MAX_RECORDS)]

ENVELOPE = ("run", "sender", "receiver")


@dataclass(frozen=True, slots=True, kw_only=True)
class Message:
    """Common envelope. ``KIND``/``TRAFFIC`` are set by each kind; ``FIELDS``/``WIRE`` by ``register``."""

    KIND: ClassVar[int]
    TRAFFIC: ClassVar[Traffic]
    FIELDS: ClassVar[tuple[str, ...]]
    WIRE: ClassVar[tuple[wire.Wire, ...]]

    run: str
    sender: int
    receiver: int


KINDS: dict[int, type[Message]] = {}
_Kind = TypeVar("_Kind", bound=type[Message])


def register(cls: _Kind) -> _Kind:
    """Add a kind to the registry, reading each payload field's wire descriptor from its annotation."""
    kind = cls.__dict__.get("KIND")
    if type(kind) is not int or not 1 <= kind <= MAX_KIND:
        raise TypeError(f"{cls.__name__}.KIND must be an int in 1..{MAX_KIND}")
    if kind in KINDS:
        raise TypeError(f"kind {kind} is taken by {KINDS[kind].__name__}")
    if not isinstance(cls.__dict__.get("TRAFFIC"), Traffic):
        raise TypeError(f"{cls.__name__}.TRAFFIC must be a Traffic")
    hints = typing.get_type_hints(cls, include_extras=True)
    names: list[str] = []
    wires: list[wire.Wire] = []
    for f in fields(cls):
        if f.name in ENVELOPE:
            continue
        meta = [m for m in getattr(hints[f.name], "__metadata__", ()) if isinstance(m, wire.Wire)]
        if len(meta) != 1:
            raise TypeError(f"{cls.__name__}.{f.name} needs an Annotated type with one wire descriptor")
        names.append(f.name)
        wires.append(meta[0])
    cls.FIELDS = tuple(names)
    cls.WIRE = tuple(wires)
    KINDS[kind] = cls
    return cls


# --- world traffic: physics and run control -------------------------------------------------------


@register
@dataclass(frozen=True, slots=True)
class Hello(Message):
    """Ready announcement (subscriptions are up); presence afterwards is tracked by liveliness tokens."""

    KIND = 1
    TRAFFIC = Traffic.WORLD
    role: Annotated[Role, wire.EnumCode(Role)]


@register
@dataclass(frozen=True, slots=True)
class RunControl(Message):
    """Start / stop / shut down. ``goal`` and ``max_steps`` (0 = no limit) only mean something for START,
    where they turn the receiver into a mobile Catom heading for ``goal``. START also carries what a
    Catom knows of itself physically: the ``grid`` size of the lattice it lives in and which of its
    connectors are broken (``broken_mask``). A module sends STOP to the world when it stops moving."""

    KIND = 2
    TRAFFIC = Traffic.WORLD
    command: Annotated[RunCommand, wire.EnumCode(RunCommand)]
    goal: MaybeCellField = None
    max_steps: Count = 0
    grid: MaybeCellField = None
    broken_mask: Mask = 0


@register
@dataclass(frozen=True, slots=True)
class MotionRequest(Message):
    """A module asks the world to rotate it into ``target`` around the module in ``pivot``."""

    KIND = 3
    TRAFFIC = Traffic.WORLD
    seq: Seq
    target: CellField
    pivot: CellField


@register
@dataclass(frozen=True, slots=True)
class MotionGrant(Message):
    """The world accepts request ``seq``; the motion is under way."""

    KIND = 4
    TRAFFIC = Traffic.WORLD
    seq: Seq


@register
@dataclass(frozen=True, slots=True)
class MotionDeny(Message):
    """The world refuses request ``seq``."""

    KIND = 5
    TRAFFIC = Traffic.WORLD
    seq: Seq
    reason: Annotated[DenyReason, wire.EnumCode(DenyReason)]


@register
@dataclass(frozen=True, slots=True)
class MotionDone(Message):
    """Motion ``seq`` finished: the mover is now in ``cell`` with ``orientation`` (code 0..23)."""

    KIND = 6
    TRAFFIC = Traffic.WORLD
    seq: Seq
    cell: CellField
    orientation: Orientation


@register
@dataclass(frozen=True, slots=True)
class NeighbourChanged(Message):
    """The receiver's contacts (at start, or after a motion): which of its 12 connectors touch a module.

    ``neighbours`` names the module behind each set bit of ``occupied_mask``, in connector order: what
    a Catom's connector learns of the module it latched onto, so that it can address it.
    """

    KIND = 7
    TRAFFIC = Traffic.WORLD
    cell: CellField
    occupied_mask: Mask
    neighbours: NeighbourIds = ()


# --- module-to-module traffic: what goes through a Catom's connectors ------------------------------


@register
@dataclass(frozen=True, slots=True)
class NeighbourQuery(Message):
    """Ask a neighbour to describe itself."""

    KIND = 16
    TRAFFIC = Traffic.MODULE
    seq: Seq


@register
@dataclass(frozen=True, slots=True)
class NeighbourReply(Message):
    """The replying Catom's own cell, its connectors that touch a module and its broken connectors."""

    KIND = 17
    TRAFFIC = Traffic.MODULE
    seq: Seq
    cell: CellField
    occupied_mask: Mask
    broken_mask: Mask


@register
@dataclass(frozen=True, slots=True)
class NewcomerReport(Message):
    """Unasked, to a module that has just arrived at one of the sender's connectors: what a
    ``NeighbourReply`` would say (the sender's cell, contacts and broken connectors), and
    ``newcomer``, the cell where the sender felt it arrive (the receiver's cell when it was sent)."""

    KIND = 26
    TRAFFIC = Traffic.MODULE
    cell: CellField
    occupied_mask: Mask
    broken_mask: Mask
    newcomer: CellField


@register
@dataclass(frozen=True, slots=True)
class GatherRequest(Message):
    """Gather-graph baseline: flood a request for local records, relayed hop by hop while ``ttl`` > 0."""

    KIND = 18
    TRAFFIC = Traffic.MODULE
    origin: NodeId
    request_id: Seq
    ttl: Ttl
    relay: Annotated[Relay, wire.EnumCode(Relay)] = Relay.AGGREGATED


@register
@dataclass(frozen=True, slots=True)
class GatherReply(Message):
    """Records ``(cell, occupied_mask, broken_mask)`` relayed back towards ``origin``.

    ``total`` is 0 on a record relayed on its way (``Relay.PER_RECORD``); the sender's last reply of a
    gather gives the number of records it sent in all, this one's included, or carries none: whatever
    the order of arrival, its receiver knows when the sender's part is complete.
    """

    KIND = 19
    TRAFFIC = Traffic.MODULE
    origin: NodeId
    request_id: Seq
    records: RecordsField
    total: Count = 0


@register
@dataclass(frozen=True, slots=True)
class LightRequest(Message):
    """Traffic light: ask for the right to move ``unit`` (an MM or a Catom, per ``level``) towards ``target``."""

    KIND = 20
    TRAFFIC = Traffic.MODULE
    level: Annotated[Level, wire.EnumCode(Level)]
    unit: NodeId
    target: CellField


@register
@dataclass(frozen=True, slots=True)
class LightGrant(Message):
    """Traffic light: ``unit`` may go."""

    KIND = 21
    TRAFFIC = Traffic.MODULE
    level: Annotated[Level, wire.EnumCode(Level)]
    unit: NodeId


@register
@dataclass(frozen=True, slots=True)
class LightRelease(Message):
    """Traffic light: ``unit`` has left the MM whose seed is ``target`` (at MM level) entirely."""

    KIND = 25
    TRAFFIC = Traffic.MODULE
    level: Annotated[Level, wire.EnumCode(Level)]
    unit: NodeId
    target: CellField


@register
@dataclass(frozen=True, slots=True)
class FreeToRotate(Message):
    """Traffic light: the receiver may start its rotation."""

    KIND = 22
    TRAFFIC = Traffic.MODULE


@register
@dataclass(frozen=True, slots=True)
class Coordinate(Message):
    """Reconfiguration step ``step``: the receiver is to fill ``cell``."""

    KIND = 23
    TRAFFIC = Traffic.MODULE
    step: StepField
    cell: CellField


@register
@dataclass(frozen=True, slots=True)
class CoordinateBack(Message):
    """Reconfiguration step ``step`` is done."""

    KIND = 24
    TRAFFIC = Traffic.MODULE
    step: StepField


MAX_ROUTE_ENTRIES = 4096  # (MM, cell, motions) entries of one route: a few cells per hop across a large scaffold
RouteEntries = Annotated[
    tuple[tuple[Cell, Cell, int], ...], wire.ListOf(wire.Struct(wire.CELL, wire.CELL, wire.U16), MAX_ROUTE_ENTRIES)
]


MAX_POSITIONS = 4096  # longest Positions: every unit Catom of a large reconfiguration
PositionsField = Annotated[tuple[tuple[int, Cell], ...], wire.ListOf(wire.Struct(wire.NODE_ID, wire.CELL), MAX_POSITIONS)]


@register
@dataclass(frozen=True, slots=True)
class HopClosed(Message):
    """Hop-by-hop navigation: the mover tells the route planner that the hop from MM ``here`` into MM ``into``
    is closed (no cell of ``into`` it tried could be reached) and asks for a route from ``here`` avoiding it."""

    KIND = 27
    TRAFFIC = Traffic.MODULE
    seq: Seq
    here: CellField  # MM coordinates, three small ints like a cell's
    into: CellField


@register
@dataclass(frozen=True, slots=True)
class MotionReport(Message):
    """Reconfiguration: the sender, a unit Catom, has just rotated from ``origin`` to ``cell`` (to its leader)."""

    KIND = 30
    TRAFFIC = Traffic.MODULE
    origin: CellField
    cell: CellField


@register
@dataclass(frozen=True, slots=True)
class RouteUpdate(Message):
    """The route planner's answer to ``HopClosed`` ``seq``: the new plan from MM ``origin`` as ``(mm, cell, motions)``
    entries, consecutive entries of one MM being one hop's cells to try (its entry cell first, the goal alone on
    the last hop); no entries: no route avoids the hops reported closed."""

    KIND = 28
    TRAFFIC = Traffic.MODULE
    seq: Seq
    origin: CellField
    entries: RouteEntries


MAX_REGION = 32  # MMs of one region gather: a hop's section is its two MMs and their 6-neighbours (12 at most)


@register
@dataclass(frozen=True, slots=True)
class RegionGatherRequest(Message):
    """Gather-graph baseline, hop by hop: a ``GatherRequest`` relayed only to the Catoms whose cell lies in one of the
    ``region``'s MMs (coordinates on the tiling whose MM (0, 0, 0) has its seed at ``first_seed``); answered by
    ``GatherReply`` as a ``GatherRequest`` is."""

    KIND = 29
    TRAFFIC = Traffic.MODULE
    origin: NodeId
    request_id: Seq
    ttl: Ttl
    relay: Annotated[Relay, wire.EnumCode(Relay)]
    first_seed: CellField
    region: Annotated[tuple[Cell, ...], wire.ListOf(wire.CELL, MAX_REGION)]


@register
@dataclass(frozen=True, slots=True)
class HopBlocked(Message):
    """A unit's Catom to its leader: the hop of ``step`` is closed to it, for ``reason``."""

    KIND = 40
    TRAFFIC = Traffic.MODULE
    step: StepField
    reason: Annotated[ClosedReason, wire.EnumCode(ClosedReason)]


@register
@dataclass(frozen=True, slots=True)
class LinkClosed(Message):
    """A unit's leader to the light keeper: ``unit`` cannot cross from the MM whose seed is ``source`` into the
    one whose seed is ``target``, for ``reason``; the unit stops where it is."""

    KIND = 41
    TRAFFIC = Traffic.MODULE
    unit: NodeId
    source: CellField
    target: CellField
    reason: Annotated[ClosedReason, wire.EnumCode(ClosedReason)]


@register
@dataclass(frozen=True, slots=True)
class Positions(Message):
    """Reconfiguration: where unit Catoms stand, ``(catom, cell)``, as the sender knows it (what the receiver has not)."""

    KIND = 31
    TRAFFIC = Traffic.MODULE
    entries: PositionsField
