"""Catom hosts on other machines: where the run's hub listens, the join file, the relay, and the joining host.

``catomnav launch --listen tcp/HOST-A:7447 --remote 2 --join-file run.join`` leaves two of the run's
Catom processes to another host: the launcher writes the join file (mode 0600: it holds their
passwords) and waits for them as for its own. On the other host, ``catomnav join run.join`` starts
them, connected straight to the launcher's hub, or through a relay of that host
(``catomnav relay run.join --listen tcp/127.0.0.1:7448``, a router that admits only them and logs
in to the hub as the ``relay`` member, see ``messaging.admission``). Their reports come back over
Zenoh (``report`` keys), so the launcher sums every process's counts as on one host.
``catomnav reconfigure --transport zenoh --processes N`` does the same with ``--remote``: its joined
processes hear the round clock on their ``clock`` keys and answer every step on their ``report`` keys
(``RemoteClock``), where the launcher's own processes use their stdin and stdout.
"""

from __future__ import annotations

import json
import os
import queue
import tempfile
import time
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..messaging.admission import Admission, Credentials
from ..modules.runtime import format_ids
from ..sim.input_files import MIB, InputFileError, load_json, read_bounded
from .catom_processes import Child

if TYPE_CHECKING:
    import zenoh

    from ..messaging.zenoh_transport import ZenohHub

JOIN_FORMAT = "catomnav-join"
JOIN_VERSION = 2
NAVIGATION_HOST = "catomnav.modules.host"
RECONFIGURATION_HOST = "catomnav.modules.reconfiguration.host"
HOST_MODULES = (NAVIGATION_HOST, RECONFIGURATION_HOST)  # what a join file may ask this host to run
JOIN_FILE_BYTES = 4 * MIB
RELAY = "relay"  # the member a relay of the joining host logs in as
UPSTREAM_LOGIN = "hub"  # the login the run's hub gives a relay it connects to
REPORT_BYTES = 16 * MIB  # a report holds a decision time per decision and a counter per Catom: bounded all the same
LOOPBACK = "tcp/127.0.0.1:0"


@dataclass(frozen=True)
class HubNetwork:
    """Where the run's hub listens (``listen``), which routers it connects to (``connect``), the user's Zenoh settings
    under catomnav's own (``base_config``: JSON5 text), and how many Catom processes another host runs (``remote``,
    told in ``join_file``, awaited ``join_timeout`` seconds on top of the usual start-up time)."""

    listen: tuple[str, ...] = (LOOPBACK,)
    connect: tuple[str, ...] = ()
    base_config: str | None = None
    remote: int = 0
    join_file: str | None = None
    join_timeout: float = 600.0

    def __post_init__(self) -> None:
        if not self.listen:
            raise ValueError("the hub needs at least one endpoint to listen on")
        for endpoint in (*self.listen, *self.connect):
            check_endpoint(endpoint)
        if self.remote < 0:
            raise ValueError("--remote must be >= 0")
        if (self.remote > 0) != (self.join_file is not None):
            raise ValueError("--remote N and --join-file FILE go together")
        if not 0 < self.join_timeout <= 86_400:
            raise ValueError("the join timeout must be in (0, 86400] seconds")


def check_endpoint(endpoint: str) -> str:
    """A Zenoh endpoint catomnav can use: ``tcp/HOST:PORT`` (or ``tls/``, ``quic/``, ``udp/``), refused otherwise."""
    proto, sep, address = endpoint.partition("/")
    host, colon, port = address.rpartition(":")
    if (
        not sep
        or proto not in ("tcp", "tls", "quic", "udp")
        or not colon
        or not host
        or not port.isdigit()
        or int(port) > 65535
    ):
        raise ValueError(f"{endpoint!r} is not a Zenoh endpoint like tcp/192.168.1.10:7447")
    return endpoint


def remote_groups(groups: Sequence[Sequence[int]], mover: int, count: int) -> list[int]:
    """The ``count`` last process groups without the mobile Catom: those other hosts run (the mover's stays here)."""
    others = [k for k, ids in enumerate(groups) if mover not in ids]
    return others[len(others) - count :] if count else []


