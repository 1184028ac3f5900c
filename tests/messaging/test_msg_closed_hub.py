"""A closed hub over real Zenoh sessions on 127.0.0.1: outsiders cannot join, members cannot speak for others.

The intruder is always another OS process (``zenoh_intruder.py``), as a hostile local user's would be.
"""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from catomnav.messaging import (
    WORLD_ID,
    Message,
    MotionRequest,
    NeighbourReply,
    RunCommand,
    RunControl,
    encode,
)
from catomnav.messaging.admission import Admission, Credentials, data_key, dictionary_file, read_credentials
from catomnav.messaging.zenoh_transport import ZenohHub, ZenohTransport

INTRUDER = Path(__file__).with_name("zenoh_intruder.py")
WAIT_S = 5.0


def intrude(locator: str, action: str, credentials: Credentials | None, *puts: tuple[str, Message]) -> dict:
    """Run the intruder process with ``credentials`` (None: no login) on its stdin; its JSON answer."""
    args = [sys.executable, str(INTRUDER), locator, action, *(f"{key}={encode(msg).hex()}" for key, msg in puts)]
    line = credentials.to_line() if credentials else b""
    done = subprocess.run(args, input=line, capture_output=True, timeout=30, check=True)
    return json.loads(done.stdout)


@pytest.fixture
def run_id() -> str:
    return "t" + uuid.uuid4().hex[:12]


@pytest.fixture
def closed(run_id: str) -> Iterator[tuple[ZenohHub, Admission]]:
    """A hub closed to all but ``p0`` (node 1) and ``p1`` (nodes 2 and 3)."""
    admission = Admission.for_groups(run_id, [[1], [2, 3]])
    with ZenohHub(admission=admission) as hub:
        yield hub, admission


def test_a_client_without_the_runs_login_cannot_open_a_session(closed: tuple[ZenohHub, Admission]) -> None:
    hub, admission = closed
    member = admission.credentials("p0")
    assert intrude(hub.locator, "open", None) == {"opened": False}
    assert intrude(hub.locator, "open", Credentials("p0", "not-the-password")) == {"opened": False}
    assert intrude(hub.locator, "open", Credentials("p1", member.password)) == {"opened": False}  # another's password
    assert intrude(hub.locator, "open", Credentials("stranger", member.password)) == {"opened": False}
    assert intrude(hub.locator, "open", member)["opened"] is True


def test_a_member_hears_only_its_own_mailboxes(closed: tuple[ZenohHub, Admission], run_id: str) -> None:
    hub, admission = closed
    with ZenohTransport(run_id, hub=hub) as world_side:
        world = world_side.endpoint(WORLD_ID)
        keys = ["catomnav/**", data_key(run_id, 1, "*"), data_key(run_id, 2, "*")]  # everything, its own, another's
        spy = subprocess.Popen(
            [sys.executable, str(INTRUDER), hub.locator, "spy", *keys], stdin=subprocess.PIPE, stdout=subprocess.PIPE
        )
        assert spy.stdin is not None
        spy.stdin.write(admission.credentials("p0").to_line())
        spy.stdin.close()
        assert world_side.wait_alive({WORLD_ID}, WAIT_S)
        assert spy.stdout is not None and json.loads(spy.stdout.readline()) == {"listening": True}
        for _ in range(20):  # for a second, while the spy listens on catomnav/**
            for node in (1, 2, 3):
                world.send(RunControl(RunCommand.START, **world.envelope(node)))
            if spy.poll() is not None:
                break
            time.sleep(0.05)
        assert spy.wait(30) == 0
        heard = json.loads(spy.stdout.read())["heard"]
    assert heard and set(heard) == {data_key(run_id, 1, WORLD_ID)}  # node 1's mail only, however it asks


def test_forged_messages_in_another_nodes_name_are_never_delivered_or_are_counted(
    closed: tuple[ZenohHub, Admission], run_id: str
) -> None:
    hub, admission = closed
    with (
        ZenohTransport(run_id, hub=hub) as world_side,
        ZenohTransport(run_id, connect=hub.locator, credentials=admission.credentials("p1")) as module_side,
    ):
        world, node2 = world_side.endpoint(WORLD_ID), module_side.endpoint(2)
        assert world_side.wait_alive({WORLD_ID, 2}, WAIT_S)
        as_two = {"run": run_id, "sender": 2, "receiver": WORLD_ID}
        motion = MotionRequest(7, (1, 1, 1), (1, 1, 2), **as_two)
        stop = RunControl(RunCommand.STOP, **as_two)
        reply = NeighbourReply(1, (1, 1, 1), 0, 0, run=run_id, sender=3, receiver=2)
        spoofed = NeighbourReply(1, (1, 1, 1), 0, 0, run=run_id, sender=3, receiver=2)
        answer = intrude(
            hub.locator,
            "put",
            admission.credentials("p0"),  # a member: node 1's process
            (data_key(run_id, WORLD_ID, 2), motion),  # in node 2's name
            (data_key(run_id, WORLD_ID, 2), stop),
            (data_key(run_id, 2, 3), reply),  # in node 3's name
            (data_key(run_id, 2, WORLD_ID), reply),  # in the world's name
            (data_key(run_id, 2, 1), spoofed),  # on its own key, claiming node 3 inside
        )
        assert answer["opened"] is True
        assert node2.recv(WAIT_S) is None
        assert world.recv(0.5) is None
    assert module_side.counter.snapshot()["dropped"] == {"spoofed_sender": 1}
    assert world_side.counter.snapshot()["dropped"] == {}


def test_the_password_dictionary_is_private_and_gone_after_the_hub_opens(run_id: str) -> None:
    admission = Admission.for_groups(run_id, [[1]])
    with dictionary_file(admission) as path:
        assert stat.S_IMODE(path.stat().st_mode) == 0o600 and stat.S_IMODE(path.parent.stat().st_mode) == 0o700
        assert path.read_text() == f"p0:{admission.credentials('p0').password}\n"
        folder = path.parent
    assert not folder.exists()
    with ZenohHub(admission=admission) as hub:
        assert intrude(hub.locator, "open", admission.credentials("p0"))["opened"] is True  # read at open, not later


def test_two_runs_passwords_differ_and_a_login_travels_through_a_pipe(run_id: str) -> None:
    first, second = Admission.for_groups(run_id, [[1]]), Admission.for_groups(run_id, [[1]])
    assert first.credentials("p0") != second.credentials("p0")
    read_end, write_end = os.pipe()
    os.write(write_end, first.credentials("p0").to_line())
    os.close(write_end)
    assert read_credentials(read_end) == first.credentials("p0")
    os.close(read_end)
    with pytest.raises(ValueError, match="credentials"):
        Credentials.from_line(b"[1, 2]")


def test_a_login_of_one_run_does_not_open_another_runs_hub(run_id: str) -> None:
    ours, theirs = Admission.for_groups(run_id, [[1]]), Admission.for_groups(run_id + "x", [[1]])
    with ZenohHub(admission=ours) as our_hub, ZenohHub(admission=theirs) as their_hub:
        assert intrude(their_hub.locator, "open", ours.credentials("p0")) == {"opened": False}
        assert intrude(our_hub.locator, "open", ours.credentials("p0"))["opened"] is True
