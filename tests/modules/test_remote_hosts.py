"""Catom hosts on several machines, on loopback: a run split over two hosts through two routers counts as one host's.

The "other host" is this test process: the launcher runs as ``catomnav launch`` in a child process (host A,
its hub a router on one loopback port); a relay (``open_relay``, a second router on another loopback port,
connected to the first) and the joined Catom processes (``join_run``) stand for host B.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest
import zenoh

from catomnav.cli import main
from catomnav.messaging.admission import Admission, Credentials, data_key, report_key
from catomnav.messaging.zenoh_transport import ZenohHub, client_config
from catomnav.runners.remote_hosts import (
    RECONFIGURATION_HOST,
    JoinTicket,
    join_run,
    open_relay,
    read_ticket,
    write_ticket,
)
from catomnav.sim.input_files import InputFileError

LAUNCH = ["--scenario", "paper-3mm", "--processes", "4", "--seed", "3", "--json"]


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def launch(*extra: str) -> subprocess.Popen[str]:
    argv = [sys.executable, "-m", "catomnav", "launch", *LAUNCH, *extra]
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for(path: Path, proc: subprocess.Popen[str], timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None, proc.communicate()[1]
        assert time.monotonic() < deadline, "the launcher wrote no join file"
        time.sleep(0.1)


def counts(result: dict) -> tuple:
    return result["success"], result["path"], result["steps"], result["messages"], result["processes"]


def run_split(proc: subprocess.Popen[str], join_file: Path, relay_port: int, check, timeout: float) -> tuple[dict, str]:
    """Host B's part of a split run: wait for the launcher's join file, check its ticket (``check`` may hand
    back another), join through a relay linked to host A's hub; the launcher's JSON and stderr once both ended well."""
    try:
        wait_for(join_file, proc)
        ticket = check(read_ticket(join_file))
        with open_relay(ticket, [f"tcp/127.0.0.1:{relay_port}"]):  # host B's router, linked to host A's
            ended = join_run(ticket, f"tcp/127.0.0.1:{relay_port}")
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert [code for code, _ in ended] == [0, 0], ended
    assert proc.returncode == 0, err
    return json.loads(out), err


@pytest.mark.parametrize("dials", ["relay-to-hub", "hub-to-relay"])
def test_a_run_over_two_hosts_through_two_loopback_routers_counts_as_one_host(tmp_path, capsys, dials):
    assert main(["launch", *LAUNCH]) == 0
    alone = json.loads(capsys.readouterr().out)
    join_file = tmp_path / "run.join"
    hub_port, relay_port = free_port(), free_port()
    extra = ["--connect", f"tcp/127.0.0.1:{relay_port}"] if dials == "hub-to-relay" else []
    proc = launch(
        "--listen", f"tcp/127.0.0.1:{hub_port}", "--remote", "2", "--join-file", str(join_file), "--join-timeout", "60", *extra
    )

    def check(ticket: JoinTicket) -> JoinTicket:
        assert os.stat(join_file).st_mode & 0o777 == 0o600
        assert ticket.hub == (f"tcp/127.0.0.1:{hub_port}",) and len(ticket.groups) == 2
        if dials == "hub-to-relay":  # host B cannot reach host A: only the hub's link to the relay carries the run
            return replace(ticket, hub=(f"tcp/127.0.0.1:{free_port()}",))
        return ticket

    split, _ = run_split(proc, join_file, relay_port, check, timeout=120)
    assert len(split["pids"]) == 2 and split["processes"] == 4  # two processes here, two on "host B"
    assert counts(split) == counts(alone)
    assert split["messages"]["total"] == alone["messages"]["total"] > 0
    assert not join_file.exists()  # its passwords end with the run


def test_the_relay_admits_only_the_joined_processes_each_for_its_own_catoms(tmp_path):
    run = "rtestrelay01"
    full = Admission.for_groups(run, [[0], [1], [2]]).with_relay("relay", ["p1", "p2"])
    heard: list[str] = []
    with ZenohHub(admission=full) as hub:
        hub.session.declare_subscriber(data_key(run, 0, "*"), lambda s: heard.append(s.payload.to_string()))
        hub.session.declare_subscriber(report_key(run, "p1"), lambda s: heard.append("report " + s.payload.to_string()))
        ticket = JoinTicket(
            run,
            tuple(hub.locators),
            str(hub.session.info.zid()),
            (),
            ((full.credentials("p1"), (1,)), (full.credentials("p2"), (2,))),
            full.credentials("relay"),
            "1234abcd" * 4,
            Credentials.fresh("hub"),
        )
        with open_relay(ticket, ["tcp/127.0.0.1:0"]) as relay:
            time.sleep(0.5)
            for user, sender in (("p1", 1), ("p2", 1), ("p1", 0)):
                conf = client_config(relay.locator, credentials=full.credentials(user))
                with zenoh.open(zenoh.Config.from_json5(conf)) as s:
                    time.sleep(0.3)
                    s.put(data_key(run, 0, sender), f"{user} as {sender}")
                    s.put(report_key(run, user), user)
                    time.sleep(0.3)
            with pytest.raises(zenoh.ZError):
                zenoh.open(zenoh.Config.from_json5(client_config(relay.locator, timeout_s=1.0)))
            stranger = Credentials.fresh("p1")  # a right name with a wrong password
            with pytest.raises(zenoh.ZError):
                zenoh.open(zenoh.Config.from_json5(client_config(relay.locator, credentials=stranger, timeout_s=1.0)))
    assert heard.count("p1 as 1") == 1 and "p2 as 1" not in heard and "p1 as 0" not in heard
    assert "report p1" in heard and "report p2" not in heard  # p2's report key is not p1's to hear here, nor forged


def test_a_join_file_others_may_read_is_refused(tmp_path):
    full = Admission.for_groups("rtestjoin001", [[0], [1]]).with_relay("relay", ["p1"])
    groups = ((full.credentials("p1"), (1,)),)
    relay = full.credentials("relay")
    ticket = JoinTicket("rtestjoin001", ("tcp/127.0.0.1:7447",), "abc", (), groups, relay, "ab" * 16, Credentials.fresh("hub"))
    path = tmp_path / "run.join"
    write_ticket(path, ticket)
    assert os.stat(path).st_mode & 0o777 == 0o600 and read_ticket(path) == ticket
    path.chmod(0o644)
    with pytest.raises(InputFileError, match="chmod 600"):
        read_ticket(path)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--transport", "memory", "--listen", "tcp/127.0.0.1:7447"], "go with --transport zenoh"),
        (["--listen", "localhost"], "not a Zenoh endpoint"),
        (["--remote", "2"], "go together"),
        (["--remote", "40", "--join-file", "{tmp}/j"], "only 29 Catom process(es) besides"),
        (["--zenoh-config", "{tmp}/bad.json5"], "not a Zenoh config"),
    ],
)
def test_bad_network_options_exit_2_with_one_line(capsys, tmp_path, argv, message):
    (tmp_path / "bad.json5").write_text("{ mode: 'nonsense' }")
    code = main(["launch", *(a.format(tmp=tmp_path) for a in argv)])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "j").exists()


RECONFIGURE = ["--scenario", "tower-to-row", "--transport", "zenoh", "--processes", "3", "--json"]


def reconfiguration_counts(result: dict) -> tuple:
    messages = result["messages"]
    return result["success"], result["rounds"], result["motions"], messages["total"], messages["bytes"], messages["by_kind"]


def test_a_reconfiguration_over_two_hosts_through_two_loopback_routers_counts_as_one_host(tmp_path, capsys):
    assert main(["reconfigure", "--scenario", "tower-to-row", "--json"]) == 0
    alone = json.loads(capsys.readouterr().out)
    join_file = tmp_path / "run.join"
    hub_port, relay_port = free_port(), free_port()
    argv = [sys.executable, "-m", "catomnav", "reconfigure", *RECONFIGURE, "--listen", f"tcp/127.0.0.1:{hub_port}"]
    argv += ["--remote", "2", "--join-file", str(join_file), "--join-timeout", "60"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def check(ticket: JoinTicket) -> JoinTicket:
        assert ticket.module == RECONFIGURATION_HOST and len(ticket.groups) == 2
        return ticket

    split, err = run_split(proc, join_file, relay_port, check, timeout=300)
    assert reconfiguration_counts(split) == reconfiguration_counts(alone)
    assert alone["success"] and split["messages"]["total"] > 0
    assert "catomnav join" in err and not join_file.exists()


def test_a_join_file_naming_another_program_is_refused(tmp_path):
    full = Admission.for_groups("rtestjoin002", [[0], [1]]).with_relay("relay", ["p1"])
    ticket = JoinTicket(
        "rtestjoin002", ("tcp/127.0.0.1:7447",), "abc", (), ((full.credentials("p1"), (1,)),),
        full.credentials("relay"), "ab" * 16, Credentials.fresh("hub"),
    )  # fmt: skip
    path = tmp_path / "run.join"
    write_ticket(path, replace(ticket, module="os"))
    with pytest.raises(InputFileError, match="module 'os' is none of"):
        read_ticket(path)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--listen", "tcp/127.0.0.1:7447"], "go with --transport zenoh"),
        (["--transport", "zenoh", "--listen", "tcp/127.0.0.1:7447"], "go with --processes N"),
        (["--transport", "zenoh", "--processes", "2", "--remote", "3", "--join-file", "{tmp}/j"], "only 2 Catom process(es)"),
    ],
)
def test_bad_network_options_of_reconfigure_exit_2_with_one_line(capsys, tmp_path, argv, message):
    code = main(["reconfigure", "--scenario", "move-one-step", *(a.format(tmp=tmp_path) for a in argv)])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "j").exists()
