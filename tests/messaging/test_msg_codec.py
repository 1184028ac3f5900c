"""Codec: round trips for every kind, strict validation with reason codes, and fuzzing."""

from dataclasses import dataclass
from typing import Annotated, Any

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from catomnav.messaging import (
    KINDS,
    MAX_MESSAGE_BYTES,
    MAX_RECORDS,
    PROTOCOL_VERSION,
    Coordinate,
    DenyReason,
    DropReason,
    GatherReply,
    Message,
    MessageCounter,
    MessageError,
    MotionDeny,
    MotionRequest,
    NeighbourQuery,
    NeighbourReply,
    RunCommand,
    RunControl,
    Traffic,
    decode,
    encode,
    register,
    safe_decode,
    step,
    wire,
)

RUN = "run-1"
EXPECTED_KINDS = {
    "Hello",
    "RunControl",
    "MotionRequest",
    "MotionGrant",
    "MotionDeny",
    "MotionDone",
    "NeighbourChanged",
    "NeighbourQuery",
    "NeighbourReply",
    "NewcomerReport",
    "GatherRequest",
    "GatherReply",
    "LightRequest",
    "LightGrant",
    "LightRelease",
    "FreeToRotate",
    "Coordinate",
    "CoordinateBack",
    "HopClosed",
    "RouteUpdate",
    "RegionGatherRequest",
    "HopBlocked",
    "LinkClosed",
    "MotionReport",
    "Positions",
}


def strategy_for(w: wire.Wire) -> st.SearchStrategy[Any]:
    """Values of one wire descriptor: derived from the descriptors, so new kinds are covered for free."""
    if isinstance(w, wire.IntRange):
        return st.integers(w.lo, w.hi)
    if isinstance(w, wire.EnumCode):
        return st.sampled_from(list(w.enum))
    if isinstance(w, wire.CellCode):
        return st.tuples(*[st.integers(-wire.MAX_COORD, wire.MAX_COORD)] * 3)
    if isinstance(w, wire.Nullable):
        return st.none() | strategy_for(w.inner)
    if isinstance(w, wire.Struct):
        return st.tuples(*[strategy_for(item) for item in w.items])
    if isinstance(w, wire.ListOf):
        return st.lists(strategy_for(w.inner), max_size=min(w.max_len, 20)).map(tuple)
    if isinstance(w, step.StepCode):
        return st.integers(0, step.MAX_CODE).map(w.unpack)
    raise AssertionError(f"no strategy for {w!r}")


run_ids = st.from_regex(wire.RUN_ID_PATTERN, fullmatch=True)
ids = st.integers(0, wire.MAX_U32)
module_ids = st.integers(1, wire.MAX_U32)


def messages_of(cls: type[Message], run: st.SearchStrategy[str] = run_ids) -> st.SearchStrategy[Message]:
    node = module_ids if cls.TRAFFIC is Traffic.MODULE else ids
    return st.builds(cls, *[strategy_for(w) for w in cls.WIRE], run=run, sender=node, receiver=node)


any_message = st.one_of([messages_of(cls) for cls in KINDS.values()])


def valid_items() -> list[Any]:
    return [PROTOCOL_VERSION, NeighbourReply.KIND, RUN, 3, 4, 9, [1, -2, 3], 0b11, 0]


def reason_of(data: Any, run: str | None = RUN) -> DropReason:
    with pytest.raises(MessageError) as info:
        decode(data, run=run)
    return info.value.reason


def test_every_kind_is_registered_once() -> None:
    assert {cls.__name__ for cls in KINDS.values()} == EXPECTED_KINDS
    assert all(KINDS[kind].KIND == kind for kind in KINDS)
    assert {cls.TRAFFIC for cls in KINDS.values()} == {Traffic.MODULE, Traffic.WORLD}


@pytest.mark.parametrize("cls", list(KINDS.values()), ids=lambda cls: cls.__name__)
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_round_trip_every_kind(cls: type[Message], data: st.DataObject) -> None:
    msg = data.draw(messages_of(cls))
    encoded = encode(msg)
    decoded = decode(encoded, run=msg.run)
    assert decoded == msg
    assert type(decoded) is cls
    assert encode(decoded) == encoded  # deterministic bytes: both transports count the same sizes


def test_envelope_layout() -> None:
    msg = NeighbourReply(9, (1, -2, 3), 0b11, 0, run=RUN, sender=3, receiver=4)
    assert msgpack.unpackb(encode(msg)) == valid_items()


def test_defaults_and_enums_survive() -> None:
    stop = RunControl(RunCommand.STOP, run=RUN, sender=0, receiver=5)
    assert decode(encode(stop), run=RUN) == stop
    start = RunControl(RunCommand.START, (1, 2, 3), 50, run=RUN, sender=0, receiver=5)
    back = decode(encode(start), run=RUN)
    assert isinstance(back, RunControl)
    assert back.command is RunCommand.START and back.goal == (1, 2, 3) and back.max_steps == 50
    deny = decode(encode(MotionDeny(1, DenyReason.FAULT, run=RUN, sender=0, receiver=2)), run=RUN)
    assert isinstance(deny, MotionDeny) and deny.reason is DenyReason.FAULT


