"""Compact binary encoding: one msgpack array ``[version, kind, run, sender, receiver, *fields]``.

Decoding is strict because the bytes come from other processes (and, in the research setting, from
firmware that may be buggy): anything that is not exactly a message of this protocol version and of
this run raises ``MessageError`` with a reason code, never another exception, so that receivers can
drop and count instead of crashing.
"""

import msgpack

from .counters import MessageCounter
from .messages import KINDS, PROTOCOL_VERSION, WORLD_ID, Message, Traffic
from .wire import NODE_ID, DropReason, MessageError, check_run_id

MAX_MESSAGE_BYTES = 512 * 1024  # a full GatherReply (MAX_RECORDS records) fits with room to spare
HEADER_LEN = 5  # version, kind, run, sender, receiver

__all__ = ["MAX_MESSAGE_BYTES", "MessageError", "decode", "encode", "safe_decode"]


def _check_address(cls: type[Message], sender: int, receiver: int) -> None:
    """Module-to-module traffic goes through connectors, which the world authority does not have."""
    if cls.TRAFFIC is Traffic.MODULE and (sender == WORLD_ID or receiver == WORLD_ID):
        raise MessageError(DropReason.BAD_ADDRESS, f"{cls.__name__} is module-to-module traffic, id {WORLD_ID} is the world")


def encode(msg: Message) -> bytes:
    """Encode ``msg``; raises ``MessageError`` for a value that a receiver would drop."""
    cls = type(msg)
    if KINDS.get(getattr(cls, "KIND", None)) is not cls:  # type: ignore[arg-type]
        raise MessageError(DropReason.UNKNOWN_KIND, f"{cls.__name__} is not a registered message kind")
    check_run_id(msg.run)
    sender = NODE_ID.pack(msg.sender)
    receiver = NODE_ID.pack(msg.receiver)
    _check_address(cls, sender, receiver)
    items = [PROTOCOL_VERSION, cls.KIND, msg.run, sender, receiver]
    for name, w in zip(cls.FIELDS, cls.WIRE, strict=True):
        items.append(w.pack(getattr(msg, name)))
    data = msgpack.packb(items)
    if len(data) > MAX_MESSAGE_BYTES:
        raise MessageError(DropReason.TOO_LARGE, f"{len(data)} bytes, at most {MAX_MESSAGE_BYTES}")
    return data


def decode(data: bytes | bytearray | memoryview, *, run: str | None) -> Message:
    """Decode and validate one message of run ``run`` (``None``: accept any run, for tools only)."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise MessageError(DropReason.NOT_BYTES, f"expected bytes, got {type(data).__name__}")
    if len(data) > MAX_MESSAGE_BYTES:
        raise MessageError(DropReason.TOO_LARGE, f"{len(data)} bytes, at most {MAX_MESSAGE_BYTES}")
    try:
        obj = msgpack.unpackb(data, use_list=False, raw=False)
    except msgpack.ExtraData:
        raise MessageError(DropReason.TRAILING_DATA, "bytes after the message") from None
    except (ValueError, TypeError, msgpack.UnpackException) as exc:
        raise MessageError(DropReason.MALFORMED, f"not a msgpack message ({exc.__class__.__name__})") from None
    if type(obj) is not tuple or not obj:
        raise MessageError(DropReason.BAD_ENVELOPE, "a message is a non-empty msgpack array")
    version = obj[0]
    if type(version) is not int or version != PROTOCOL_VERSION:
        raise MessageError(DropReason.BAD_VERSION, f"protocol version {version!r:.20}, expected {PROTOCOL_VERSION}")
    if len(obj) < HEADER_LEN:
        raise MessageError(DropReason.BAD_ENVELOPE, f"{len(obj)} items, the envelope alone has {HEADER_LEN}")
    kind, msg_run, sender, receiver = obj[1:HEADER_LEN]
    if msg_run != run:  # equal to the caller's (valid) run id: no need to check it again
        check_run_id(msg_run)
        if run is not None:
            raise MessageError(DropReason.FOREIGN_RUN, f"run {msg_run!r}, expected {run!r}")
    cls = KINDS.get(kind) if type(kind) is int else None
    if cls is None:
        raise MessageError(DropReason.UNKNOWN_KIND, f"kind {kind!r:.20}")
    sender = NODE_ID.unpack(sender)
    receiver = NODE_ID.unpack(receiver)
    _check_address(cls, sender, receiver)
    raw_fields = obj[HEADER_LEN:]
    if len(raw_fields) != len(cls.WIRE):
        raise MessageError(DropReason.BAD_FIELD_COUNT, f"{cls.__name__} has {len(cls.WIRE)} fields, got {len(raw_fields)}")
    values = [w.unpack(raw) for w, raw in zip(cls.WIRE, raw_fields, strict=True)]
    return cls(*values, run=msg_run, sender=sender, receiver=receiver)


def safe_decode(data: bytes | bytearray | memoryview, *, run: str | None, counter: MessageCounter) -> Message | None:
    """``decode``, but a bad message is counted in ``counter`` by reason and ``None`` returned."""
    try:
        return decode(data, run=run)
    except MessageError as exc:
        counter.count_dropped(exc.reason)
        return None
