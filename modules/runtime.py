"""Hosting Catom firmware: the Catoms of one process, on one transport, fed their events.

Two hosts share :class:`Host`:

* in process and deterministic, on a ``MemoryTransport`` with a :class:`VirtualClock`: ``settle``
  delivers until the transport is idle (telling the Catoms of endpoints that closed meanwhile), and
  only then lets time pass, so that a reply that has not arrived by then is missing (what a timeout
  would find, without waiting for it): while a Catom waits for an answer, or until a condition
  of the caller's holds (a lost Hello or STOP is sent again only as time passes);
* as an OS process on one Zenoh client session: ``serve``, the body of ``python -m
  catomnav.modules.host``. It waits until it sees every node of the run alive (so that a Catom
  never takes a live neighbour for a silent one) or given up by the launcher (its process died
  starting), says Hello, and runs until all its Catoms are
  shut down or the world (the launcher) goes away.
"""

from __future__ import annotations

import os
import resource
import time
from collections.abc import Callable, Collection, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..messaging import NO_LOSS, WORLD_ID, LossModel, MemoryTransport, Transport
from .firmware import Catom, Clock, PilotFactory
from .navigator import Policy
from .retry import REPLY_TIMEOUT_S, RetrySettings
from .route_repair import RouteSetup, hop_graph_of

if TYPE_CHECKING:
    from ..messaging.admission import Credentials

TICK_S = 0.2  # longest a process host waits for a message before it looks at the time (timeouts are seconds)

EXIT_OK = 0
EXIT_RUNTIME = 3  # the run could not go on: start-up timed out, the world (or the launcher) went away


class Host:
    """The Catoms ``ids`` of this process on ``transport``, all holding ``policy`` (and ``pilot``, see ``Catom``).

    ``retry`` (default: ``RetrySettings(reply_timeout=reply_timeout)``): the Catoms' timeouts and attempts.
    ``route``: the run's route setup (the route planner's Catom, if hosted here, builds the hop graph of
    ``route_scenario``, and so does the mover's: its plan's model, whose graph is the structure as designed).
    """

    def __init__(
        self,
        transport: Transport,
        ids: Iterable[int],
        policy: Policy,
        clock: Clock,
        reply_timeout: float = REPLY_TIMEOUT_S,
        pilot: PilotFactory | None = None,
        retry: RetrySettings | None = None,
        route: RouteSetup | None = None,
        route_scenario: str | None = None,
    ) -> None:
        self.transport = transport
        self.retry = retry or RetrySettings(reply_timeout=reply_timeout)
        ids = sorted(ids)
        hops = (
            hop_graph_of(route_scenario)
            if route is not None and route_scenario and {route.planner, route.mover} & set(ids)
            else None
        )
        self.catoms = [
            Catom(
                transport,
                node,
                policy,
                clock,
                pilot=pilot,
                retry=self.retry,
                route=route,
                route_hops=hops,
            )
            for node in ids
        ]
        self._up = list(self.catoms)  # the Catoms not yet known to be shut down, pruned now and then
        self._gone_since_pruned = 0

    def startup(self) -> None:
        for catom in self.catoms:
            catom.startup()

    def on_departed(self, node: int) -> None:
        """Tell every Catom still up; a shut-down one ignores it, so dropping those from the list changes nothing.

        Pruning after departures of a 32nd of the list keeps a shutdown (every Catom departing at once)
        from costing one call per pair of Catoms.
        """
        self._gone_since_pruned += 1
        if 32 * self._gone_since_pruned >= len(self._up):
            self._up = [catom for catom in self._up if not catom.shut_down]
            self._gone_since_pruned = 0
        for catom in self._up:
            catom.on_departed(node)

    def tick(self, now: float) -> None:
        for catom in self.catoms:
            catom.on_tick(now)

    @property
    def waiting(self) -> bool:
        """Some Catom waits for an answer (see ``Catom.awaiting``)."""
        return any(catom.awaiting for catom in self.catoms)

    @property
    def finished(self) -> bool:
        """Every Catom here was told to shut down."""
        return all(catom.shut_down for catom in self.catoms)

    def report(self) -> dict[str, Any]:
        """What the launcher sums over processes: counts of what was sent from here, decision times, and why
        each pilot stopped."""
        return {
            "pid": os.getpid(),
            "ids": [catom.node_id for catom in self.catoms],
            "counter": self.transport.counter.snapshot(),
            "decision_s": [t for catom in self.catoms for t in catom.decision_times],
            "memory_kb": memory_kb(),
            "outcomes": {str(c.node_id): c.pilot.outcome for c in self.catoms if c.pilot is not None and c.pilot.outcome},
        }


@dataclass
class VirtualClock:
    """Time on the in-memory transport: it only passes when nothing else can happen."""

    now: float = 0.0

    def __call__(self) -> float:
        return self.now


