"""A node in its own process, for the Zenoh tests (started with subprocess, never forked).

usage: zenoh_peer.py LOCATOR RUN NODE_ID MODE

- ``echo``: answer each NeighbourQuery with a NeighbourReply; on RunControl(SHUTDOWN) print this
  process's counter snapshot as one JSON line and exit normally (closing the session).
- ``idle``: host the node and wait to be killed.
- ``raise``: host the node, then fail with an exception inside the ``with`` block (the session must
  still be closed, so the process exits instead of hanging).
"""

import json
import sys
import time

from catomnav.messaging import Message, NeighbourQuery, NeighbourReply, RunCommand, RunControl
from catomnav.messaging.zenoh_transport import ZenohTransport

ECHO_CELL = (4, -5, 6)
ECHO_OCCUPIED = 0b000000100011
ECHO_BROKEN = 0b100000000000


def main(locator: str, run: str, node_id: int, mode: str) -> int:
    with ZenohTransport(run, connect=locator) as transport:
        stop = False

        def handle(msg: Message) -> None:
            nonlocal stop
            if isinstance(msg, NeighbourQuery):
                endpoint.send(NeighbourReply(msg.seq, ECHO_CELL, ECHO_OCCUPIED, ECHO_BROKEN, **endpoint.envelope(msg.sender)))
            elif isinstance(msg, RunControl) and msg.command is RunCommand.SHUTDOWN:
                stop = True

        endpoint = transport.endpoint(node_id, handle)
        if mode == "raise":
            raise RuntimeError("failing on purpose with an open session")
        if mode == "idle":
            while True:
                time.sleep(1.0)
        while not stop:
            transport.dispatch(0.1)
        print(json.dumps(transport.counter.snapshot()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]))
