"""One OS process hosting reconfiguration Catoms on Zenoh: ``python -m catomnav.modules.reconfiguration.host ...``.

Started by ``catomnav reconfigure --transport zenoh --processes N`` (``runners.reconfiguration_processes``)
with subprocess, never forked. It computes the plan from the shapes it is given, as every Catom
does (the same set-up everywhere), opens one client session on the run's closed hub with the
login it reads from its stdin (the first line, never on the command line), and runs its Catoms'
firmware. It outlives neither its launcher (``modules.host.watch_parent``) nor its stdin.

The round clock comes from the launcher, one JSON line per step on stdin (the simulator's time,
not a message between Catoms: it is never counted), and each step is answered by one JSON line on
stdout:

* ``{"op": "start", "groups": [[ids], ...]}``: every Catom says Hello to the world;
* ``{"op": "drain", "expect": N}``: take in messages until ``N`` have come in since the start
  (the launcher sends it to every process, and waits for every answer, before any wave: so nothing
  sent during a wave can come in early);
* ``{"op": "wave", "busy": b, "act": a}``: let the Catoms that got messages (with ``busy``, also
  those with something under way) handle them, acting if ``act`` (``Crew.wave``);
* ``{"op": "stall"}``: who waits for whom; ``{"op": "end"}``: the tallies and the message counts, then exit
  (over Zenoh: at the next step, ``{"op": "bye"}``, once the launcher has the answer).

Every answer carries ``received`` (messages taken in so far), ``sent`` (messages sent so far to
each group of ``start``, then to the world), ``arrivals`` and ``finished`` (see ``Crew``).

With ``--send-report`` (a host of another machine, started by ``catomnav join``: no pipe reaches the
launcher) the steps come on the process's ``clock`` key and every answer goes to its ``report`` key
(``ready`` again every second until the first step: the launcher may not hear the first one); the
process ends when the world's liveliness goes away.
"""

from __future__ import annotations

import signal
import sys
from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING, Any

from ..host import EXIT_RUNTIME, _exit_on_signal, stdin_login, watch_parent

if TYPE_CHECKING:
    from ...messaging.zenoh_transport import ZenohTransport

BARRIER_TIMEOUT_S = 30.0  # a message this late is counted late and not waited for again
READY_AGAIN_S = 1.0  # over Zenoh: how often ``ready`` is said again until the first step comes


def zenoh_steps(transport: ZenohTransport, user: str, ready: dict[str, Any]) -> Iterator[dict[str, Any]]:
    """The steps the launcher puts on ``user``'s clock key, in order, until the world goes away; ``ready`` is sent
    on ``user``'s report key until the first comes."""
    import json
    import queue

    from ...messaging import WORLD_ID
    from ...messaging.admission import clock_key

    inbox: queue.SimpleQueue[bytes] = queue.SimpleQueue()
    subscriber = transport.session.declare_subscriber(
        clock_key(transport.run, user), lambda sample: inbox.put(sample.payload.to_bytes())
    )
    started = False
    try:
        while True:
            if not started:
                transport.send_report(user, ready)
            try:
                data = inbox.get(timeout=READY_AGAIN_S)
            except queue.Empty:
                if WORLD_ID not in transport.alive():
                    return
                continue
            started = True
            yield json.loads(data)
    finally:
        subscriber.undeclare()


