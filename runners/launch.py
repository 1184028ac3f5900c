"""The launcher of a distributed navigation run: world authority, Catom processes, results.

One run: the episode is drawn exactly as ``NavigationEnv.reset`` draws it (same scenario, goal,
faults and seed give the same episode) unless the caller gives one (``compare`` does: a start, a
goal, faults at the start and faults appearing later), the world authority
(``catomnav.sim.world_authority``) runs here, and every live Catom runs its own firmware
(``catomnav.modules.firmware``), the mobile one with the strategy of ``config.pilot`` (the learned
policy, or a gather-graph A* baseline, ``catomnav.modules.gather_navigator``):

* ``zenoh``: a router hub and the world in this process; the Catoms in child processes started
  with subprocess (never forked), one per Catom or ``processes`` of them hosting several each, all
  clients of the hub on 127.0.0.1. The hub is the run's own, closed to all but these processes,
  each logging in with its own password (written into its stdin) and speaking only for its own
  Catoms (see ``messaging.admission``). The launcher waits until every Catom said Hello (each host
  says it only once it sees the whole run alive), starts the run, and turns a Catom process that
  goes away (liveliness), during start-up or the run, into a dead-module fault; losing the mobile
  Catom ends the run with an error. A Catom process dies with the launcher, even a SIGKILLed one.
* ``memory``: everything in this process on a ``MemoryTransport``, deterministically; it also
  counts message rounds (latency: a round delivers every message queued when it begins).

Both transports carry the same messages, so with the same seed they give the same path and the
same counts (the run id is of fixed length, so even the byte counts agree). ``config.loss`` loses
messages on purpose, the same ones on both (see ``messaging.loss``); the firmware's retries
(``config.retry``, see ``modules.retry``) recover, and the world tells modules that are still up
after SHUTDOWN again. Every child process
is gone when ``Launcher.run`` returns or raises, Ctrl-C included.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from collections.abc import Callable
from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..messaging import CounterSnapshot, MemoryTransport, MessageCounter, Transport
from ..modules.firmware import PilotFactory
from ..modules.gather_navigator import OracleWorld, pilot_factory
from ..modules.route_repair import RouteSetup, hop_graph_of
from ..modules.runtime import Host, VirtualClock, format_ids, settle
from ..planner.route_plan import plan_route
from ..policies.numpy_policy import DEFAULT_POLICY, NumpyPolicy, load_policy
from ..sim.faults import DeadModule
from ..sim.world_authority import WorldAuthority
from .catom_processes import STARTING_AT_ONCE, Child, exit_budget, lease_ms, reap, split, start_host, startup_budget
from .episode import Episode, draw_episode
from .launch_config import LaunchConfig
from .launch_result import LaunchResult
from .remote_hosts import NAVIGATION_HOST, HubNetwork, RemoteReports, RunHub, local_locator, remote_groups
from .run_id import run_id
from .trace_runs import NavigationTracer

if TYPE_CHECKING:
    from ..messaging.admission import Admission, Credentials
    from ..messaging.zenoh_transport import ZenohHub, ZenohTransport

POLL_S = 0.05  # how long the launcher waits for a message before it looks at its children and the clock


class LaunchError(RuntimeError):
    """The run could not complete: a process died, start-up or the run timed out."""


Status = Callable[[str], None]
Event = Callable[[str, "Launcher"], None]
Tick = Callable[..., None]  # (phase, done, total, **counts): how far a phase of the run is


class Launcher:
    """Runs ``config`` once. ``status`` gets one-line progress; ``on_event`` gets ``spawned``, ``ready``,
    ``motion`` and ``finished`` with this launcher (tests use it to act mid-run); ``tick`` gets how far start-up
    (``Catoms ready`` of the live ones) and the run (``motion attempts`` of the limit) are. Pass ``episode`` to
    run that episode instead of drawing one, ``policy`` to use a policy already loaded. Over Zenoh
    every run has its own hub (``hub``, while it runs), closed to all but this run's Catom processes; ``tracer``
    writes the run's trace (one step per motion attempt the world judges)."""

    def __init__(
        self,
        config: LaunchConfig,
        *,
        status: Status | None = None,
        on_event: Event | None = None,
        episode: Episode | None = None,
        policy: NumpyPolicy | None = None,
        tracer: NavigationTracer | None = None,
        network: HubNetwork | None = None,
        tick: Tick | None = None,
    ) -> None:
        self.config = config
        self.tick = tick or (lambda phase, done, total, **counts: None)
        self.tracer = tracer
        self.network = network or HubNetwork()
        self.groups: list[list[int]] = []  # over Zenoh: the Catoms of each Catom process
        self.remote: list[int] = []  # the groups other hosts run (``network.remote``)
        self.hub: ZenohHub | None = None
        self.status = status or (lambda text: None)
        self.on_event = on_event or (lambda name, launcher: None)
        self.run_id = run_id()
        self.children: list[Child] = []
        self.authority: WorldAuthority | None = None
        self.policy = policy
        self.episode = episode
        self.startup_s = 0.0  # until every Catom said Hello
        self.run_s = 0.0
        self.rounds: int | None = None
        self.route: RouteSetup | None = None

    def prepare(self) -> None:
        """Load the policy, draw the episode and plan its route: bad input fails here (``ValueError``s), before
        anything starts."""
        if self.policy is None:
            self.policy = load_policy(self.config.policy, self.config.route)
        if self.episode is None:
            self.episode = draw_episode(self.config)
        if self.config.route == "mm" and self.route is None:
            self.route = route_setup(self.episode, self.config)
        if self.network.remote:
            if self.config.transport != "zenoh" or self.config.pilot.method == "oracle":
                raise ValueError("Catom processes on other hosts need --transport zenoh and a method other than oracle")
            others = len(self._groups(self.episode)) - 1
            if self.network.remote > others:
                raise ValueError(f"--remote {self.network.remote}: only {others} Catom process(es) besides the mobile Catom's")

    def run(self) -> LaunchResult:
        if self.policy is None or self.episode is None or (self.config.route == "mm" and self.route is None):
            self.prepare()
        config, policy, episode = self.config, self.policy, self.episode
        assert policy is not None and episode is not None
        began = time.perf_counter()
        if config.transport == "memory":
            counts, reports = self._run_memory(episode, policy)
            pids = [os.getpid()]
        else:
            counts, reports = self._run_zenoh(episode)
            pids = [child.proc.pid for child in self.children]  # this host's
        authority = self.authority
        assert authority is not None
        tally = authority.tally
        outcomes = {k: v for r in reports for k, v in r.get("outcomes", {}).items()}
        reason = "goal" if authority.success else "step-limit" if tally.requests >= config.max_steps else "stuck"
        if not authority.success and outcomes.get(str(authority.mover)) not in (None, "goal"):
            reason = outcomes[str(authority.mover)]
        result = LaunchResult(
            scenario=episode.scenario.name,
            transport=config.transport,
            goal=episode.goal,
            success=authority.success,
            reason=reason,
            path=list(tally.path),
            steps=tally.requests,
            denied=dict(tally.denials),
            messages=counts,
            processes=len(pids) + len(self.remote),
            pids=pids,
            wall_s=time.perf_counter() - began,
            startup_s=self.startup_s,
            run_s=self.run_s,
            decision_s=[t for r in reports for t in r["decision_s"]],
            faults=episode.described_faults(),
            departed=list(authority.departed),
            memory_kb=[r["memory_kb"] for r in reports],
            method=config.pilot.method,
            rounds=self.rounds,
            loss=config.loss.module,
            world_loss=config.loss.world,
            route=config.route,
            hops=None if self.route is None else len(self.route.plan.hops),
        )
        if self.tracer is not None:
            self.tracer.end(result.to_json())
        return result

    def _authority(self, transport: Transport, episode: Episode) -> WorldAuthority:
        mover, config = episode.scenario.mover, self.config
        self.authority = WorldAuthority(
            transport, episode.world(), mover, episode.goal, config.max_steps, appearing=episode.appearing
        )
        if self.tracer is not None:
            self.tracer.begin(config.pilot.method, config.transport, config.seed, episode, transport.counter)
            self.authority.on_verdict = self.tracer.attempt
        return self.authority

    def _oracle(self, episode: Episode) -> OracleWorld | None:
        """What the oracle knows, if it is the method: the world of the episode and its schedule."""
        return OracleWorld(episode.world(), episode.appearing) if self.config.pilot.method == "oracle" else None

    # --- in memory -------------------------------------------------------------------------
    def _run_memory(self, episode: Episode, policy: NumpyPolicy) -> tuple[CounterSnapshot, list[dict[str, Any]]]:
        config = self.config
        transport = MemoryTransport(self.run_id, config.loss)
        authority = self._authority(transport, episode)
        clock = VirtualClock()
        began = time.perf_counter()
        pilot: PilotFactory | None = pilot_factory(config.pilot, self._oracle(episode))
        host = Host(
            transport, authority.live, policy, clock, pilot=pilot, retry=config.retry, route=self.route,
            route_scenario=episode.scenario.name,
        )  # fmt: skip
        host.startup()
        settle(transport, host, clock, until=lambda: authority.ready == authority.live)
        self.startup_s = time.perf_counter() - began
        self.on_event("ready", self)
        rounds = transport.rounds
        authority.start()
        settle(transport, host, clock, until=lambda: authority.finished)
        self.rounds = transport.rounds - rounds
        if not authority.finished:
            raise LaunchError("the run stalled: the mobile Catom neither moves nor stops")
        self.run_s = time.perf_counter() - began - self.startup_s
        self.on_event("finished", self)
        authority.shutdown()
        settle(transport, host, clock)
        for _ in range(config.retry.stop_attempts):
            if not authority.shutdown_again(transport.alive()):
                break
            settle(transport, host, clock)
        return transport.counter.snapshot(), [host.report()]

    # --- over Zenoh ------------------------------------------------------------------------
    def _groups(self, episode: Episode) -> list[list[int]]:
        """The live Catoms in the groups of the Catom processes."""
        catoms = len(episode.scenario.base_world)
        processes = catoms if self.config.processes is None else min(self.config.processes, catoms)
        live = sorted(set(episode.world().ids) - {f.module for f in episode.faults if isinstance(f, DeadModule)})
        return split(live, min(processes, len(live)))

    def _run_zenoh(self, episode: Episode) -> tuple[CounterSnapshot, list[dict[str, Any]]]:
        from ..messaging.zenoh_transport import ZenohTransport

        config, network = self.config, self.network
        groups = self.groups = self._groups(episode)
        live = sorted(m for ids in groups for m in ids)
        processes = len(groups)
        self.remote = remote_groups(groups, episode.scenario.mover, network.remote)
        with ExitStack() as stack:
            workdir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="catomnav-launch-")))
            self.status("opening the Zenoh hub")
            run_hub = RunHub.open(self.run_id, groups, self.remote, network, lease_ms(processes, len(live)))
            hub = self.hub = stack.enter_context(run_hub.hub)
            admission = run_hub.admission
            transport = stack.enter_context(ZenohTransport(self.run_id, hub=hub, loss=config.loss))
            authority = self._authority(transport, episode)
            assert sorted(authority.live) == live
            oracle = self._oracle(episode)
            if oracle is not None:
                (workdir / "oracle.json").write_text(json.dumps(oracle.to_json()))
            if self.route is not None:
                route = {"scenario": episode.scenario.name, "setup": self.route.to_json()}
                (workdir / "route.json").write_text(json.dumps(route))
            stack.callback(reap, self.children)
            incoming = self._invite(stack, run_hub, groups, live) if self.remote else None
            began = time.perf_counter()
            self._start_up(transport, authority, local_locator(hub.locators), admission, groups, workdir)
            self.startup_s = time.perf_counter() - began
            self.on_event("ready", self)
            authority.start()
            self._watch_run(transport, authority)
            self.run_s = time.perf_counter() - began - self.startup_s
            self.on_event("finished", self)
            self.status(f"shutting down {len(groups)} Catom processes")
            authority.shutdown()
            reports = self._collect(transport, authority, incoming)
            counts = MessageCounter.from_snapshots(transport.counter, *(r["counter"] for r in reports)).snapshot()
            return counts, reports

    def _start_up(
        self,
        transport: ZenohTransport,
        authority: WorldAuthority,
        locator: str,
        admission: Admission,
        groups: list[list[int]],
        workdir: Path,
    ) -> None:
        """Start the Catom processes, a few at a time, and wait until every live Catom said Hello.

        At most ``STARTING_AT_ONCE`` processes are coming up (not yet alive) at any time: they are
        CPU-bound while they import and connect, and a crowd of them on two cores starves everyone's
        keep-alives. Tokens lost meanwhile come back with the session. A process that dies meanwhile
        turns its Catoms into dead modules, as during the run (``_bury``), unless it hosted the mover.
        """
        began = time.perf_counter()
        budget = self._budget(len(groups))
        lease = lease_ms(len(groups), len(authority.live))
        waiting = [(k, ids) for k, ids in enumerate(groups) if k not in self.remote]
        live = sorted(authority.live)
        while not authority.live <= authority.ready:
            alive = transport.alive()
            coming = sum(1 for c in self.children if c.proc.poll() is None and not alive.issuperset(c.ids))
            while waiting and coming < STARTING_AT_ONCE:
                k, ids = waiting.pop(0)
                self._spawn(locator, admission.credentials(f"p{k}"), ids, live, workdir, k, budget, lease)
                coming += 1
                if not waiting:
                    self.on_event("spawned", self)
            transport.dispatch(POLL_S)
            while transport.departed() is not None:
                pass
            self._bury(transport, authority)
            if time.perf_counter() - began > budget:
                raise LaunchError(
                    f"start-up timed out: {len(authority.ready)} of {len(live)} Catoms ready after {budget:.0f} s"
                )
            up = len(alive & authority.live)
            self.tick("Catoms ready", len(authority.ready), len(live), up=up, processes=len(self.children))
            self.status(
                f"starting Catom processes: {len(self.children)}/{len(groups) - len(self.remote)} started"
                + (f" (and {len(self.remote)} of other hosts)" if self.remote else "")
                + f", {up}/{len(live)} Catoms up, {len(authority.ready)} ready"
            )

    def _bury(self, transport: ZenohTransport, authority: WorldAuthority) -> None:
        """Catom processes that died starting: their Catoms are dead modules, and nobody waits for them."""
        for child in self.children:
            if child.proc.poll() is None or authority.live.isdisjoint(child.ids):
                continue
            if authority.mover in child.ids:
                raise LaunchError(
                    f"Catom process {child.proc.pid} (Catoms {format_ids(child.ids)}, the mobile one among them) exited"
                    f" with code {child.proc.poll()} during start-up: {child.stderr_tail() or 'no output'}"
                )
            for node in child.ids:
                authority.on_departed(node)
                transport.declare_gone(node)

    def _budget(self, groups: int) -> float:
        """Seconds allowed for the Catom processes to come up (those of other hosts get the join time-out more)."""
        catoms = sum(map(len, self.groups))
        return startup_budget(groups, catoms) + (self.network.join_timeout if self.remote else 0.0)

    def _host_args(self, live: list[int], startup_timeout: float, lease: int) -> list[str]:
        """The flags of every Catom process of the run but ``--connect`` and ``--ids``."""
        config = self.config
        policy = config.policy if config.policy == DEFAULT_POLICY else str(Path(config.policy).resolve())
        args = [
            "--run", self.run_id,
            "--expect", format_ids(live),
            "--policy", policy,
            "--startup-timeout", str(startup_timeout),
            "--lease-ms", str(lease),
            *config.pilot.args(),
            *config.retry.args(),
            *config.loss.args(),
        ]  # fmt: skip
        return args

    def _spawn(
        self,
        locator: str,
        credentials: Credentials,
        ids: list[int],
        live: list[int],
        workdir: Path,
        k: int,
        startup_timeout: float,
        lease: int,
    ) -> None:
        """Start Catom process ``k``; its login goes through its stdin, written once and closed."""
        args = ["--connect", locator, "--ids", format_ids(ids), *self._host_args(live, startup_timeout, lease)]
        if (workdir / "oracle.json").is_file():
            args += ["--oracle", str(workdir / "oracle.json")]
        if (workdir / "route.json").is_file():
            args += ["--route", str(workdir / "route.json")]
        start_host(args, credentials, ids, workdir, k, self.children)

    def _invite(self, stack: ExitStack, run_hub: RunHub, groups: list[list[int]], live: list[int]) -> RemoteReports:
        """Write the join file of the groups other hosts run (removed at the end) and listen for their reports."""
        host_args = [*self._host_args(live, self._budget(len(groups)), lease_ms(len(groups), len(live))), "--send-report"]
        incoming = RemoteReports(run_hub.hub.session, self.run_id, run_hub.users)
        stack.callback(incoming.close)
        assert self.network.join_file is not None
        run_hub.invite(stack, groups, host_args, self.network.join_file, NAVIGATION_HOST)
        self.status(
            f"waiting for {len(run_hub.users)} Catom process(es) of other hosts: catomnav join {self.network.join_file}"
        )
        return incoming

    def _collect(
        self, transport: ZenohTransport, authority: WorldAuthority, incoming: RemoteReports | None = None
    ) -> list[dict[str, Any]]:
        """Wait for the Catom processes to end after SHUTDOWN (told again to the Catoms still up after
        ``shutdown_timeout``) and read their reports (none from killed ones); those of other hosts come
        over Zenoh (``incoming``)."""
        began = time.perf_counter()
        deadline = began + exit_budget(len(self.children), sum(len(c.ids) for c in self.children))
        again = began + self.config.retry.shutdown_timeout
        while any(c.proc.poll() is None for c in self.children) and time.perf_counter() < deadline:
            transport.dispatch(POLL_S)
            if time.perf_counter() > again:
                authority.shutdown_again(transport.alive())
                again = time.perf_counter() + self.config.retry.shutdown_timeout
        lost = set(authority.departed)
        reports = []
        for child in self.children:
            report = child.report() if child.proc.poll() == 0 else None
            if report is not None:
                reports.append(report)
            elif not lost.issuperset(child.ids):
                raise LaunchError(
                    f"Catom process {child.proc.pid} (Catoms {format_ids(child.ids)}) did not end cleanly"
                    f" (exit code {child.proc.poll()}): {child.stderr_tail() or 'no output'}"
                )
        if incoming is not None:
            reports += self._remote_reports(transport, incoming, lost, deadline)
        return reports

    def _remote_reports(
        self, transport: ZenohTransport, incoming: RemoteReports, lost: set[int], deadline: float
    ) -> list[dict[str, Any]]:
        """The reports of the processes of other hosts, but those whose Catoms all went away."""
        assert self.authority is not None
        groups = {f"p{k}": self.groups[k] for k in self.remote}
        while time.perf_counter() < deadline + self.config.retry.shutdown_timeout:
            waited = {u for u in incoming.missing if not lost.issuperset(groups.get(u, ()))}
            if not waited:
                break
            incoming.collect(POLL_S)
            transport.dispatch(0.0)
        missing = sorted(u for u in incoming.missing if not lost.issuperset(groups.get(u, ())))
        if missing:
            raise LaunchError(f"the Catom process(es) {', '.join(missing)} of other hosts sent no report")
        return list(incoming.reports.values())

    def _watch_run(self, transport: ZenohTransport, authority: WorldAuthority) -> None:
        """Until the mover stops: departures become faults; losing the mover or the time-out ends the run."""
        deadline = time.perf_counter() + self.config.timeout
        motions = 0
        while not authority.finished:
            transport.dispatch(POLL_S)
            while (gone := transport.departed()) is not None:
                authority.on_departed(gone)
            if authority.mover_lost or self._mover_process_ended(authority):
                raise LaunchError(f"the process of the mobile Catom {authority.mover} died; the run cannot complete")
            if authority.tally.motions != motions:
                motions = authority.tally.motions
                self.on_event("motion", self)
            self.tick("motion attempts", authority.tally.requests, self.config.max_steps, motions=motions)
            self.status(f"running: {motions} motions, {authority.tally.requests} attempts")
            if time.perf_counter() > deadline:
                raise LaunchError(f"the run timed out after {self.config.timeout:.0f} s ({motions} motions)")
        attempts = authority.tally.requests
        self.tick("motion attempts", attempts, attempts, motions=authority.tally.motions)  # the run is over: all done

    def _mover_process_ended(self, authority: WorldAuthority) -> bool:
        """The mover's process exited before its STOP arrived (even if its departure was never heard)."""
        if authority.finished:
            return False
        return any(authority.mover in c.ids and c.proc.poll() is not None for c in self.children)


def route_setup(episode: Episode, config: LaunchConfig) -> RouteSetup:
    """The plan of a ``--route mm`` run: the planner's route from the episode's start to its goal on the hop graph
    of the structure as built, and the route planner's Catom (the live one of lowest id but the mover).

    Raises ``ValueError`` (bad input) when the scenario has no meta-modules or no route joins start and goal.
    """
    scenario = episode.scenario
    hops = hop_graph_of(scenario.name)
    assert episode.start is not None
    plan = plan_route(hops, episode.start, episode.goal)
    dead = {f.module for f in episode.faults if isinstance(f, DeadModule)}
    planner = min(m for m in episode.world().ids if m != scenario.mover and m not in dead)
    return RouteSetup(scenario.mover, planner, plan, config.route_settings)
