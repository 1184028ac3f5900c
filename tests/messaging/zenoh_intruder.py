"""A local process that tries to join a closed hub, for the Zenoh security tests (started with subprocess).

usage: zenoh_intruder.py LOCATOR ACTION [KEY=HEX ... | KEY ...], the login (if any) on stdin as one line of
``Credentials.to_line`` (an empty stdin: no login). Prints one JSON line:

- ``open``: ``{"opened": bool}``;
- ``spy``: subscribe to each KEY, say ``{"listening": true}``, listen for a second, then
  ``{"opened": true, "heard": [keys of what arrived]}``;
- ``put``: put each payload on its key, then wait a moment: ``{"opened": true}``.
"""

import json
import sys
import time

import zenoh

from catomnav.messaging.admission import Credentials
from catomnav.messaging.zenoh_transport import client_config

OPEN_TIMEOUT_S = 1.0
LISTEN_S = 1.0


def main(locator: str, action: str, args: list[str]) -> int:
    line = sys.stdin.buffer.read()
    credentials = Credentials.from_line(line) if line.strip() else None
    try:
        session = zenoh.open(
            zenoh.Config.from_json5(client_config(locator, credentials=credentials, timeout_s=OPEN_TIMEOUT_S))
        )
    except zenoh.ZError:
        print(json.dumps({"opened": False}), flush=True)
        return 0
    heard: list[str] = []
    try:
        if action == "spy":
            subscribers = [session.declare_subscriber(key, lambda s: heard.append(str(s.key_expr))) for key in args]
            print(json.dumps({"listening": True}), flush=True)  # the caller sends only from now on
            time.sleep(LISTEN_S)
            for subscriber in subscribers:
                subscriber.undeclare()
        elif action == "put":
            for item in args:
                key, _, payload = item.partition("=")
                session.put(key, bytes.fromhex(payload))
            time.sleep(0.3)  # let the puts leave before the session closes
    finally:
        session.close()
    print(json.dumps({"opened": True, "heard": heard}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2], sys.argv[3:]))
