"""The Catom processes of a run over Zenoh: how many start at once, their groups, budgets, and their end.

A child is started with subprocess (never forked) while Ctrl-C and SIGTERM are held back, so that
none is ever left running untracked; ``reap`` makes sure none outlives the launcher.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ..messaging.admission import Credentials

STARTING_AT_ONCE = 8  # Catom processes coming up at the same time
STARTUP_S_PER_CATOM_SQUARED = 2e-4  # start-up seconds per (Catoms per process) x Catoms, see ``startup_budget``
LEASE_MS_PER_CATOM = 2  # a process busy with many Catoms answers keep-alives late: its lease grows, see ``lease_ms``
EXIT_GRACE_S = 5.0  # after SHUTDOWN or SIGTERM, before SIGKILL


@dataclass
class Child:
    """One Catom process."""

    proc: subprocess.Popen[bytes]
    ids: list[int]
    out: Path
    err: Path

    def stderr_tail(self, lines: int = 5) -> str:
        text = self.err.read_text(errors="replace").strip().splitlines() if self.err.is_file() else []
        return " | ".join(text[-lines:])

    def report(self) -> dict[str, Any] | None:
        lines = self.out.read_text().strip().splitlines() if self.out.is_file() else []
        return json.loads(lines[-1]) if lines else None


def split(ids: list[int], parts: int) -> list[list[int]]:
    """``ids`` in ``parts`` contiguous groups whose sizes differ by at most one."""
    size, extra = divmod(len(ids), parts)
    out, start = [], 0
    for k in range(parts):
        end = start + size + (k < extra)
        out.append(ids[start:end])
        start = end
    return out


@contextmanager
def signals_deferred() -> Iterator[None]:
    """Hold Ctrl-C and SIGTERM back until the block is over: a child started in it is never lost untracked.

    (Interrupted inside ``Popen``, after the fork, the child would run on without anyone to stop it.)
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    held = (signal.SIGINT, signal.SIGTERM)
    previous = {signum: signal.signal(signum, lambda signum, frame: caught.append(signum)) for signum in held}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        if caught:
            signal.raise_signal(caught[0])


def startup_budget(processes: int, catoms: int = 0) -> float:
    """Seconds allowed for ``processes`` Catom processes hosting ``catoms`` Catoms to come up, on 2 cores.

    About 0.25 s of CPU per process, and the Catoms' declarations (a mailbox and a liveliness token
    each): a Zenoh session's declarations cost more the more it already has (200 in 1.0 s, 1,280 in
    21 s on one session), so this grows with the square of the Catoms per process. 5,121 Catoms in 4
    processes came up in 218 s at a load of 3, and 3,606 of them in 458 s at a load of 22: they are
    given 1,343 s (about 6 times the first).
    """
    return 30.0 + 0.5 * processes + STARTUP_S_PER_CATOM_SQUARED * catoms * catoms / max(processes, 1)


def exit_budget(processes: int, catoms: int = 0) -> float:
    """Seconds allowed for ``processes`` Catom processes hosting ``catoms`` Catoms to end after SHUTDOWN.

    ``EXIT_GRACE_S`` and a little per process, and, as at start-up, the Catoms' declarations: a process
    ends by closing its session, which takes its Catoms' mailboxes and tokens down with it (a process
    of 1,280 of scaffold-8x8x8's Catoms had not ended 5 s after SHUTDOWN).
    """
    return EXIT_GRACE_S + 0.02 * processes + STARTUP_S_PER_CATOM_SQUARED * catoms * catoms / max(processes, 1)


def lease_ms(processes: int, catoms: int = 0) -> int:
    """Zenoh lease of the sessions: 2 s, longer when many processes share the CPU or a run has many Catoms.

    A hung session is declared gone after its lease (a killed one at once, its socket closes). Many
    busy processes on two cores, or a process whose thousand Catoms all say Hello at once, can delay
    keep-alives beyond 2 s, which would look like a hang.
    """
    from ..messaging.zenoh_transport import DEFAULT_LEASE_MS  # Zenoh is loaded only when it is used

    return max(DEFAULT_LEASE_MS, 40 * processes, LEASE_MS_PER_CATOM * catoms)


def reap(children: list[Child]) -> None:
    """Make sure no child survives: SIGTERM (they close their sessions), then SIGKILL."""
    running = [c.proc for c in children if c.proc.poll() is None]
    try:
        for proc in running:
            proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + EXIT_GRACE_S
        for proc in running:
            try:
                proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
    finally:
        for child in children:
            if child.proc.poll() is None:
                child.proc.kill()
                child.proc.wait()


def start_host(
    args: Sequence[str],
    credentials: Credentials,
    ids: list[int],
    workdir: Path,
    k: int,
    children: list[Child],
    module: str = "catomnav.modules.host",
) -> None:
    """Start Catom process ``k`` (``python -m MODULE ARGS``, the navigation host by default) and add it to
    ``children`` before any Ctrl-C can stop this process; its login goes through its stdin, written once and
    closed. Its output goes to files of ``workdir``; it dies with this process."""
    from ..modules.host import PARENT_ENV

    out, err = workdir / f"{k}.out", workdir / f"{k}.err"
    env = os.environ | {PARENT_ENV: str(os.getpid())}
    argv = [sys.executable, "-m", module, *args]
    with out.open("wb") as stdout, err.open("wb") as stderr, signals_deferred():
        proc = subprocess.Popen(
            argv, bufsize=0, stdin=subprocess.PIPE, stdout=stdout, stderr=stderr, env=env, start_new_session=True
        )
        children.append(Child(proc, ids, out, err))
        assert proc.stdin is not None
        try:
            proc.stdin.write(credentials.to_line())  # unbuffered, a few dozen bytes: never blocks on a pipe
        except BrokenPipeError:  # it died at once: its exit code says so
            pass
        finally:
            proc.stdin.close()


def wait_children(children: Sequence[Child], timeout: float, poll_s: float = 0.2) -> bool:
    """Wait until every child has exited; ``False`` if ``timeout`` seconds pass first."""
    deadline = time.monotonic() + timeout
    while any(c.proc.poll() is None for c in children):
        if time.monotonic() > deadline:
            return False
        time.sleep(poll_s)
    return True
