"""Who may join a run's Zenoh hub, and for which nodes each member may speak.

A closed hub admits only sessions that log in with Zenoh's user-password authentication; each
member (one per Catom process) gets its own user name and a fresh random password. Zenoh's access
control then lets a member put only messages whose key names one of its own nodes as sender
(``catomnav/<run>/to/<receiver>/from/<sender>``), subscribe only to its own nodes' mailboxes,
receive only what is addressed to them, and declare liveliness tokens only for its own nodes. The
hub's own session (the world, in the launcher) is local to the router and not restricted.

The password dictionary is written to a private directory (0700, file 0600) only for the moment the
hub opens: Zenoh reads it then, and it is removed at once. Passwords travel to Catom processes
through an inherited pipe (``Credentials.to_line``), never on a command line or in a file.

Catom processes of another host (``runners.remote_hosts``) log in with their own member's password,
given to that host in a join file of mode 0600. They reach the hub directly or through a relay of
their host: a router that admits only them (``relay_side``), with the same rules, and logs in to the
hub as a member that speaks for their nodes only (``with_relay``). The hub does not log in to the
relay; the relay knows it by its Zenoh id (``upstream``). When the hub connects to the relay instead
(``launch --connect``), it logs in to the relay (``upstream_login``), and knows the relay by the Zenoh
id the launcher chose for it (the relay member's ``zid``). At its end such a process sends its report
on its own ``report`` key, which only it (and its relay) may put; a reconfiguration process of another
host also answers every step of the round clock there, and hears the steps on its own ``clock`` key.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import tempfile
from collections.abc import Collection, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

KEY_PREFIX = "catomnav"
PASSWORD_BYTES = 24  # 192 random bits per member
MAX_LINE_BYTES = 4096  # a credentials line longer than this is refused unread


def data_key(run: str, receiver: int | str, sender: int | str) -> str:
    """Key expression of a message from ``sender`` to ``receiver``'s mailbox in run ``run`` (``"*"``: any)."""
    return f"{KEY_PREFIX}/{run}/to/{receiver}/from/{sender}"


def gone_key(run: str, node_id: int | str) -> str:
    """Key expression of the launcher's token saying node ``node_id`` never came up (``"*"``: any)."""
    return f"{KEY_PREFIX}/{run}/gone/{node_id}"


def report_key(run: str, user: str) -> str:
    """Key expression of the report a Catom process of another host sends the launcher at its end (``"*"``: any)."""
    return f"{KEY_PREFIX}/{run}/report/{user}"


def clock_key(run: str, user: str) -> str:
    """Key expression of the round clock's steps the launcher sends a reconfiguration process of another host."""
    return f"{KEY_PREFIX}/{run}/clock/{user}"


def alive_key(run: str, node_id: int | str) -> str:
    """Key expression of node ``node_id``'s liveliness token (``"*"``: every node of the run)."""
    return f"{KEY_PREFIX}/{run}/alive/{node_id}"


def fresh_zid() -> str:
    """A random Zenoh id (128 bits in hex; Zenoh refuses a leading 0): one a relay takes, known to the hub before."""
    return format(secrets.randbits(127) | (1 << 127), "032x")


@dataclass(frozen=True)
class Credentials:
    """One member's login: what a client session gives the hub."""

    user: str
    password: str

    @classmethod
    def fresh(cls, user: str) -> Credentials:
        return cls(user, secrets.token_hex(PASSWORD_BYTES))

    def to_line(self) -> bytes:
        """One line of JSON, for a pipe."""
        return json.dumps({"user": self.user, "password": self.password}).encode() + b"\n"

    @classmethod
    def from_line(cls, line: bytes) -> Credentials:
        """The inverse of ``to_line``; ``ValueError`` if the line is not one."""
        try:
            data = json.loads(line)
            user, password = data["user"], data["password"]
        except (ValueError, TypeError, KeyError) as error:
            raise ValueError("not a credentials line") from error
        if not (isinstance(user, str) and isinstance(password, str) and user and password):
            raise ValueError("not a credentials line")
        return cls(user, password)

    def auth_config(self) -> dict[str, Any]:
        """The ``transport.auth`` section of a client session's config."""
        return {"usrpwd": {"user": self.user, "password": self.password}}


@dataclass(frozen=True)
class Member:
    """A member's login, the nodes it speaks for (``None``: any node of the run), and the members whose end-of-run
    reports it may send besides its own (a relay's)."""

    credentials: Credentials
    nodes: frozenset[int] | None
    reports: frozenset[str] = frozenset()
    zid: str | None = None  # also known by this Zenoh id: a relay the hub connects to (it cannot log in then)


UPSTREAM = "upstream"  # a relay's name for the launcher's hub, known by its Zenoh id (it does not log in to the relay)


