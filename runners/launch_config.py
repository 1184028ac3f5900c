"""What one navigation run is to do: the scenario, the transport, the faults, the pilot, the losses."""

from __future__ import annotations

from dataclasses import dataclass

from ..messaging import NO_LOSS, TRANSPORTS, LossModel
from ..modules.gather_navigator import PilotSettings
from ..modules.retry import RetrySettings
from ..planner.route_plan import ROUTES, RouteSettings
from ..policies.numpy_policy import DEFAULT_POLICY
from ..sim.lattice import Cell


@dataclass(frozen=True)
class LaunchConfig:
    """What to run; ``processes`` None means one process per Catom (Zenoh only).

    ``mid_episode`` is the probability that a drawn fault appears on the way rather than at the start;
    ``loss`` the messages lost on purpose, ``retry`` the firmware's timeouts and attempts; ``route``
    ``mm`` hands the mover the planner's meta-module route as its plan (``route_settings``: how it gives
    up on a hop), ``direct`` sends it towards the goal alone.
    """

    scenario: str = "paper-3mm"
    goal: Cell | None = None
    policy: str = DEFAULT_POLICY
    transport: str = "zenoh"
    processes: int | None = None
    faults: int = 0
    kind: str = "connector"
    protocol: str = "on-path"
    mid_episode: float = 0.0
    seed: int = 0
    max_steps: int = 50
    timeout: float = 120.0  # seconds for the run itself, after start-up
    pilot: PilotSettings = PilotSettings()
    loss: LossModel = NO_LOSS
    retry: RetrySettings = RetrySettings()
    route: str = "direct"
    route_settings: RouteSettings = RouteSettings()

    def __post_init__(self) -> None:
        if self.transport not in TRANSPORTS:
            raise ValueError(f"transport must be one of {', '.join(TRANSPORTS)}, got {self.transport!r}")
        if self.processes is not None and self.processes < 1:
            raise ValueError("processes must be at least 1")
        if self.faults < 0:
            raise ValueError("faults must be >= 0")
        if self.max_steps < 1:
            raise ValueError("max_steps must be at least 1")
        if self.route not in ROUTES:
            raise ValueError(f"route must be one of {', '.join(ROUTES)}, got {self.route!r}")
        if not 0.0 <= self.mid_episode <= 1.0:
            raise ValueError("the probability of a fault appearing mid-episode must be in 0..1")
