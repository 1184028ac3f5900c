"""The outcome of one navigation run and its JSON, the shape ``catomnav launch --json`` prints."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..messaging import CounterSnapshot, result_messages
from ..sim.lattice import Cell


@dataclass
class LaunchResult:
    """The outcome of one run; ``to_json`` is the shape ``catomnav launch --json`` prints."""

    scenario: str
    transport: str
    goal: Cell
    success: bool
    reason: str  # goal, step-limit or stuck; a pilot's own outcome (no-path, gather-timeout) if it gave one
    path: list[Cell]
    steps: int
    denied: dict[str, int]
    messages: CounterSnapshot
    processes: int
    pids: list[int]
    wall_s: float
    startup_s: float
    run_s: float  # from START to the mover's STOP
    decision_s: list[float]
    faults: list[str]
    departed: list[int] = field(default_factory=list)
    memory_kb: list[dict[str, int]] = field(default_factory=list)  # per Catom process
    method: str = "rl"
    rounds: int | None = None  # message rounds from START to the end of the run (in memory only)
    loss: float = 0.0  # share of module-to-module messages lost on purpose
    world_loss: float = 0.0  # share of world messages lost on purpose
    route: str = "direct"  # how the mover was guided: towards the goal, or hop by hop along an MM route
    hops: int | None = None  # hops of the route planned before the run (None: direct)

    @property
    def motions(self) -> int:
        return len(self.path) - 1

    def to_json(self) -> dict[str, Any]:
        m = self.messages
        decisions = sorted(self.decision_s)
        return {
            "success": self.success,
            "motions": self.motions,
            "path": [list(c) for c in self.path],
            "messages": result_messages(m),
            "processes": self.processes,
            "pids": self.pids,
            "wall_s": round(self.wall_s, 4),
            "scenario": self.scenario,
            "transport": self.transport,
            "method": self.method,
            "rounds": self.rounds,
            "loss": self.loss,
            "world_loss": self.world_loss,
            "route": self.route,
            "hops": self.hops,
            "goal": list(self.goal),
            "reason": self.reason,
            "steps": self.steps,
            "denied": self.denied,
            "faults": self.faults,
            "departed": self.departed,
            "startup_s": round(self.startup_s, 4),
            "run_s": round(self.run_s, 4),
            "decision_ms": {
                "count": len(decisions),
                "mean": round(1000 * sum(decisions) / len(decisions), 4) if decisions else None,
                "max": round(1000 * decisions[-1], 4) if decisions else None,
            },
        }
