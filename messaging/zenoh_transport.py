"""Zenoh transport: Catoms in separate processes (or hosts), in a star around a router hub.

Topology (docs/protocol.md §5): one ``ZenohHub`` session in mode ``router`` listens on a
loopback TCP port; every ``ZenohTransport`` is a ``client`` session connected to it (or borrows the
hub's own session, for the process that runs the hub). Multicast scouting is off, so nothing is
heard that was not configured. A hub opened with an ``Admission`` is closed: only its members log
in, each speaking only for its own nodes (see ``admission.py``). For several hosts, each host runs
a hub on its LAN address and names the other hubs in ``routers``; actors stay clients of their own
host's hub (such hubs are open: closing them is not done yet).

Key expressions carry the run id, so two runs on one hub never hear each other:

- ``catomnav/<run>/to/<id>/from/<sender>``: messages for node ``id`` (one subscriber per endpoint, on
  ``.../to/<id>/from/*``); a message whose decoded sender is not the key's is dropped (``SPOOFED``), and on
  a closed hub (``admission``, see ``admission.py``) a session may only put keys naming its own nodes;
- ``catomnav/<run>/gone/<id>``: a token the launcher declares for a node whose process died before
  the run started, so that nobody waits for it to come up (``wait_settled``);
- ``catomnav/<run>/alive/<id>``: the liveliness token of an endpoint. The hub drops the tokens of a
  session whose socket closes, so a SIGKILLed process is noticed within milliseconds; a hung one after
  its lease (``lease_ms``).

Zenoh calls our callbacks on its own threads: they only copy the payload into a thread-safe queue.
Decoding, validation and handlers run in the caller's thread, in ``dispatch``/``poll``/``recv``.
Sessions must be closed on every exit path (use ``with``): a process that exits with a callback
subscriber still declared hangs. Never fork a process after it opened a session; spawn instead.
"""

import json
import queue
import threading
import time
from collections.abc import Callable, Collection, Sequence
from types import TracebackType
from typing import Any, Self, cast

import zenoh

from .admission import Admission, Credentials, alive_key, data_key, dictionary_file, gone_key, report_key
from .loss import NO_LOSS, LossModel
from .messages import Message
from .transport import Endpoint, Handler, Transport
from .wire import DropReason

DEFAULT_LISTEN = "tcp/127.0.0.1:0"  # port 0: the OS picks a free port, the hub reports it
DEFAULT_LEASE_MS = 2000  # a hung (not crashed) process is declared gone after about this long
CONNECT_TIMEOUT_S = 10.0  # a client that cannot reach (or log in to) its hub by then fails to open
QUERY_TIMEOUT_S = 5.0
CONNECT_RETRY = {
    "period_init_ms": 500,
    "period_max_ms": 4000,
    "period_increase_factor": 2,
}  # a hub retries the routers it names
NOT_A_NODE = -1  # the sender of a key whose last chunk is not a node id: never a message's sender

DepartureCallback = Callable[[int], None]


def _as_list(endpoints: str | Sequence[str]) -> list[str]:
    return [endpoints] if isinstance(endpoints, str) else list(endpoints)


def _lease(lease_ms: int) -> dict[str, object]:
    # 4 keep-alives per lease; the lease a process advertises is what its watchers use to detect a hang
    return {"link": {"tx": {"lease": lease_ms, "keep_alive": 4}}}


def hub_config(
    listen: str | Sequence[str] = DEFAULT_LISTEN,
    routers: Sequence[str] = (),
    lease_ms: int = DEFAULT_LEASE_MS,
    admission: Admission | None = None,
    dictionary: str = "",
    login: Credentials | None = None,
    zid: str | None = None,
) -> str:
    """JSON5 config of a hub: a router on ``listen``, also connected to other hosts' hubs ``routers``.

    The other hubs are retried in the background for as long as the hub runs (``timeout_ms: -1`` without
    ``exit_on_failure``, every ``CONNECT_RETRY``), so hubs can start in any order.
    The admin space is readable so the hub can report the port it actually got (a closed hub's
    members may not query it). With ``admission``, only its members log in (passwords in the file
    ``dictionary``) and each may speak only for its own nodes. With ``login``, the hub logs in with
    it to the closed hubs among ``routers`` (a relay of another host, see ``runners.remote_hosts``);
    ``zid`` fixes its Zenoh id (a relay's, which the hub it serves knows in advance).
    """
    conf: dict[str, Any] = {
        "mode": "router",
        "listen": {"endpoints": _as_list(listen)},
        "connect": {"endpoints": list(routers), "timeout_ms": -1, "exit_on_failure": False, "retry": CONNECT_RETRY},
        "scouting": {"multicast": {"enabled": False}, "delay": 0},  # delay: open() would wait 0.5 s for scouting
        "adminspace": {"enabled": True, "permissions": {"read": True, "write": False}},
        "transport": _lease(lease_ms),
    }
    if zid is not None:
        conf["id"] = zid
    auth: dict[str, Any] = {}
    if admission is not None:
        auth["dictionary_file"] = dictionary
        conf["access_control"] = admission.access_control()
    if login is not None:
        auth |= login.auth_config()["usrpwd"]
    if auth:
        conf["transport"]["auth"] = {"usrpwd": auth}
    return json.dumps(conf)


