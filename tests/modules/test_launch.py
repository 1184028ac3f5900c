"""``catomnav launch`` over real Zenoh sessions on 127.0.0.1: Catom processes started with subprocess, never forked."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from catomnav.messaging import WORLD_ID, MotionRequest, NeighbourQuery, NeighbourReply, RunCommand, RunControl, encode
from catomnav.messaging.zenoh_transport import data_key
from catomnav.runners.launch import Launcher, LaunchError
from catomnav.runners.launch_config import LaunchConfig
from catomnav.runners.launch_result import LaunchResult
from catomnav.sim.faults import DeadModule
from catomnav.sim.lattice import neighbours

CLI = [sys.executable, "-m", "catomnav"]
JSON_KEYS = {"success", "motions", "path", "messages", "processes", "pids", "wall_s"}


def gone(pid: int) -> bool:
    """No such process, or only its zombie (it has exited)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return True
    return state in ("Z", "X")


def processes_with(text: str) -> list[int]:
    """Live processes whose command line contains ``text``."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if text in entry.joinpath("cmdline").read_bytes().replace(b"\0", b" ").decode() and not gone(int(entry.name)):
                    found.append(int(entry.name))
            except OSError:
                continue
    return found


def children_of(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if int(entry.joinpath("stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(entry.name))
            except (OSError, IndexError, ValueError):
                continue
    return out


def comparable(result: LaunchResult) -> dict[str, Any]:
    """What must not depend on the transport (drops differ: in memory a message to a dead module is a drop)."""
    counts = {k: v for k, v in result.messages.items() if k != "dropped"}
    return {"path": result.path, "steps": result.steps, "denied": result.denied, "faults": result.faults, "counts": counts}


def launch(policy: Path, **settings: Any) -> Launcher:
    return Launcher(LaunchConfig(policy=str(policy), **settings))


def test_cli_json_per_catom_over_zenoh_is_the_memory_run(policy_file: Path) -> None:
    args = [*CLI, "launch", "--scenario", "paper-3mm", "--policy", str(policy_file), "--seed", "3", "--json"]
    zenoh = subprocess.run(args, capture_output=True, text=True, timeout=120)
    memory = subprocess.run([*args, "--transport", "memory"], capture_output=True, text=True, timeout=60)
    assert zenoh.returncode in (0, 1), zenoh.stderr
    out, ref = json.loads(zenoh.stdout), json.loads(memory.stdout)
    assert JSON_KEYS <= out.keys()
    assert set(out["messages"]) >= {"total", "module_to_module", "world", "by_kind"}
    assert out["processes"] == 30 and len(set(out["pids"])) == 30 and os.getpid() not in out["pids"]
    assert isinstance(out["wall_s"], float) and out["motions"] == len(out["path"]) - 1
    assert zenoh.returncode == (0 if out["success"] else 1) == memory.returncode
    assert out["path"] == ref["path"] and out["messages"] == ref["messages"]
    assert ref["processes"] == 1 and ref["pids"] != out["pids"]
    assert all(gone(pid) for pid in out["pids"])
    assert out["decision_ms"]["count"] == out["steps"] > 0


@pytest.mark.parametrize(("kind", "processes"), [("module", 3), ("cell", 2)])
def test_several_catoms_per_process_with_faults_match_memory(policy_file: Path, kind: str, processes: int) -> None:
    settings = {"faults": 2, "kind": kind, "seed": 2, "max_steps": 30}
    zenoh = launch(policy_file, processes=processes, **settings).run()
    memory = launch(policy_file, transport="memory", **settings).run()
    assert comparable(zenoh) == comparable(memory)
    assert zenoh.processes == processes and all(gone(pid) for pid in zenoh.pids)
    assert len(zenoh.memory_kb) == processes


def test_two_runs_at_once_ignore_each_other(policy_file: Path) -> None:
    runs = {seed: launch(policy_file, processes=2, seed=seed, max_steps=20) for seed in (4, 5)}
    ours, theirs = runs[4], runs[5]

    def inject(event: str, launcher: Launcher) -> None:
        """Bytes of the other run, put on our mover's mailbox: decoded, dropped, counted."""
        if event == "ready":
            mover = launcher.authority.mover if launcher.authority else 1
            foreign = encode(NeighbourQuery(1, run=theirs.run_id, sender=2, receiver=mover))
            assert launcher.hub is not None
            launcher.hub.session.put(data_key(ours.run_id, mover, 2), foreign)

    ours.on_event = inject
    results: dict[int, LaunchResult] = {}
    errors: list[BaseException] = []

    def go(seed: int) -> None:
        try:
            results[seed] = runs[seed].run()
        except BaseException as error:  # reported below, in the test's thread
            errors.append(error)

    threads = [threading.Thread(target=go, args=(seed,)) for seed in runs]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(120)
    assert not errors, errors
    for seed, result in results.items():
        assert comparable(result) == comparable(launch(policy_file, transport="memory", seed=seed, max_steps=20).run())
    assert results[4].messages["dropped"] == {"foreign_run": 1} and results[5].messages["dropped"] == {}


