"""In-memory transport: messages per second of a query/reply exchange between two endpoints (what training leans on)."""

from __future__ import annotations

from common import best_rate, report

from catomnav.messaging import MemoryTransport, Message, NeighbourQuery, NeighbourReply


def exchange_rate(queries: int = 10_000) -> dict[str, float]:
    def run() -> int:
        transport = MemoryTransport("bench-messaging")

        def answer(msg: Message) -> None:
            responder.send(NeighbourReply(msg.seq, (1, 2, 3), 0b101, 0, **responder.envelope(msg.sender)))  # type: ignore[attr-defined]

        responder = transport.endpoint(2, answer)
        asker = transport.endpoint(1, lambda msg: None)
        for seq in range(queries):
            asker.send(NeighbourQuery(seq, **asker.envelope(2)))
        transport.run_until_idle()
        return transport.counter.total

    return best_rate(run, repeats=3)


def main() -> None:
    rate = exchange_rate()
    report(
        "messaging",
        [("memory transport, query/reply (messages/s)", f"{rate['best_per_s']:,.0f}", ">= 20,000")],
        {"memory_query_reply": rate},
    )


if __name__ == "__main__":
    main()