def with_base(config: str, base: str | None) -> zenoh.Config:
    """``config`` (JSON) laid over the JSON5 text ``base`` (a user's Zenoh config file): every key catomnav sets
    wins, the rest of ``base`` (TLS, interfaces, buffers...) stays. ``ValueError`` if Zenoh refuses either."""
    if base is None:
        return zenoh.Config.from_json5(config)
    try:
        merged = zenoh.Config.from_json5(base)
        for key, value in _leaves(json.loads(config)):
            merged.insert_json5(key, json.dumps(value))
    except zenoh.ZError as error:
        raise ValueError(f"the Zenoh config is not valid: {error}") from None
    return merged


def _leaves(tree: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    """``(path, value)`` for the settings of ``tree``: objects are walked, everything else is a leaf (lists too)."""
    out: list[tuple[str, Any]] = []
    for key, value in tree.items():
        path = f"{prefix}{key}"
        out.extend(_leaves(value, path + "/") if isinstance(value, dict) and value else [(path, value)])
    return out


def client_config(
    connect: str | Sequence[str],
    lease_ms: int = DEFAULT_LEASE_MS,
    credentials: Credentials | None = None,
    timeout_s: float = CONNECT_TIMEOUT_S,
) -> str:
    """JSON5 config of an actor: a client of the hub(s) ``connect``, logging in with ``credentials`` if given.

    ``open`` retries until a hub admits it, for at most ``timeout_s`` seconds, then fails: a hub that
    is gone, or that refuses the login, never keeps a process waiting.
    """
    transport: dict[str, Any] = _lease(lease_ms)
    if credentials is not None:
        transport["auth"] = credentials.auth_config()
    conf = {
        "mode": "client",
        "connect": {"endpoints": _as_list(connect), "timeout_ms": round(1000 * timeout_s), "exit_on_failure": True},
        "scouting": {"multicast": {"enabled": False}},
        "transport": transport,
    }
    return json.dumps(conf)


class ZenohHub:
    """The router session at the centre of the star.

    Without ``admission`` it is open: any local process may join and several runs may share it (for
    tests and trusted set-ups). With one it is closed to all but the admission's members. ``login``
    is its own login to the closed hubs among ``routers``; ``base_config`` a user's Zenoh config
    (JSON5) under these settings (see ``with_base``).
    """

    def __init__(
        self,
        listen: str | Sequence[str] = DEFAULT_LISTEN,
        *,
        routers: Sequence[str] = (),
        lease_ms: int = DEFAULT_LEASE_MS,
        admission: Admission | None = None,
        login: Credentials | None = None,
        zid: str | None = None,
        base_config: str | None = None,
    ) -> None:
        self.admission = admission
        if admission is None:
            self.session = zenoh.open(with_base(hub_config(listen, routers, lease_ms, login=login, zid=zid), base_config))
        else:
            with dictionary_file(admission) as dictionary:  # read by open, removed right after
                config = hub_config(listen, routers, lease_ms, admission, str(dictionary), login, zid)
                self.session = zenoh.open(with_base(config, base_config))
        try:
            self.locators = self._listening_locators()
        except BaseException:
            self.session.close()
            raise

    @property
    def locator(self) -> str:
        """The endpoint clients connect to, with the real port (e.g. ``tcp/127.0.0.1:40371``)."""
        return self.locators[0]

    def _listening_locators(self) -> list[str]:
        """Ask the hub's own admin space where it listens: the only way to learn a port chosen by the OS."""
        zid = str(self.session.info.zid())
        for reply in self.session.get(f"@/{zid}/router", timeout=QUERY_TIMEOUT_S):
            if reply.ok is not None:
                locators = json.loads(reply.ok.payload.to_string()).get("locators") or []
                if locators:
                    return [str(locator) for locator in locators]
        raise RuntimeError("the Zenoh hub did not report where it listens")

    def close(self) -> None:
        """Close the router session (after the transports that borrow it). Idempotent."""
        if not self.session.is_closed():
            self.session.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


class ZenohEndpoint(Endpoint):
    """A node hosted in this process: a subscriber on its mailbox key and a liveliness token."""

    transport: "ZenohTransport"

    def __init__(self, transport: "ZenohTransport", node_id: int, handler: Handler | None) -> None:
        super().__init__(transport, node_id, handler)
        self.inbox: queue.SimpleQueue[tuple[int, bytes]] = queue.SimpleQueue()
        session = transport.session
        sink = self._to_dispatch if handler is not None else self._to_inbox
        # the subscriber exists before the token, so whoever sees this node alive can already reach it
        self._subscriber = session.declare_subscriber(data_key(transport.run, node_id, "*"), sink)
        try:
            self._token = session.liveliness().declare_token(alive_key(transport.run, node_id))
        except BaseException:
            self._subscriber.undeclare()
            raise

    def _to_inbox(self, sample: zenoh.Sample) -> None:
        self.inbox.put((key_sender(sample), sample.payload.to_bytes()))

    def _to_dispatch(self, sample: zenoh.Sample) -> None:
        self.transport.inbound.put((self, key_sender(sample), sample.payload.to_bytes()))

    def _transmit(self, receiver: int, data: bytes) -> None:
        self.transport.publisher(self.node_id, receiver).put(data)

    def accept_from(self, sender: int, data: bytes) -> Message | None:
        """``accept``, and drop (``SPOOFED``) a message whose sender is not the one its key names."""
        msg = self.accept(data)
        if msg is not None and msg.sender != sender:
            self.transport.counter.count_dropped(DropReason.SPOOFED)
            return None
        return msg

    def poll(self) -> Message | None:
        return self.recv(0.0)

    def recv(self, timeout: float | None = None) -> Message | None:
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            try:
                sender, data = self.inbox.get(timeout=remaining)
            except queue.Empty:
                return None
            msg = self.accept_from(sender, data)
            if msg is not None:
                return msg

    def release(self) -> None:
        """Withdraw the token (others see this node go) and the subscriber."""
        try:
            self._token.undeclare()
        finally:
            self._subscriber.undeclare()


def key_sender(sample: zenoh.Sample) -> int:
    """The sender a message's key names (``.../from/<sender>``), or ``NOT_A_NODE``."""
    chunk = str(sample.key_expr).rsplit("/", 1)[-1]
    return int(chunk) if chunk.isdigit() and len(chunk) <= 10 else NOT_A_NODE


class ZenohTransport(Transport):
    """One session of this process for run ``run``, hosting any number of endpoints.

    Give ``connect`` (the hub's locator) to open a client session, or ``hub`` to borrow the session
    of a hub running in this process (``lease_ms`` is then the hub's). A client logs in with
    ``credentials`` (a closed hub's member's) and fails to open if no hub admits it within
    ``connect_timeout`` seconds: start the hub first. ``on_departed`` is called on a
    Zenoh thread (keep it short); ``departed()`` offers the same ids through a queue. Close the
    transport from the thread that uses it, after the last ``dispatch``.
    """

    def __init__(
        self,
        run: str,
        *,
        connect: str | Sequence[str] | None = None,
        hub: ZenohHub | None = None,
        lease_ms: int = DEFAULT_LEASE_MS,
        on_departed: DepartureCallback | None = None,
        credentials: Credentials | None = None,
        connect_timeout: float = CONNECT_TIMEOUT_S,
        loss: LossModel = NO_LOSS,
    ) -> None:
        super().__init__(run, loss)
        if hub is not None and connect is None:
            self.session = hub.session
        elif connect is not None and hub is None:
            config = client_config(connect, lease_ms, credentials, connect_timeout)
            self.session = zenoh.open(zenoh.Config.from_json5(config))
        else:
            raise ValueError("give exactly one of connect= (a hub locator) or hub= (a hub in this process)")
        self._owns_session = hub is None
        self.inbound: queue.SimpleQueue[tuple[ZenohEndpoint, int, bytes]] = queue.SimpleQueue()
        self._departures: queue.SimpleQueue[int] = queue.SimpleQueue()
        self._on_departed = on_departed
        self._alive: set[int] = set()
        self._gone: set[int] = set()
        self._gone_tokens: list[zenoh.LivelinessToken] = []
        self._alive_changed = threading.Condition()
        self._publishers: dict[tuple[int, int], zenoh.Publisher] = {}
        self._publishers_lock = threading.Lock()
        try:
            self._liveliness = self.session.liveliness().declare_subscriber(
                alive_key(self.run, "*"), self._on_liveliness, history=True
            )
            self._gone_watch = self.session.liveliness().declare_subscriber(
                gone_key(self.run, "*"), self._on_gone, history=True
            )
        except BaseException:
            self._close_session()
            raise

    def _on_gone(self, sample: zenoh.Sample) -> None:
        node = key_sender(sample)
        if sample.kind == zenoh.SampleKind.PUT and node != NOT_A_NODE:
            with self._alive_changed:
                self._gone.add(node)
                self._alive_changed.notify_all()

    def declare_gone(self, node_id: int) -> None:
        """Tell every session of the run that ``node_id`` will never come up (its process died starting)."""
        self._gone_tokens.append(self.session.liveliness().declare_token(gone_key(self.run, node_id)))

    def wait_settled(self, ids: Collection[int], timeout: float) -> bool:
        """Wait until every id in ``ids`` is alive or declared gone; ``False`` if ``timeout`` seconds pass first."""
        wanted = set(ids)
        with self._alive_changed:
            return self._alive_changed.wait_for(lambda: wanted <= self._alive | self._gone, timeout)

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        node = str(sample.key_expr).rsplit("/", 1)[-1]
        if not node.isdigit():
            return
        node_id = int(node)
        with self._alive_changed:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(node_id)
                self._alive_changed.notify_all()
                return
            self._alive.discard(node_id)
            self._alive_changed.notify_all()
        self._departures.put(node_id)
        if self._on_departed is not None:
            self._on_departed(node_id)

    def publisher(self, sender: int, receiver: int) -> zenoh.Publisher:
        """The (cached) publisher from ``sender`` to ``receiver``'s mailbox; BLOCK congestion control so nothing is lost."""
        pub = self._publishers.get((sender, receiver))
        if pub is None:
            with self._publishers_lock:
                pub = self._publishers.get((sender, receiver))
                if pub is None:
                    pub = self.session.declare_publisher(
                        data_key(self.run, receiver, sender), congestion_control=zenoh.CongestionControl.BLOCK
                    )
                    self._publishers[sender, receiver] = pub
        return pub

    def dispatch(self, timeout: float | None = 0.0) -> int:
        """Wait up to ``timeout`` s (``None``: forever) for a message, then hand every queued one to its handler.

        Only what is queued when the batch starts is handled, so handlers that answer each other in this
        process cannot keep one call going forever.
        """
        try:
            first = self.inbound.get(timeout=timeout) if timeout is None or timeout > 0 else self.inbound.get_nowait()
        except queue.Empty:
            return 0
        backlog = self.inbound.qsize()
        handled = self._handle(*first)
        for _ in range(backlog):  # taken one by one: a handler that raises loses no other message
            try:
                item = self.inbound.get_nowait()
            except queue.Empty:
                break
            handled += self._handle(*item)
        return handled

    def _handle(self, endpoint: ZenohEndpoint, sender: int, data: bytes) -> int:
        if endpoint.closed:
            self.counter.count_dropped(DropReason.NO_RECEIVER)
            return 0
        msg = endpoint.accept_from(sender, data)
        if msg is None or endpoint.handler is None:
            return 0
        endpoint.handler(msg)
        return 1

    def alive(self) -> frozenset[int]:
        with self._alive_changed:
            return frozenset(self._alive)

    def wait_alive(self, ids: Collection[int], timeout: float) -> bool:
        wanted = set(ids)
        with self._alive_changed:
            return self._alive_changed.wait_for(lambda: wanted <= self._alive, timeout)

    def wait_gone(self, node_id: int, timeout: float) -> bool:
        """Wait until ``node_id`` is no longer alive; ``False`` if ``timeout`` seconds pass first."""
        with self._alive_changed:
            return self._alive_changed.wait_for(lambda: node_id not in self._alive, timeout)

    def send_report(self, user: str, report: dict[str, Any]) -> None:
        """Put this process's end-of-run report on member ``user``'s report key (a process of another host)."""
        self.session.put(report_key(self.run, user), json.dumps(report).encode())

    def departed(self, timeout: float | None = 0.0) -> int | None:
        try:
            return self._departures.get(timeout=timeout) if timeout is None or timeout > 0 else self._departures.get_nowait()
        except queue.Empty:
            return None

    def _open_endpoint(self, node_id: int, handler: Handler | None) -> Endpoint:
        # best effort against two sessions hosting one id (each message would arrive twice): what this
        # session has heard, and what the hub knows now (the history may not have arrived yet)
        if node_id in self.alive() or any(
            reply.ok is not None
            for reply in self.session.liveliness().get(alive_key(self.run, node_id), timeout=QUERY_TIMEOUT_S)
        ):
            raise ValueError(f"node {node_id} of run {self.run!r} is already hosted by another session")
        return ZenohEndpoint(self, node_id, handler)

    def _close_endpoint(self, endpoint: Endpoint) -> None:
        if not self.session.is_closed():
            cast(ZenohEndpoint, endpoint).release()

    def _shutdown(self) -> None:
        try:
            if not self.session.is_closed():
                for pub in self._publishers.values():
                    pub.undeclare()
                for token in self._gone_tokens:
                    token.undeclare()
                self._gone_watch.undeclare()
                self._liveliness.undeclare()
        finally:
            self._publishers.clear()
            self._close_session()

    def _close_session(self) -> None:
        if self._owns_session and not self.session.is_closed():
            self.session.close()
