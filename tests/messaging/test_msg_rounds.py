"""Round-synchronous delivery: nothing reaches a handler before its round, on memory and on real Zenoh sessions."""

import uuid

import pytest

from catomnav.messaging import WORLD_ID, Hello, Message, Role
from catomnav.messaging.rounds import MemoryRounds, RoundDelivery, ZenohRounds


def _open(kind: str) -> RoundDelivery:
    run = "t" + uuid.uuid4().hex[:12]
    return ZenohRounds(run, sessions=2) if kind == "zenoh" else MemoryRounds(run)


@pytest.mark.parametrize("kind", ["memory", "zenoh"])
def test_messages_wait_for_their_side_of_the_round_and_all_arrive(kind):
    delivery = _open(kind)
    try:
        got: dict[int, list[Message]] = {n: [] for n in (WORLD_ID, 1, 2, 3)}
        endpoints = {n: delivery.transport_for(n).endpoint(n, got[n].append) for n in got}
        delivery.wait_ready()
        for sender in (1, 2, 3):
            endpoints[sender].send(Hello(Role.MODULE, **endpoints[sender].envelope(WORLD_ID)))
            endpoints[sender].send(Hello(Role.MODULE, **endpoints[sender].envelope(sender % 3 + 1)))
        endpoints[3].send(Hello(Role.MODULE, **endpoints[3].envelope(99)))  # nobody hosts 99: must not block the round
        assert delivery.deliver_modules() == 3
        assert not got[WORLD_ID] and sorted(m.sender for n in (1, 2, 3) for m in got[n]) == [1, 2, 3]
        assert delivery.deliver_world() == 3
        assert sorted(m.sender for m in got[WORLD_ID]) == [1, 2, 3]
        snapshot = delivery.snapshot()
        assert snapshot["total"] == 7 and snapshot["by_receiver"][str(WORLD_ID)] == 3
    finally:
        delivery.close()
