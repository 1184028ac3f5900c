"""In-memory transport: FIFO delivery, rounds, drops, endpoint life cycle; its speed is a benchmark (bench/messaging.py)."""

import msgpack
import pytest

from catomnav.messaging import (
    PROTOCOL_VERSION,
    Hello,
    MemoryTransport,
    Message,
    NeighbourQuery,
    NeighbourReply,
    Role,
    encode,
)

RUN = "mem-test"


def test_delivery_is_fifo_and_handlers_queue_behind() -> None:
    transport = MemoryTransport(RUN)
    log: list[tuple[int, int]] = []

    def relay(node: int, forward_to: int | None):
        def handle(msg: Message) -> None:
            assert isinstance(msg, NeighbourQuery)
            log.append((node, msg.seq))
            if forward_to is not None and msg.seq < 100:
                endpoints[node].send(NeighbourQuery(msg.seq + 100, **endpoints[node].envelope(forward_to)))

        return handle

    endpoints = {1: transport.endpoint(1, relay(1, None)), 2: transport.endpoint(2, relay(2, 3))}
    endpoints[3] = transport.endpoint(3, relay(3, None))
    for seq in range(3):
        endpoints[1].send(NeighbourQuery(seq, **endpoints[1].envelope(2)))
    endpoints[1].send(NeighbourQuery(50, **endpoints[1].envelope(3)))
    assert transport.pending == 4
    assert transport.run_until_idle() == 7
    assert log == [(2, 0), (2, 1), (2, 2), (3, 50), (3, 100), (3, 101), (3, 102)]


def test_rounds_measure_hops() -> None:
    transport = MemoryTransport(RUN)
    arrived: dict[int, int] = {}
    chain = [1, 2, 3, 4, 5]

    def hop(node: int):
        def handle(msg: Message) -> None:
            arrived[node] = transport.rounds
            if node != chain[-1]:
                nodes[node].send(NeighbourQuery(msg.seq, **nodes[node].envelope(node + 1)))

        return handle

    nodes = {node: transport.endpoint(node, hop(node)) for node in chain}
    nodes[1].send(NeighbourQuery(0, **nodes[1].envelope(2)))
    nodes[1].send(NeighbourQuery(1, **nodes[1].envelope(3)))  # starts two hops further on, same round
    assert transport.run_round() == 2
    assert transport.rounds == 1
    assert transport.run_until_idle() == 5
    assert transport.rounds == 4
    assert arrived == {2: 1, 3: 2, 4: 3, 5: 4}
    assert transport.run_round() == 0 and transport.rounds == 4


def test_step_and_run_round_share_round_boundaries() -> None:
    transport = MemoryTransport(RUN)
    sink = transport.endpoint(2)
    source = transport.endpoint(1)
    for seq in range(3):
        source.send(NeighbourQuery(seq, **source.envelope(2)))
    assert transport.step() and transport.rounds == 1
    source.send(NeighbourQuery(3, **source.envelope(2)))  # queued during round 1: belongs to round 2
    assert transport.run_round() == 2 and transport.rounds == 1
    assert transport.run_round() == 1 and transport.rounds == 2
    assert not transport.step()
    assert [sink.poll().seq for _ in range(4)] == [0, 1, 2, 3]  # type: ignore[union-attr]
    assert sink.poll() is None and sink.recv(1.0) is None


def test_run_until_idle_can_be_bounded() -> None:
    transport = MemoryTransport(RUN)

    def ping(msg: Message) -> None:
        endpoint.send(NeighbourQuery(0, **endpoint.envelope(2)))

    endpoint = transport.endpoint(1)
    transport.endpoint(2, ping)
    endpoint.send(NeighbourQuery(0, **endpoint.envelope(2)))
    assert transport.run_until_idle(max_messages=10) == 10
    assert transport.pending == 1


