"""The Catoms of a reconfiguration in their own OS processes (``reconfigure --transport zenoh --processes N``).

The world authority and the round clock stay in this process, on the run's closed Zenoh hub; the
Catoms run in ``N`` processes (``modules.reconfiguration.host``), each a client of the hub with its
own login, as ``launch --processes`` hosts navigation Catoms. Every message between Catoms and with
the world crosses Zenoh. The clock is not a message: each step of a round goes to every process
on its stdin and is answered on its stdout, with the messages it has sent so far to each process,
so that a wave ends only when everything sent to a process has reached it (the barrier of
``messaging.rounds.ZenohRounds``, across processes). A process that ends mid-run turns its Catoms
into dead modules (as in ``launch``): the world stops moving them and nobody waits for them.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from ..messaging import WORLD_ID, CounterSnapshot, DropReason, MessageCounter
from ..messaging.admission import Admission
from ..messaging.rounds import BARRIER_TIMEOUT_S
from ..messaging.zenoh_transport import ZenohHub, ZenohTransport
from ..modules.host import PARENT_ENV
from ..modules.runtime import format_ids
from ..sim.faults import DeadModule
from ..sim.world_authority import RoundAuthority
from .catom_processes import Child, lease_ms, reap, signals_deferred, split, startup_budget


class ProcessCrew:
    """``processes`` Catom processes hosting ``catoms`` (ids), the world's session on a closed hub of this process."""

    keeper = None  # the keeper's light runs in a Catom process: its re-plans are not seen from here

    def __init__(self, run: str, catoms: list[int], processes: int) -> None:
        self.run = run
        self.groups = split(sorted(catoms), min(processes, len(catoms)))
        self.admission = Admission.for_groups(run, self.groups)
        lease = lease_ms(len(self.groups))
        self.hub = ZenohHub(lease_ms=lease, admission=self.admission)
        self.children: list[Child] = []
        self.answers: list[dict[str, Any]] = []
        self.up: list[bool] = []
        self.world_received = 0
        self.world_given_up = 0
        self.buried: list[int] = []  # Catoms whose process ended mid-run
        self._dir = tempfile.TemporaryDirectory(prefix="catomnav-reconfigure-")
        self.lease = lease
        try:
            self.transport = ZenohTransport(run, hub=self.hub)
        except BaseException:
            self.close()
            raise

    # --- start and stop ----------------------------------------------------------------------
    def spawn(self, host_args: list[str]) -> None:
        """Start the processes (once the world's endpoint is open: they wait to see it) and wait until each is up."""
        lease = self.lease
        every = format_ids([WORLD_ID, *(n for g in self.groups for n in g)])
        budget = startup_budget(len(self.groups))
        env = os.environ | {PARENT_ENV: str(os.getpid())}
        for k, ids in enumerate(self.groups):
            args = [
                sys.executable, "-m", "catomnav.modules.reconfiguration.host",
                "--connect", self.hub.locator, "--run", self.run, "--ids", format_ids(ids), "--expect", every,
                "--startup-timeout", str(budget), "--lease-ms", str(lease), *host_args,
            ]  # fmt: skip
            workdir = Path(self._dir.name)
            err = workdir / f"{k}.err"
            with err.open("wb") as stderr, signals_deferred():
                proc = subprocess.Popen(
                    args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=stderr, env=env, start_new_session=True
                )
                self.children.append(Child(proc, ids, workdir / f"{k}.out", err))
            assert proc.stdin is not None
            proc.stdin.write(self.admission.credentials(f"p{k}").to_line())
            proc.stdin.flush()
        self.up = [True] * len(self.children)
        self.answers = [{"received": 0, "sent": [], "arrivals": 0, "finished": 0}] * len(self.children)
        for k in range(len(self.children)):
            answer = self._read(k)
            if answer is None or not answer.get("ready"):
                raise RuntimeError(f"Catom process {k} did not come up: {self.children[k].stderr_tail() or 'no output'}")

    def close(self) -> None:
        try:
            for child in self.children:
                if child.proc.stdin is not None and not child.proc.stdin.closed:
                    try:
                        child.proc.stdin.close()
                    except BrokenPipeError:
                        pass
            reap(self.children)
            for child in self.children:
                if child.proc.stdout is not None:
                    child.proc.stdout.close()
            if getattr(self, "transport", None) is not None:
                self.transport.close()
        finally:
            self.hub.close()
            self._dir.cleanup()

    # --- the clock ---------------------------------------------------------------------------
    def _read(self, k: int) -> dict[str, Any] | None:
        stdout = self.children[k].proc.stdout
        assert stdout is not None
        line = stdout.readline()
        if not line:
            self.up[k] = False
            return None
        answer = json.loads(line)
        self.answers[k] = answer
        return answer

    def _step(self, op: dict[str, Any], per_process: list[dict[str, Any]] | None = None) -> list[dict[str, Any] | None]:
        """Send ``op`` (with ``per_process[k]`` added) to every process still up, and read the answers."""
        sent = []
        for k, child in enumerate(self.children):
            if not self.up[k]:
                continue
            assert child.proc.stdin is not None
            try:
                child.proc.stdin.write((json.dumps(op | (per_process[k] if per_process else {})) + "\n").encode())
                child.proc.stdin.flush()
                sent.append(k)
            except BrokenPipeError:
                self.up[k] = False
        answers: list[dict[str, Any] | None] = [None] * len(self.children)
        for k in sent:
            answers[k] = self._read(k)
        return answers

    def _sent_to(self, k: int) -> int:
        """Messages sent so far to process ``k``'s Catoms, by the world and every process."""
        by_hosts = sum(a["sent"][k] for a in self.answers if len(a["sent"]) > k)
        return self.transport.counter.sent_to(self.groups[k]) + by_hosts

    def start(self) -> None:
        self._step({"op": "start", "groups": self.groups})

    def wave(self, deliver: bool, busy: bool, act: bool) -> int:
        """One wave in every process: messages in (if ``deliver``), then the Catoms handle them; returns how many came."""
        handed = 0
        if deliver:  # every process takes in what was sent to it before any handles it: nothing comes in early
            expect = [{"expect": self._sent_to(k)} for k in range(len(self.children))]
            handed = sum(a["handled"] for a in self._step({"op": "drain"}, expect) if a is not None)
        self._step({"op": "wave", "busy": busy, "act": act})
        return handed

    def deliver_world(self) -> int:
        """Hand the world everything the processes sent it so far (``BARRIER_TIMEOUT_S`` at most)."""
        expected = sum(a["sent"][-1] for a in self.answers if a["sent"]) - self.world_given_up
        received, began = self.world_received, self.world_received
        deadline = time.monotonic() + BARRIER_TIMEOUT_S
        while received < expected:
            received += self.transport.dispatch(0.001)
            if received < expected and time.monotonic() > deadline:
                for _ in range(expected - received):
                    self.transport.counter.count_dropped(DropReason.LATE)
                self.world_given_up += expected - received
                break
        self.world_received = received
        return received - began

    def bury(self, authority: RoundAuthority) -> list[int]:
        """The Catoms of processes that ended: dead modules from now on; returns them."""
        buried = []
        for k, child in enumerate(self.children):
            if self.up[k] and child.proc.poll() is None:
                continue
            self.up[k] = False
            gone = [n for n in child.ids if n in authority.live]
            for node in gone:
                authority.world.add_fault(DeadModule(node))
            authority.dead.update(gone)
            authority.live = authority.live - set(gone)
            buried += gone
        self.buried += buried
        return buried

    @property
    def arrivals(self) -> int:
        return sum(a["arrivals"] for a in self.answers)

    @property
    def finished(self) -> int:
        return sum(a["finished"] for a in self.answers)

    def waiting(self) -> dict[str, Any]:
        merged: dict[str, Any] = {"under_way": [], "stuck": [], "for_light": [], "deadlock": None}
        for answer in self._step({"op": "stall"}):
            if answer is None:
                continue
            told = answer["waiting"]
            for key in ("under_way", "stuck", "for_light"):
                merged[key] += told[key]
            merged["deadlock"] = merged["deadlock"] or told["deadlock"]
        return merged

    def end(self) -> tuple[dict[str, Any], CounterSnapshot, list[int]]:
        """The processes' tallies and message counts (with the world's), then they exit."""
        tallies: dict[str, Any] = {}
        counts = MessageCounter.from_snapshots(self.transport.counter)
        plans = [0, 0]
        for answer in self._step({"op": "end"}):
            if answer is None:
                continue
            counts.merge(answer["counts"])
            plans = [p + q for p, q in zip(plans, answer["plans"], strict=True)]
            for key, value in answer["tallies"].items():
                if isinstance(value, dict):
                    into = tallies.setdefault(key, {})
                    for name, n in value.items():
                        into[name] = into.get(name, 0) + n
                else:
                    tallies[key] = tallies.get(key, 0) + value
        return tallies, counts.snapshot(), plans
