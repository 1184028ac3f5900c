"""The Catoms of a reconfiguration in their own OS processes (``reconfigure --transport zenoh --processes N``).

The world authority and the round clock stay in this process, on the run's closed Zenoh hub; the
Catoms run in ``N`` processes (``modules.reconfiguration.host``), each a client of the hub with its
own login, as ``launch --processes`` hosts navigation Catoms. Every message between Catoms and with
the world crosses Zenoh. The clock is not a message: each step of a round goes to every process
on its stdin and is answered on its stdout, with the messages it has sent so far to each process,
so that a wave ends only when everything sent to a process has reached it (the barrier of
``messaging.rounds.ZenohRounds``, across processes). A process that ends mid-run turns its Catoms
into dead modules (as in ``launch``): the world stops moving them and nobody waits for them.

With a ``HubNetwork`` the hub listens where it says, and ``remote`` of the processes are left to
other hosts (``catomnav join FILE``, as for ``launch --remote``, see ``runners.remote_hosts``): those
hear each step on their ``clock`` key and answer on their ``report`` key, and one whose Catoms all
went away (liveliness) is ended as a local one whose stdout closed.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from contextlib import ExitStack
from pathlib import Path
from typing import Any

from ..messaging import WORLD_ID, CounterSnapshot, DropReason, MessageCounter
from ..messaging.rounds import BARRIER_TIMEOUT_S
from ..messaging.zenoh_transport import ZenohTransport
from ..modules.host import PARENT_ENV
from ..modules.runtime import format_ids
from ..sim.faults import DeadModule
from ..sim.world_authority import RoundAuthority
from .catom_processes import EXIT_GRACE_S, Child, lease_ms, reap, signals_deferred, split, startup_budget
from .remote_hosts import RECONFIGURATION_HOST, HubNetwork, RemoteClock, RunHub, local_locator, remote_groups

POLL_S = 0.05  # how long the launcher waits for a remote answer before it looks whether that process is still there


class ProcessCrew:
    """``processes`` Catom processes hosting ``catoms`` (ids), the world's session on a closed hub of this process."""

    keeper = None  # the keeper's light runs in a Catom process: its re-plans are not seen from here

    def __init__(self, run: str, catoms: list[int], processes: int, network: HubNetwork | None = None) -> None:
        self.run = run
        self.network = network or HubNetwork()
        self.groups = split(sorted(catoms), min(processes, len(catoms)))
        if self.network.remote > len(self.groups):
            raise ValueError(f"--remote {self.network.remote}: only {len(self.groups)} Catom process(es) in the run")
        self.remote = remote_groups(self.groups, WORLD_ID, self.network.remote)
        lease = lease_ms(len(self.groups), len(catoms))
        self._stack = ExitStack()
        self.run_hub = RunHub.open(run, self.groups, self.remote, self.network, lease)
        self.hub = self._stack.enter_context(self.run_hub.hub)
        self.admission = self.run_hub.admission
        self.children: list[Child | None] = []  # None: a process of another host
        self.answers: list[dict[str, Any]] = []
        self.up: list[bool] = []
        self.world_received = 0
        self.world_given_up = 0
        self.buried: list[int] = []  # Catoms whose process ended mid-run
        self._dir = tempfile.TemporaryDirectory(prefix="catomnav-reconfigure-")
        self.lease = lease
        self.clock: RemoteClock | None = None
        try:
            self.transport = ZenohTransport(run, hub=self.hub)
        except BaseException:
            self.close()
            raise

    # --- start and stop ----------------------------------------------------------------------
    def spawn(self, host_args: list[str]) -> None:
        """Start the processes (once the world's endpoint is open: they wait to see it), invite those of other
        hosts (the join file), and wait until each is up."""
        lease = self.lease
        every = format_ids([WORLD_ID, *(n for g in self.groups for n in g)])
        budget = startup_budget(len(self.groups), sum(map(len, self.groups)))
        budget += self.network.join_timeout if self.remote else 0.0
        common = ["--run", self.run, "--expect", every, "--startup-timeout", str(budget), "--lease-ms", str(lease), *host_args]
        if self.remote:
            self.clock = RemoteClock(self.hub.session, self.run, self.run_hub.users)
            self._stack.callback(self.clock.close)
            assert self.network.join_file is not None
            remote_args = [*common, "--send-report"]
            self.run_hub.invite(self._stack, self.groups, remote_args, self.network.join_file, RECONFIGURATION_HOST)
        env = os.environ | {PARENT_ENV: str(os.getpid())}
        locator = local_locator(self.hub.locators)
        for k, ids in enumerate(self.groups):
            if k in self.remote:
                self.children.append(None)
                continue
            args = [sys.executable, "-m", RECONFIGURATION_HOST, "--connect", locator, "--ids", format_ids(ids), *common]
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
            if k not in self.remote and not (self._read(k) or {}).get("ready"):
                raise RuntimeError(f"Catom process {k} did not come up: {self._tail(k)}")
        if self.remote and not self._hear({k: True for k in self.remote}, time.monotonic() + budget):
            missing = [f"p{k}" for k in self.remote if not self.answers[k].get("ready")]
            raise RuntimeError(f"the Catom process(es) {', '.join(missing)} of other hosts did not come up in {budget:.0f} s")

    def _tail(self, k: int) -> str:
        child = self.children[k]
        return (child.stderr_tail() if child is not None else "") or "no output"

    def close(self) -> None:
        local = [c for c in self.children if c is not None]
        try:
            for child in local:
                if child.proc.stdin is not None and not child.proc.stdin.closed:
                    try:
                        child.proc.stdin.close()
                    except BrokenPipeError:
                        pass
            reap(local)
            for child in local:
                if child.proc.stdout is not None:
                    child.proc.stdout.close()
            if getattr(self, "transport", None) is not None:
                self.transport.close()
        finally:
            self._stack.close()
            self._dir.cleanup()

    # --- the clock ---------------------------------------------------------------------------
    def _read(self, k: int) -> dict[str, Any] | None:
        child = self.children[k]
        assert child is not None and child.proc.stdout is not None
        line = child.proc.stdout.readline()
        if not line:
            self.up[k] = False
            return None
        answer = json.loads(line)
        self.answers[k] = answer
        return answer

    def _gone(self, k: int) -> bool:
        """A process of another host whose Catoms are all gone (liveliness): it ended."""
        return self.transport.alive().isdisjoint(self.groups[k])

    def _hear(self, waiting: dict[int, bool], deadline: float = float("inf")) -> bool:
        """Read the answers of the processes of other hosts in ``waiting`` (to ``ready`` if its value is true), until
        each answered or ended; ``False`` if ``deadline`` passed first. A late repeat of ``ready`` is skipped."""
        assert self.clock is not None
        index = {f"p{k}": k for k in waiting}
        while waiting:
            got = self.clock.answers.get(POLL_S)
            if got is not None and got[0] in index:
                k = index[got[0]]
                if k in waiting and bool(got[1].get("ready")) == waiting[k]:
                    self.answers[k] = got[1]
                    del waiting[k]
            elif got is None:
                for k in [k for k, ready in waiting.items() if not ready and self._gone(k)]:
                    self.up[k] = False
                    del waiting[k]
                if time.monotonic() > deadline:
                    return False
        return True

    def _step(self, op: dict[str, Any], per_process: list[dict[str, Any]] | None = None) -> list[dict[str, Any] | None]:
        """Send ``op`` (with ``per_process[k]`` added) to every process still up, and read the answers."""
        sent = []
        for k, child in enumerate(self.children):
            if not self.up[k]:
                continue
            step = op | (per_process[k] if per_process else {})
            if child is None:
                assert self.clock is not None
                self.clock.send(f"p{k}", step)
                sent.append(k)
                continue
            assert child.proc.stdin is not None
            try:
                child.proc.stdin.write((json.dumps(step) + "\n").encode())
                child.proc.stdin.flush()
                sent.append(k)
            except BrokenPipeError:
                self.up[k] = False
        answers: list[dict[str, Any] | None] = [None] * len(self.children)
        for k in sent:
            if self.children[k] is not None:
                answers[k] = self._read(k)
        far = [k for k in sent if self.children[k] is None]
        if far:
            self._hear({k: False for k in far})
            for k in far:
                answers[k] = self.answers[k] if self.up[k] else None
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
            ended = child.proc.poll() is not None if child is not None else self._gone(k)
            if self.up[k] and not ended:
                continue
            self.up[k] = False
            gone = [n for n in self.groups[k] if n in authority.live]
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
        self._part()
        return tallies, counts.snapshot(), plans

    def _part(self) -> None:
        """Tell the processes of other hosts that their last answer arrived, and wait (``EXIT_GRACE_S`` at most) until
        their Catoms are gone, so that the hub closes after them."""
        if self.clock is None:
            return
        for k in self.remote:
            self.clock.send(f"p{k}", {"op": "bye"})
        deadline = time.monotonic() + EXIT_GRACE_S
        while not all(self._gone(k) for k in self.remote) and time.monotonic() < deadline:
            time.sleep(POLL_S)