@dataclass(frozen=True)
class Admission:
    """The members of run ``run``'s hub; a relay's admission also names the ``upstream`` hub's Zenoh id."""

    run: str
    members: Mapping[str, Member]
    upstream: str | None = None
    upstream_login: Credentials | None = None  # the hub's login, when it connects to the relay itself

    @classmethod
    def for_groups(cls, run: str, groups: Sequence[Collection[int]]) -> Admission:
        """One member per group of nodes (``p0``, ``p1``, ...), each with a fresh password."""
        members = {f"p{k}": Member(Credentials.fresh(f"p{k}"), frozenset(ids)) for k, ids in enumerate(groups)}
        return cls(run, members)

    @classmethod
    def for_sessions(cls, run: str, sessions: int) -> Admission:
        """``sessions`` members that may each speak for any node (sessions of one process: one trust domain)."""
        return cls(run, {f"s{k}": Member(Credentials.fresh(f"s{k}"), None) for k in range(sessions)})

    def credentials(self, user: str) -> Credentials:
        return self.members[user].credentials

    def dictionary(self) -> str:
        """The hub's password dictionary: ``user:password`` lines."""
        logins = [m.credentials for m in self.members.values()] + ([self.upstream_login] if self.upstream_login else [])
        return "".join(f"{c.user}:{c.password}\n" for c in logins)

    def access_control(self) -> dict[str, Any]:
        """Zenoh's ``access_control`` section: deny by default, allow each member its own nodes' traffic."""
        rules: list[dict[str, Any]] = []
        policies = []
        for user, member in self.members.items():
            own = ["*"] if member.nodes is None else [str(n) for n in sorted(member.nodes)]
            mine = _member_rules(self.run, user, own, sorted({user, *member.reports}))
            rules.extend(mine)
            known = [user] + ([f"{user}-zid"] if member.zid else [])
            policies.append({"rules": [r["id"] for r in mine], "subjects": known})
        subjects: list[dict[str, Any]] = [{"id": user, "usernames": [user]} for user in self.members]
        subjects += [{"id": f"{user}-zid", "zids": [m.zid]} for user, m in self.members.items() if m.zid]
        if self.upstream is not None:
            up = _upstream_rules(self.run)
            rules.extend(up)
            subjects.append({"id": UPSTREAM, "zids": [self.upstream]})
            known = [UPSTREAM]
            if self.upstream_login is not None:
                subjects.append({"id": f"{UPSTREAM}-login", "usernames": [self.upstream_login.user]})
                known.append(f"{UPSTREAM}-login")
            policies.append({"rules": [r["id"] for r in up], "subjects": known})
        return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}

    def with_relay(self, user: str, remote: Collection[str], zid: str | None = None) -> Admission:
        """This admission and a relay member ``user`` that speaks for the nodes of the members ``remote`` and sends
        their reports: the router of another host, through which those members join, known by its login or, when
        the hub connects to it, by its Zenoh id ``zid`` (see ``runners.remote_hosts``)."""
        nodes = frozenset().union(*(self.members[m].nodes or () for m in remote))
        relay = Member(Credentials.fresh(user), nodes, frozenset(remote), zid)
        return Admission(self.run, {**self.members, user: relay})


def _member_rules(run: str, user: str, own: list[str], reports: list[str]) -> list[dict[str, Any]]:
    """What member ``user`` of ``run`` may do, ``own`` being its node ids (or ``["*"]``), ``reports`` the members
    whose reports it may send."""

    def rule(name: str, messages: list[str], flow: str, keys: list[str]) -> dict[str, Any]:
        return {"id": f"{user}-{name}", "messages": messages, "flows": [flow], "permission": "allow", "key_exprs": keys}

    everyone = [alive_key(run, "*"), gone_key(run, "*")]
    clocks = [clock_key(run, r) for r in reports]  # a reconfiguration process of another host hears its clock there
    return [
        rule("send", ["put"], "ingress", [data_key(run, "*", n) for n in own]),
        # the clock keys join these two rules: in rules of their own, they stopped a member hearing its mailboxes
        rule("receive", ["put"], "egress", [data_key(run, n, "*") for n in own] + clocks),
        rule("mailbox", ["declare_subscriber"], "ingress", [data_key(run, n, "*") for n in own] + clocks),
        # a client's publisher sends only once it knows a subscriber: it must hear of the others' mailboxes
        rule("peers", ["declare_subscriber"], "egress", [data_key(run, "*", "*")]),
        rule("token", ["liveliness_token"], "ingress", [alive_key(run, n) for n in own]),
        rule("watch", ["declare_liveliness_subscriber", "liveliness_query"], "ingress", everyone),
        rule("seen", ["liveliness_token", "declare_liveliness_subscriber", "liveliness_query", "reply"], "egress", everyone),
        rule("report", ["put"], "ingress", [report_key(run, r) for r in reports]),
        rule("reported", ["declare_subscriber"], "egress", [report_key(run, r) for r in reports]),
    ]


def _upstream_rules(run: str) -> list[dict[str, Any]]:
    """What a relay lets the launcher's hub do: anything within the run's keys, both ways."""
    messages = ["put", "declare_subscriber", "liveliness_token", "declare_liveliness_subscriber", "liveliness_query", "reply"]
    keys = [f"{KEY_PREFIX}/{run}/**"]
    return [
        {
            "id": f"{UPSTREAM}-all",
            "messages": messages,
            "flows": ["ingress", "egress"],
            "permission": "allow",
            "key_exprs": keys,
        }
    ]


@contextmanager
def dictionary_file(admission: Admission) -> Iterator[Path]:
    """The admission's password dictionary in a private directory, removed when the block ends."""
    folder = Path(tempfile.mkdtemp(prefix="catomnav-hub-"))  # mkdtemp makes it 0700
    try:
        path = folder / "users"
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as out:
            out.write(admission.dictionary())
        yield path
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def read_credentials(fd: int) -> Credentials:
    """Read one credentials line from the pipe ``fd`` (bounded); ``ValueError`` if there is none."""
    data = b""
    while not data.endswith(b"\n") and len(data) <= MAX_LINE_BYTES:
        chunk = os.read(fd, MAX_LINE_BYTES + 1 - len(data))
        if not chunk:
            break
        data += chunk
    if len(data) > MAX_LINE_BYTES:
        raise ValueError("the credentials line is too long")
    return Credentials.from_line(data)