def test_bad_messages_are_dropped_and_counted_never_raised() -> None:
    transport = MemoryTransport(RUN)
    got: list[Message] = []
    transport.endpoint(2, got.append)
    sender = transport.endpoint(1)
    sender.send(NeighbourQuery(1, **sender.envelope(99)))  # nobody hosts 99
    transport.queue.append((2, encode(NeighbourQuery(1, run="other", sender=1, receiver=2))))
    transport.queue.append((2, encode(NeighbourQuery(1, run=RUN, sender=1, receiver=3))))
    transport.queue.append((2, msgpack.packb([PROTOCOL_VERSION + 1, NeighbourQuery.KIND, RUN, 1, 2, 0])))
    transport.queue.append((2, msgpack.packb([PROTOCOL_VERSION, 126, RUN, 1, 2, 0])))
    transport.queue.append((2, b"\x93\x01\x02"))  # an array of 3 with 2 items
    transport.queue.append((2, encode(NeighbourQuery(1, run=RUN, sender=1, receiver=2))[:-1] + b"\xff"))  # seq -1
    sender.send(NeighbourQuery(2, **sender.envelope(2)))
    transport.run_until_idle()
    assert got == [NeighbourQuery(2, run=RUN, sender=1, receiver=2)]
    assert transport.counter.snapshot()["dropped"] == {
        "bad_version": 1,
        "foreign_run": 1,
        "malformed": 1,
        "misaddressed": 1,
        "no_receiver": 1,
        "out_of_range": 1,
        "unknown_kind": 1,
    }
    assert transport.counter.total == 2  # only what went through send() is counted as sent


def test_send_checks_the_envelope() -> None:
    transport = MemoryTransport(RUN)
    endpoint = transport.endpoint(1)
    with pytest.raises(ValueError, match="cannot send"):
        endpoint.send(NeighbourQuery(1, run=RUN, sender=2, receiver=3))
    with pytest.raises(ValueError, match="cannot send"):
        endpoint.send(NeighbourQuery(1, run="other", sender=1, receiver=3))
    with pytest.raises(ValueError, match="already"):
        transport.endpoint(1)
    with pytest.raises(ValueError):
        transport.endpoint(-1)
    with pytest.raises(ValueError):
        MemoryTransport("no spaces")
    assert transport.counter.total == 0


def test_endpoint_life_cycle() -> None:
    with MemoryTransport(RUN) as transport:
        world = transport.endpoint(0)
        module = transport.endpoint(7)
        assert transport.alive() == {0, 7} and transport.wait_alive({0, 7}, 0.0)
        assert not transport.wait_alive({0, 8}, 0.0)
        module.send(Hello(Role.MODULE, **module.envelope(0)))
        transport.run_until_idle()
        assert world.poll() == Hello(Role.MODULE, run=RUN, sender=7, receiver=0)
        module.close()
        module.close()
        assert transport.departed() == 7 and transport.departed() is None
        assert transport.alive() == {0}
        with pytest.raises(RuntimeError):
            module.send(Hello(Role.MODULE, **module.envelope(0)))
        world.send(Hello(Role.WORLD, **world.envelope(7)))
        assert transport.dispatch() == 1
        assert transport.counter.snapshot()["dropped"] == {"no_receiver": 1}
    assert transport.closed and transport.endpoints == {}


def test_ten_thousand_queries_are_all_answered_and_counted() -> None:
    transport = MemoryTransport(RUN)

    def answer(msg: Message) -> None:
        responder.send(NeighbourReply(msg.seq, (1, 2, 3), 0b101, 0, **responder.envelope(msg.sender)))  # type: ignore[attr-defined]

    responder = transport.endpoint(2, answer)
    asker = transport.endpoint(1, lambda msg: None)
    for seq in range(10_000):
        asker.send(NeighbourQuery(seq, **asker.envelope(2)))
    transport.run_until_idle()
    assert transport.counter.total == 20_000  # the rate is measured in bench/ (messaging row), never asserted here