def test_numpy_ints_encode_like_ints() -> None:
    np = pytest.importorskip("numpy")
    cell = tuple(np.array([1, 2, 3], dtype=np.int64))
    msg = MotionRequest(np.int32(4), cell, (0, 0, 0), run=RUN, sender=2, receiver=0)
    assert encode(msg) == encode(MotionRequest(4, (1, 2, 3), (0, 0, 0), run=RUN, sender=2, receiver=0))


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({0: PROTOCOL_VERSION + 1}, DropReason.BAD_VERSION),
        ({0: True}, DropReason.BAD_VERSION),
        ({1: 99}, DropReason.UNKNOWN_KIND),
        ({1: "NeighbourReply"}, DropReason.UNKNOWN_KIND),
        ({2: "other-run"}, DropReason.FOREIGN_RUN),
        ({2: "bad/run"}, DropReason.BAD_RUN),
        ({2: 7}, DropReason.BAD_RUN),
        ({3: -1}, DropReason.OUT_OF_RANGE),
        ({4: 2**32}, DropReason.OUT_OF_RANGE),
        ({3: 0}, DropReason.BAD_ADDRESS),  # module-to-module traffic from the world
        ({5: 1.0}, DropReason.BAD_TYPE),
        ({5: False}, DropReason.BAD_TYPE),
        ({6: [1, 2]}, DropReason.BAD_TYPE),
        ({6: [1, 2, "3"]}, DropReason.BAD_TYPE),
        ({6: [32768, 0, 0]}, DropReason.OUT_OF_RANGE),
        ({6: [0, -32768, 0]}, DropReason.OUT_OF_RANGE),
        ({7: 4096}, DropReason.OUT_OF_RANGE),
        ({8: -1}, DropReason.OUT_OF_RANGE),
    ],
)
def test_invalid_items_are_rejected_with_their_reason(change: dict[int, Any], reason: DropReason) -> None:
    items = valid_items()
    for index, value in change.items():
        items[index] = value
    assert reason_of(msgpack.packb(items)) is reason


def test_structural_errors_have_their_reasons() -> None:
    good = msgpack.packb(valid_items())
    assert decode(good, run=RUN).receiver == 4
    assert reason_of(good + b"\x00") is DropReason.TRAILING_DATA
    assert reason_of(good[:-1]) is DropReason.MALFORMED
    assert reason_of(b"") is DropReason.MALFORMED
    assert reason_of(b"\xc1") is DropReason.MALFORMED  # a byte msgpack never uses
    assert reason_of("text") is DropReason.NOT_BYTES
    assert reason_of(msgpack.packb({"v": 1})) is DropReason.BAD_ENVELOPE
    assert reason_of(msgpack.packb([])) is DropReason.BAD_ENVELOPE
    assert reason_of(msgpack.packb([PROTOCOL_VERSION, 16, RUN])) is DropReason.BAD_ENVELOPE
    assert reason_of(msgpack.packb(valid_items()[:-1])) is DropReason.BAD_FIELD_COUNT
    assert reason_of(msgpack.packb([*valid_items(), 0])) is DropReason.BAD_FIELD_COUNT
    assert reason_of(b"\x00" * (MAX_MESSAGE_BYTES + 1)) is DropReason.TOO_LARGE
    assert decode(good, run=None).run == RUN  # tools may read any run


def test_record_lists_are_bounded() -> None:
    record = ((1, 2, 3), 1, 0)
    full = GatherReply(5, 6, (record,) * MAX_RECORDS, run=RUN, sender=1, receiver=2)
    assert decode(encode(full), run=RUN) == full
    items = [PROTOCOL_VERSION, GatherReply.KIND, RUN, 1, 2, 5, 6, [record] * (MAX_RECORDS + 1), 0]
    assert reason_of(msgpack.packb(items)) is DropReason.TOO_LONG
    items[-2] = [((1, 2, 3), 1)]
    assert reason_of(msgpack.packb(items)) is DropReason.BAD_TYPE


@pytest.mark.parametrize(
    ("msg", "reason"),
    [
        (NeighbourReply(1, (0, 0, 0), 4096, 0, run=RUN, sender=1, receiver=2), DropReason.OUT_OF_RANGE),
        (NeighbourReply(1, (0, 0, 40000), 0, 0, run=RUN, sender=1, receiver=2), DropReason.OUT_OF_RANGE),
        (NeighbourReply(1, (0, 0), 0, 0, run=RUN, sender=1, receiver=2), DropReason.BAD_TYPE),  # type: ignore[arg-type]
        (NeighbourQuery(True, run=RUN, sender=1, receiver=2), DropReason.BAD_TYPE),
        (NeighbourQuery(1.5, run=RUN, sender=1, receiver=2), DropReason.BAD_TYPE),  # type: ignore[arg-type]
        (NeighbourQuery(1, run=RUN, sender=1, receiver=0), DropReason.BAD_ADDRESS),
        (NeighbourQuery(1, run=RUN, sender=-1, receiver=2), DropReason.OUT_OF_RANGE),
        (NeighbourQuery(1, run="a b", sender=1, receiver=2), DropReason.BAD_RUN),
        (MotionDeny(1, 42, run=RUN, sender=0, receiver=2), DropReason.OUT_OF_RANGE),  # type: ignore[arg-type]
        (Message(run=RUN, sender=1, receiver=2), DropReason.UNKNOWN_KIND),
    ],
)
def test_encode_refuses_what_a_receiver_would_drop(msg: Message, reason: DropReason) -> None:
    with pytest.raises(MessageError) as info:
        encode(msg)
    assert info.value.reason is reason