def test_a_killed_catom_process_becomes_a_dead_module(policy_file: Path) -> None:
    launcher = launch(policy_file, processes=5, seed=0)
    killed: list[int] = []

    def kill_a_neighbour(event: str, launcher: Launcher) -> None:
        if event != "motion" or killed or launcher.authority is None:
            return
        world, mover = launcher.authority.world, launcher.authority.mover
        around = {world.module_at(n) for n in neighbours(world.cell_of(mover))}
        others = [c for c in launcher.children if mover not in c.ids]
        victim = max(others, key=lambda c: len(around & set(c.ids)))  # one that hosts a neighbour, if any does
        victim.proc.send_signal(signal.SIGKILL)
        killed.extend(victim.ids)
        transport = launcher.authority.endpoint.transport
        deadline = time.monotonic() + 5.0
        while set(killed) & transport.alive() and time.monotonic() < deadline:  # the world waits: still mid-run
            time.sleep(0.005)

    launcher.on_event = kill_a_neighbour
    result = launcher.run()
    assert killed and sorted(result.departed) == sorted(killed)
    assert result.motions >= 1 and result.steps >= 2
    assert launcher.authority is not None
    assert {DeadModule(m) for m in killed} <= set(launcher.authority.world.faults)
    assert len(result.pids) == 5 and all(gone(pid) for pid in result.pids)


def test_losing_the_mobile_catom_ends_the_run_with_an_error(policy_file: Path) -> None:
    launcher = launch(policy_file, processes=3, seed=0)

    def kill_the_mover(event: str, launcher: Launcher) -> None:
        if event == "ready" and launcher.authority is not None:
            mover = launcher.authority.mover
            next(c for c in launcher.children if mover in c.ids).proc.send_signal(signal.SIGKILL)

    launcher.on_event = kill_the_mover
    with pytest.raises(LaunchError, match="mobile Catom"):
        launcher.run()
    assert launcher.children and all(gone(c.proc.pid) for c in launcher.children)


COMPARE_ZENOH = ["compare", "--transport", "zenoh", "--faults", "0", "--methods", "rl", "--episodes", "1", "--processes", "5"]