def local_locator(locators: Sequence[str]) -> str:
    """The locator this host's own processes connect to: a loopback one if the hub listens there, else the first."""
    return next((loc for loc in locators if "/127." in loc or "/[::1]" in loc), locators[0])


@dataclass(frozen=True)
class JoinTicket:
    """What another host needs to run its share of the Catoms: the hub, the groups with their logins, the host flags."""

    run: str
    hub: tuple[str, ...]  # the hub's locators
    hub_zid: str  # its Zenoh id (a relay knows the hub by it)
    host_args: tuple[str, ...]  # flags of every ``python -m MODULE`` but --connect and --ids
    groups: tuple[tuple[Credentials, tuple[int, ...]], ...]
    relay: Credentials  # a relay's login to the hub
    relay_zid: str  # the Zenoh id a relay takes (the hub knows it by it when the hub connects to the relay)
    upstream: Credentials  # the hub's login to a relay it connects to (``launch --connect``)
    module: str = NAVIGATION_HOST  # the Catom processes' program (``python -m MODULE``), one of ``HOST_MODULES``

    def to_json(self) -> dict[str, Any]:
        return {
            "format": JOIN_FORMAT,
            "version": JOIN_VERSION,
            "run": self.run,
            "hub": list(self.hub),
            "hub_zid": self.hub_zid,
            "host_args": list(self.host_args),
            "groups": [{"user": c.user, "password": c.password, "ids": list(ids)} for c, ids in self.groups],
            "relay": {"user": self.relay.user, "password": self.relay.password},
            "relay_zid": self.relay_zid,
            "upstream": {"user": self.upstream.user, "password": self.upstream.password},
            "module": self.module,
        }

    @classmethod
    def from_json(cls, data: Any, where: str) -> JoinTicket:
        try:
            if data["format"] != JOIN_FORMAT or data["version"] != JOIN_VERSION:
                raise ValueError(f"not a {JOIN_FORMAT} file of version {JOIN_VERSION}")
            groups = tuple(
                (Credentials.from_line(json.dumps(g).encode()), tuple(int(i) for i in g["ids"])) for g in data["groups"]
            )
            ticket = cls(
                run=str(data["run"]),
                hub=tuple(check_endpoint(str(h)) for h in data["hub"]),
                hub_zid=str(data["hub_zid"]),
                host_args=tuple(str(a) for a in data["host_args"]),
                groups=groups,
                relay=Credentials.from_line(json.dumps(data["relay"]).encode()),
                relay_zid=str(data["relay_zid"]),
                upstream=Credentials.from_line(json.dumps(data["upstream"]).encode()),
                module=str(data["module"]),
            )
            if ticket.module not in HOST_MODULES:
                raise ValueError(f"module {ticket.module!r} is none of {', '.join(HOST_MODULES)}")
        except (KeyError, TypeError, ValueError) as error:
            raise InputFileError(f"{where}: not a join file ({error})") from None
        if not ticket.hub or not ticket.groups:
            raise InputFileError(f"{where}: not a join file (no hub or no group)")
        return ticket

    def admission(self) -> Admission:
        """What the relay of the joining host admits: these groups, and the hub (by its Zenoh id, or its login when
        it connects to the relay)."""
        from ..messaging.admission import Member

        members = {c.user: Member(c, frozenset(ids)) for c, ids in self.groups}
        return Admission(self.run, members, upstream=self.hub_zid, upstream_login=self.upstream)


def write_ticket(path: str | os.PathLike[str], ticket: JoinTicket) -> None:
    """Write the join file with mode 0600 from its creation (it holds passwords), renamed into place when whole."""
    target = Path(path)
    temporary = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as out:
            json.dump(ticket.to_json(), out, indent=1)
            out.write("\n")
        os.replace(temporary, target)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


def read_ticket(path: str | os.PathLike[str]) -> JoinTicket:
    """The join file at ``path``: refused if others may read it (not 0600 or stricter), too large, or malformed."""
    where = os.fspath(path)
    try:
        mode = os.stat(where).st_mode & 0o777
    except OSError as error:
        raise InputFileError(f"{where}: cannot read the file ({error.strerror or error})") from None
    if mode & 0o077:
        raise InputFileError(f"{where}: the join file holds passwords and must be private (chmod 600), not {mode:o}")
    text = read_bounded(where, JOIN_FILE_BYTES, "join file").decode("utf-8", errors="replace")
    return JoinTicket.from_json(load_json(text, where, 4), where)