def main(argv: Sequence[str] | None = None) -> int:
    watch_parent()
    signal.signal(signal.SIGTERM, _exit_on_signal)
    signal.signal(signal.SIGINT, _exit_on_signal)
    import argparse
    import json
    import time

    from ...messaging import WORLD_ID, DropReason
    from ...messaging.zenoh_transport import DEFAULT_LEASE_MS, ZenohTransport
    from ...planner.maxflow import plan_two_stage
    from ...planner.placement_search import PlanCache
    from ...policies.numpy_policy import load_policy
    from ...sim.reconfiguration_scenarios import get_reconfiguration, reconfiguration_from
    from ..runtime import VirtualClock, parse_ids
    from .catom import ReconfigurationCatom
    from .crew import Crew
    from .plan_setup import METHODS, ReconfigurationSetup

    parser = argparse.ArgumentParser(prog="python -m catomnav.modules.reconfiguration.host", description=__doc__)
    parser.add_argument("--connect", required=True, help="the hub's locator, e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--run", required=True, help="run id")
    parser.add_argument("--ids", required=True, type=parse_ids, help="Catoms to host, e.g. 1-5,9")
    parser.add_argument("--expect", required=True, type=parse_ids, help="every node of the run, to see alive first")
    parser.add_argument("--scenario", help="a built-in reconfiguration")
    parser.add_argument("--initial", help="initial MM set (with --target)")
    parser.add_argument("--target", help="target MM set (with --initial)")
    parser.add_argument("--flow", choices=("spread", "edmonds-karp"), default="spread")
    parser.add_argument("--method", choices=METHODS, default="astar")
    parser.add_argument("--policy", default="default")
    parser.add_argument("--dead", default="", type=parse_ids, help="dead modules (faults of the run)")
    parser.add_argument("--startup-timeout", type=float, default=60.0)
    parser.add_argument("--lease-ms", type=int, default=DEFAULT_LEASE_MS)
    parser.add_argument(
        "--send-report",
        action="store_true",
        help="a host of another machine: hear the round clock on this process's clock key, answer on its report key",
    )
    args = parser.parse_args(argv)
    credentials = stdin_login(parser.prog)
    if credentials is None:
        return EXIT_RUNTIME
    scenario = get_reconfiguration(args.scenario) if args.scenario else reconfiguration_from(args.initial, args.target)
    plan = plan_two_stage(scenario.initial, scenario.target, spread=args.flow == "spread")
    setup = ReconfigurationSetup.of(plan, scenario.initial_scaffold(), frozenset(args.dead), args.method)
    policy = load_policy(args.policy) if args.method == "rl" else None
    cache = PlanCache(setup.rule, setup.tuning.search)
    clock = VirtualClock()
    transport = ZenohTransport(args.run, connect=args.connect, credentials=credentials, lease_ms=args.lease_ms)
    try:
        crew = Crew([ReconfigurationCatom(transport, node, policy, clock, setup, cache) for node in args.ids])
        if not transport.wait_alive(set(args.expect), args.startup_timeout):
            print(f"{parser.prog}: not every node of the run came up", file=sys.stderr)
            return EXIT_RUNTIME
        received = 0
        groups: list[list[int]] = []
        ended = False

        def state(**extra: object) -> dict[str, Any]:
            sent = [transport.counter.sent_to(g) for g in groups] + [transport.counter.sent_to((WORLD_ID,))]
            return {"received": received, "sent": sent, "arrivals": crew.arrivals, "finished": crew.finished} | extra

        def answer(**extra: object) -> None:
            if args.send_report:
                transport.send_report(credentials.user, state(**extra))
            else:
                print(json.dumps(state(**extra)), flush=True)

        if args.send_report:
            steps: Iterator[dict[str, Any]] = zenoh_steps(transport, credentials.user, state(ready=True))
        else:
            answer(ready=True)
            steps = (json.loads(line) for line in sys.stdin)
        for step in steps:
            op = step["op"]
            if op == "start":
                groups = step["groups"]
                for catom in crew.catoms:
                    catom.startup()
                answer()
            elif op == "drain":
                expect, handled = int(step["expect"]), 0
                deadline = time.monotonic() + BARRIER_TIMEOUT_S
                while received < expect:
                    got = transport.dispatch(0.001)
                    received, handled = received + got, handled + got
                    if received < expect and time.monotonic() > deadline:
                        for _ in range(expect - received):
                            transport.counter.count_dropped(DropReason.LATE)
                        received = expect  # not waited for again
                answer(handled=handled)
            elif op == "wave":
                crew.wave(busy=bool(step["busy"]), act=bool(step["act"]))
                answer()
            elif op == "stall":
                answer(waiting=crew.waiting())
            elif op == "end":
                answer(tallies=crew.tallies(), counts=transport.counter.snapshot(), plans=[cache.misses, cache.hits])
                if not args.send_report:
                    return 0
                ended = True  # the session stays open until the launcher has the answer: it says ``bye`` then
            elif op == "bye":
                return 0
        return 0 if ended else EXIT_RUNTIME  # the launcher went away
    finally:
        transport.close()


if __name__ == "__main__":
    sys.exit(main())