@pytest.mark.parametrize(
    ("command", "signum"),
    [(["launch"], signal.SIGINT), (["launch"], signal.SIGTERM), (COMPARE_ZENOH, signal.SIGINT)],
)
def test_interrupting_a_command_over_zenoh_leaves_no_process(policy_file: Path, command: list[str], signum: int) -> None:
    cli = subprocess.Popen(
        [*CLI, *command, "--policy", str(policy_file)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        deadline = time.monotonic() + 60
        while len(children_of(cli.pid)) < 5 and time.monotonic() < deadline:
            time.sleep(0.02)
        spawned = children_of(cli.pid)
        assert len(spawned) >= 5, "the launcher did not start its Catom processes"
        cmdline = Path(f"/proc/{spawned[0]}/cmdline").read_bytes().split(b"\0")
        locator = cmdline[cmdline.index(b"--connect") + 1].decode()
        cli.send_signal(signum)
        _, err = cli.communicate(timeout=30)
    finally:
        if cli.poll() is None:
            cli.kill()
    assert cli.returncode == 130 and "interrupted" in err
    assert processes_with(f"--connect {locator} ") == []
    assert all(gone(pid) for pid in spawned)


def test_interrupting_a_reconfiguration_over_zenoh_exits_130() -> None:
    cli = subprocess.Popen(
        [*CLI, "--progress-every", "0.2", "reconfigure", "--scenario", "ltoc1", "--transport", "zenoh"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert cli.stderr is not None
    first = cli.stderr.readline()  # the first progress line: the run is under way (however slow the start-up)
    assert b"progress" in first, first
    cli.send_signal(signal.SIGINT)
    _, err = cli.communicate(timeout=30)
    assert cli.returncode == 130 and b"interrupted" in err


def paused_launcher(policy: Path, event: str) -> tuple[subprocess.Popen[str], list[int]]:
    """A launcher over Zenoh stopped at ``event`` (see launcher_pause.py), and its Catom processes."""
    args = [sys.executable, str(Path(__file__).with_name("launcher_pause.py")), str(policy), "4", event]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    assert line.strip() == "paused", proc.stderr.read() if proc.stderr else line
    return proc, children_of(proc.pid)


@pytest.mark.parametrize("event", ["spawned", "motion"])  # during start-up, during the run
def test_kill_9_of_the_launcher_leaves_no_catom_process(policy_file: Path, event: str) -> None:
    launcher, catoms = paused_launcher(policy_file, event)
    try:
        assert len(catoms) == 4
        launcher.send_signal(signal.SIGKILL)
        launcher.wait(10)
        deadline = time.monotonic() + 10.0
        while not all(gone(pid) for pid in catoms) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert [pid for pid in catoms if not gone(pid)] == []
    finally:
        for pid in catoms:
            if not gone(pid):
                os.kill(pid, signal.SIGKILL)


def test_no_login_is_on_a_command_line_or_in_the_environment(policy_file: Path) -> None:
    seen: list[bytes] = []

    def read_children(event: str, launcher: Launcher) -> None:
        if event == "ready":
            for child in launcher.children:
                for name in ("cmdline", "environ"):
                    seen.append(Path(f"/proc/{child.proc.pid}/{name}").read_bytes())
            assert launcher.hub is not None and launcher.hub.admission is not None
            seen.extend(m.credentials.password.encode() for m in launcher.hub.admission.members.values())

    launcher = launch(policy_file, processes=3, seed=1, max_steps=5)
    launcher.on_event = read_children
    launcher.run()
    texts, passwords = seen[:6], seen[6:]
    assert len(passwords) == 3 and len(set(passwords)) == 3
    assert not any(password in text for password in passwords for text in texts)


def test_a_catom_process_cannot_move_stop_or_answer_in_another_catoms_name(policy_file: Path) -> None:
    """Forgeries by a member of the run (a compromised Catom process, with its own login) change nothing."""
    intruder = Path(__file__).parents[1] / "messaging" / "zenoh_intruder.py"
    answers: list[dict[str, Any]] = []

    def forge(event: str, launcher: Launcher) -> None:
        if event != "ready" or launcher.authority is None or launcher.hub is None or launcher.hub.admission is None:
            return
        run, mover = launcher.run_id, launcher.authority.mover
        user, member = next((u, m) for u, m in launcher.hub.admission.members.items() if mover not in (m.nodes or ()))
        own = min(member.nodes or ())
        as_mover = {"run": run, "sender": mover, "receiver": WORLD_ID}
        stranger = max(launcher.authority.live - (member.nodes or frozenset()) - {mover})
        forgeries = [
            (data_key(run, WORLD_ID, mover), MotionRequest(1, (0, 0, 0), (0, 0, 1), **as_mover)),
            (data_key(run, WORLD_ID, mover), RunControl(RunCommand.STOP, **as_mover)),
            (data_key(run, mover, stranger), NeighbourReply(1, (0, 0, 0), 0, 0, run=run, sender=stranger, receiver=mover)),
            (data_key(run, WORLD_ID, own), RunControl(RunCommand.STOP, **as_mover)),  # its own key, the mover inside
        ]
        args = [sys.executable, str(intruder), launcher.hub.locator, "put"]
        args += [f"{key}={encode(msg).hex()}" for key, msg in forgeries]
        line = launcher.hub.admission.credentials(user).to_line()
        answers.append(json.loads(subprocess.run(args, input=line, capture_output=True, timeout=30, check=True).stdout))

    launcher = launch(policy_file, processes=3, seed=3, max_steps=20)
    launcher.on_event = forge
    result = launcher.run()
    assert answers == [{"opened": True, "heard": []}]
    assert comparable(result) == comparable(launch(policy_file, transport="memory", seed=3, max_steps=20).run())
    assert result.messages["dropped"] == {"spoofed_sender": 1}


def test_a_catom_killed_during_start_up_becomes_a_dead_module(policy_file: Path) -> None:
    killed: list[int] = []

    def kill_the_last_started(event: str, launcher: Launcher) -> None:
        if event == "spawned" and launcher.authority is not None:
            victim = launcher.children[-1]  # just started: it has not said Hello yet
            assert launcher.authority.mover not in victim.ids
            victim.proc.send_signal(signal.SIGKILL)
            victim.proc.wait()
            killed.extend(victim.ids)

    launcher = launch(policy_file, processes=4, seed=0)
    launcher.on_event = kill_the_last_started
    result = launcher.run()
    assert killed and sorted(result.departed) == sorted(killed)
    assert launcher.authority is not None and {DeadModule(m) for m in killed} <= set(launcher.authority.world.faults)
    assert result.steps >= 1 and len(result.pids) == 4 and all(gone(pid) for pid in result.pids)


def test_bad_input_exits_2_before_starting_anything(tmp_path: Path, policy_file: Path) -> None:
    bad = tmp_path / "policy.npz"
    bad.write_bytes(b"not a policy")
    good = ["--policy", str(policy_file)]
    for extra in (
        ["--policy", str(bad)],
        [*good, "--goal", "0,0,0"],
        [*good, "--processes", "0"],
        [*good, "--transport", "memory", "--processes", "2"],
        [*good, "--scenario", "nowhere"],
    ):
        done = subprocess.run([*CLI, "launch", *extra], capture_output=True, text=True, timeout=60)
        assert done.returncode == 2, (extra, done.stderr)
        assert done.stderr.count("\n") == 1 and "error" in done.stderr