class ReportInbox:
    """What the Catom processes of other hosts send on their ``report`` keys, heard on the hub's session: one JSON
    object per put (bounded; a malformed one is dropped)."""

    def __init__(self, session: zenoh.Session, run: str, users: Sequence[str]) -> None:
        from ..messaging.admission import report_key

        self._inbox: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
        self._subscribers = [
            session.declare_subscriber(
                report_key(run, user), lambda sample, u=user: self._inbox.put((u, sample.payload.to_bytes()))
            )
            for user in users
        ]

    def get(self, timeout: float) -> tuple[str, dict[str, Any]] | None:
        """The next object and its sender, waiting up to ``timeout`` seconds; ``None`` if none came (or a bad one)."""
        try:
            user, data = self._inbox.get(timeout=max(0.0, timeout))
        except queue.Empty:
            return None
        try:
            sent = json.loads(data) if len(data) <= REPORT_BYTES else None
        except ValueError:
            return None
        return (user, sent) if isinstance(sent, dict) else None

    def close(self) -> None:
        for subscriber in self._subscribers:
            subscriber.undeclare()


class RemoteReports:
    """The end-of-run reports of the Catom processes of other hosts (``launch --remote``)."""

    def __init__(self, session: zenoh.Session, run: str, users: Sequence[str]) -> None:
        self.users = set(users)
        self._inbox = ReportInbox(session, run, users)
        self.reports: dict[str, dict[str, Any]] = {}

    def collect(self, timeout: float) -> None:
        """Take what arrived, waiting up to ``timeout`` seconds for one more report; a malformed one is ignored."""
        got = self._inbox.get(timeout)
        if got is not None and got[0] not in self.reports and isinstance(got[1].get("counter"), dict):
            self.reports[got[0]] = got[1]

    @property
    def missing(self) -> set[str]:
        return self.users - set(self.reports)

    def close(self) -> None:
        self._inbox.close()


class RemoteClock:
    """The round clock of the reconfiguration processes of other hosts (``reconfigure --remote``): each step on the
    process's ``clock`` key, each answer on its ``report`` key, in order (one publisher, one subscriber)."""

    def __init__(self, session: zenoh.Session, run: str, users: Sequence[str]) -> None:
        self.session, self.run = session, run
        self.answers = ReportInbox(session, run, users)

    def send(self, user: str, step: dict[str, Any]) -> None:
        from ..messaging.admission import clock_key

        self.session.put(clock_key(self.run, user), json.dumps(step).encode())

    def close(self) -> None:
        self.answers.close()


@dataclass(frozen=True)
class RunHub:
    """A run's closed hub on the endpoints of a ``HubNetwork``, with the logins of the processes of other hosts."""

    hub: ZenohHub
    admission: Admission
    remote: tuple[int, ...]  # the groups other hosts run
    relay_zid: str
    upstream: Credentials

    @classmethod
    def open(cls, run: str, groups: Sequence[Sequence[int]], remote: Sequence[int], network: HubNetwork, lease: int) -> RunHub:
        """The hub of run ``run``: one member per group, and a relay member for the ``remote`` groups if any."""
        from ..messaging.admission import fresh_zid
        from ..messaging.zenoh_transport import ZenohHub

        admission = Admission.for_groups(run, groups)
        relay_zid, upstream = fresh_zid(), Credentials.fresh(UPSTREAM_LOGIN)
        if remote:
            admission = admission.with_relay(RELAY, [f"p{k}" for k in remote], relay_zid)
        hub = ZenohHub(
            list(network.listen),
            routers=network.connect,
            lease_ms=lease,
            admission=admission,
            login=upstream if remote else None,
            base_config=network.base_config,
        )
        return cls(hub, admission, tuple(remote), relay_zid, upstream)

    @property
    def users(self) -> list[str]:
        """The members of the other hosts' processes."""
        return [f"p{k}" for k in self.remote]

    def invite(
        self, stack: ExitStack, groups: Sequence[Sequence[int]], host_args: Sequence[str], join_file: str, module: str
    ) -> None:
        """Write the join file of the remote groups, removed when ``stack`` closes (its passwords end with the run)."""
        ticket = JoinTicket(
            run=self.admission.run,
            hub=tuple(self.hub.locators),
            hub_zid=str(self.hub.session.info.zid()),
            host_args=tuple(host_args),
            groups=tuple((self.admission.credentials(f"p{k}"), tuple(groups[k])) for k in self.remote),
            relay=self.admission.credentials(RELAY),
            relay_zid=self.relay_zid,
            upstream=self.upstream,
            module=module,
        )
        write_ticket(join_file, ticket)
        stack.callback(Path(join_file).unlink, missing_ok=True)