def test_safe_decode_counts_drops_by_reason() -> None:
    counter = MessageCounter()
    good = encode(NeighbourQuery(1, run=RUN, sender=1, receiver=2))
    foreign = encode(NeighbourQuery(1, run="other", sender=1, receiver=2))
    assert safe_decode(good, run=RUN, counter=counter) is not None
    assert safe_decode(foreign, run=RUN, counter=counter) is None
    assert safe_decode(b"\xc1", run=RUN, counter=counter) is None
    assert safe_decode(foreign, run=RUN, counter=counter) is None
    assert counter.snapshot()["dropped"] == {"foreign_run": 2, "malformed": 1}


def test_a_new_kind_is_one_class() -> None:
    @register
    @dataclass(frozen=True, slots=True)
    class Probe(Message):
        KIND = 120
        TRAFFIC = Traffic.MODULE
        seq: Annotated[int, wire.U16]
        where: Annotated[wire.Cell | None, wire.Nullable(wire.CELL)]

    try:
        msg = Probe(3, None, run=RUN, sender=1, receiver=2)
        assert decode(encode(msg), run=RUN) == msg
        assert reason_of(msgpack.packb([PROTOCOL_VERSION, 120, RUN, 1, 2, 70000, None])) is DropReason.OUT_OF_RANGE
        with pytest.raises(TypeError, match="taken"):
            register(Probe)
    finally:
        del KINDS[120]


def test_register_refuses_fields_without_wire_type() -> None:
    @dataclass(frozen=True, slots=True)
    class Untyped(Message):
        KIND = 121
        TRAFFIC = Traffic.WORLD
        value: int

    with pytest.raises(TypeError, match="wire descriptor"):
        register(Untyped)
    assert 121 not in KINDS


def _decode_or_error(data: Any) -> None:
    """Decoding anything ends in a Message or a MessageError, never in another exception."""
    try:
        assert isinstance(decode(data, run=None), Message)
    except MessageError as exc:
        assert isinstance(exc.reason, DropReason)


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=300))
def test_fuzzed_bytes_never_crash(data: bytes) -> None:
    _decode_or_error(data)


msgpack_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.text(max_size=40) | st.binary(max_size=20),
    lambda children: st.lists(children, max_size=8) | st.dictionaries(st.text(max_size=5), children, max_size=4),
    max_leaves=30,
)


@settings(max_examples=400, deadline=None)
@given(msgpack_values)
def test_fuzzed_msgpack_structures_never_crash(value: Any) -> None:
    _decode_or_error(msgpack.packb(value))


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_valid_headers_with_fuzzed_bodies_never_crash(data: st.DataObject) -> None:
    kind = data.draw(st.sampled_from(sorted(KINDS)))
    body = data.draw(st.lists(msgpack_values, max_size=len(KINDS[kind].WIRE) + 1))
    _decode_or_error(msgpack.packb([PROTOCOL_VERSION, kind, RUN, 1, 2, *body]))


@settings(max_examples=300, deadline=None)
@given(any_message, st.data())
def test_mutated_messages_never_crash(msg: Message, data: st.DataObject) -> None:
    encoded = bytearray(encode(msg))
    for _ in range(data.draw(st.integers(1, 4))):
        position = data.draw(st.integers(0, len(encoded)))
        action = data.draw(st.sampled_from(["flip", "insert", "delete"]))
        if action == "insert" or not encoded:
            encoded.insert(position, data.draw(st.integers(0, 255)))
        elif action == "flip":
            encoded[min(position, len(encoded) - 1)] ^= 1 << data.draw(st.integers(0, 7))
        else:
            del encoded[min(position, len(encoded) - 1)]
    _decode_or_error(bytes(encoded))


def test_a_step_travels_as_the_same_int_and_a_code_out_of_range_is_dropped() -> None:
    segment = step.Segment(2, 3, from_pore=True, placement=step.Placement(to_pore=True, room=5))
    held = step.Step(segment, 7, hold=True)
    assert held.code == ((2 * 128 + 3) * 128 + 1 + 2 + 5 * 8) * 64 + 7 + 16
    assert step.Step.of_code(held.code) == held
    data = encode(Coordinate(held, (1, 2, 3), run=RUN, sender=3, receiver=4))
    assert msgpack.unpackb(data)[5] == held.code
    too_far = [PROTOCOL_VERSION, Coordinate.KIND, RUN, 3, 4, step.MAX_CODE + 1, [1, 2, 3]]
    assert reason_of(msgpack.packb(too_far)) is DropReason.OUT_OF_RANGE