QUIET_STEPS = 50  # timeouts in a row with nothing delivered after which ``settle`` stops waiting for ``until``


def settle(transport: MemoryTransport, host: Host, clock: VirtualClock, until: Callable[[], bool] | None = None) -> int:
    """Deliver until idle; while Catoms still wait for answers, or ``until()`` is false, let time pass (a timeout at a
    time). ``until`` is given up on after ``QUIET_STEPS`` timeouts in a row in which nothing was delivered.
    Returns messages delivered."""
    delivered = _deliver(transport, host)
    quiet = 0
    while host.waiting or (until is not None and not until() and quiet < QUIET_STEPS):
        clock.now += host.retry.step
        host.tick(clock.now)
        now_delivered = _deliver(transport, host)
        quiet = 0 if now_delivered else quiet + 1
        delivered += now_delivered
    return delivered


def _deliver(transport: MemoryTransport, host: Host) -> int:
    """Deliver until idle, telling the Catoms of every endpoint that closed (which may make them send more)."""
    delivered = transport.run_until_idle()
    while (gone := transport.departed()) is not None:
        host.on_departed(gone)
        delivered += transport.run_until_idle()
    return delivered


def serve(
    connect: str,
    run: str,
    ids: Collection[int],
    expect: Collection[int],
    policy: Policy,
    retry: RetrySettings,
    startup_timeout: float,
    lease_ms: int,
    pilot: PilotFactory | None = None,
    credentials: Credentials | None = None,
    loss: LossModel = NO_LOSS,
    route: RouteSetup | None = None,
    route_scenario: str | None = None,
    send_report: bool = False,
) -> tuple[int, dict[str, Any] | None]:
    """Host ``ids`` on a Zenoh session to the hub ``connect`` until shut down; returns (exit code, report).

    ``credentials`` log in to a closed hub; ``lease_ms`` is the session's lease; ``startup_timeout``
    bounds both the wait for the hub to admit this session and the wait for the whole run to be up;
    ``loss`` is the run's loss model (the same in every process, so the same messages are lost);
    ``route``/``route_scenario``: the run's route setup (see ``Host``).
    The world going away ends it, unless the world's token comes back within two leases (a token
    is lost for a moment when a session has to reconnect). With ``send_report`` (a process of another
    host, whose output the launcher cannot read) the report also goes to the launcher over Zenoh, on
    this member's report key, and the session stays open until the world is gone (the launcher has it
    then), at most ``startup_timeout`` seconds.
    """
    from ..messaging.zenoh_transport import ZenohTransport  # the in-memory host does not load Zenoh

    with ZenohTransport(
        run, connect=connect, lease_ms=lease_ms, credentials=credentials, connect_timeout=startup_timeout, loss=loss
    ) as transport:
        host = Host(
            transport, ids, policy, time.monotonic, pilot=pilot, retry=retry, route=route, route_scenario=route_scenario
        )
        if not transport.wait_settled({WORLD_ID, *expect, *ids}, startup_timeout):
            return EXIT_RUNTIME, None
        host.startup()
        while not host.finished:
            transport.dispatch(TICK_S)
            while (gone := transport.departed()) is not None:
                if gone != WORLD_ID:
                    host.on_departed(gone)
                elif not transport.wait_alive({WORLD_ID}, 2 * lease_ms / 1000):
                    return EXIT_RUNTIME, None
            host.tick(time.monotonic())
        report = host.report()
        if send_report and credentials is not None:
            transport.send_report(credentials.user, report)
            transport.wait_gone(WORLD_ID, startup_timeout)
        return EXIT_OK, report


def memory_kb() -> dict[str, int]:
    """This process's resident and proportional set sizes now, and its peak resident size (Linux; KiB)."""
    out = {"max_rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}
    rollup = Path("/proc/self/smaps_rollup")
    if rollup.is_file():
        for line in rollup.read_text().splitlines():
            key, _, value = line.partition(":")
            if key in ("Rss", "Pss"):
                out[key.lower()] = int(value.split()[0])
    return out


def format_ids(ids: Iterable[int]) -> str:
    """``1-3,7`` for 1, 2, 3, 7: a compact command-line form of many ids."""
    runs: list[list[int]] = []
    for node in sorted(set(ids)):
        if runs and node == runs[-1][1] + 1:
            runs[-1][1] = node
        else:
            runs.append([node, node])
    return ",".join(str(a) if a == b else f"{a}-{b}" for a, b in runs)


def parse_ids(text: str) -> list[int]:
    """The inverse of ``format_ids``."""
    out: list[int] = []
    for part in filter(None, text.split(",")):
        low, _, high = part.partition("-")
        out.extend(range(int(low), int(high or low) + 1))
    return out