def open_relay(ticket: JoinTicket, listen: Sequence[str], base_config: str | None = None) -> ZenohHub:
    """A relay on this host for the ticket's groups: it admits only them and logs in to the run's hub as ``relay``."""
    from ..messaging.zenoh_transport import ZenohHub

    return ZenohHub(
        list(listen),
        routers=ticket.hub,
        admission=ticket.admission(),
        login=ticket.relay,
        zid=ticket.relay_zid,
        base_config=base_config,
    )


ZENOH_CONFIG_BYTES = 1 * MIB


def read_zenoh_config(path: str | os.PathLike[str]) -> str:
    """The JSON5 text of a user's Zenoh config file, bounded and checked by Zenoh itself (``InputFileError`` if not)."""
    import zenoh

    where = os.fspath(path)
    text = read_bounded(where, ZENOH_CONFIG_BYTES, "Zenoh config").decode("utf-8", errors="replace")
    try:
        zenoh.Config.from_json5(text)
    except zenoh.ZError as error:
        raise InputFileError(f"{where}: not a Zenoh config ({' '.join(str(error).split())[:200]})") from None
    return text


def remote_locator(locators: Sequence[str]) -> str:
    """The hub locator another host connects to: the first that is not loopback, else the first."""
    return next((loc for loc in locators if "/127." not in loc and "/[::1]" not in loc), locators[0])


def join_run(
    ticket: JoinTicket, connect: str | None, status: Callable[[str], None] = lambda text: None
) -> list[tuple[int, str]]:
    """Run the ticket's Catom processes on this host until they end; returns each one's exit code and last errors.

    They connect to ``connect`` (a relay of this host, or the hub), by default to the hub the ticket names,
    and send their reports to the launcher over Zenoh. Ctrl-C or SIGTERM stops them all.
    """
    from .catom_processes import reap, start_host, wait_children

    where = connect or remote_locator(ticket.hub)
    children: list[Child] = []
    with ExitStack() as stack:
        workdir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="catomnav-join-")))
        stack.callback(reap, children)
        for k, (credentials, ids) in enumerate(ticket.groups):
            args = ["--connect", where, "--ids", format_ids(ids), *ticket.host_args]
            start_host(args, credentials, list(ids), workdir, k, children, ticket.module)
        status(f"{len(children)} Catom process(es) joined run {ticket.run} through {where}")
        wait_children(children, timeout=float("inf"))
        return [(int(child.proc.returncode), child.stderr_tail()) for child in children]


def relay_run(
    ticket: JoinTicket,
    listen: Sequence[str],
    base_config: str | None,
    timeout: float,
    status: Callable[[str], None] = lambda text: None,
) -> bool:
    """Relay the ticket's run until its world goes away; ``False`` if it did not come and go within ``timeout`` s."""
    from ..messaging import WORLD_ID
    from ..messaging.zenoh_transport import ZenohTransport

    with open_relay(ticket, listen, base_config) as relay, ZenohTransport(ticket.run, hub=relay) as watch:
        where = local_locator(relay.locators)
        status(f"relaying run {ticket.run} on {', '.join(relay.locators)}: catomnav join FILE --connect {where}")
        began = time.monotonic()
        if not watch.wait_alive({WORLD_ID}, timeout):
            return False
        return watch.wait_gone(WORLD_ID, max(0.0, timeout - (time.monotonic() - began)))
