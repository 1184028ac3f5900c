"""Gymnasium environment: one 3D Catom finds its way to a goal through a (faulty) static scaffold."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .env_render import RENDER_MODES, EnvRenderer, Frame, RenderConfig, check_render_mode
from .fault_model import FaultModel, FaultSchedule
from .faults import Fault, FaultyCell
from .hop_plan import HopPlan, Router
from .lattice import Cell
from .motion_graph import MotionGraph
from .motion_rules import DEFAULT_RULE, motion_rules
from .navigation_core import (
    CellView,
    GoalDistances,
    RewardConfig,
    TripLog,
    ViewCache,
    action_index,
    cell_view,
    local_faults,
    navigation_observation_space,
    shaped_reward,
)
from .navigation_memory import NavigationMemory
from .observation import DEFAULT_LAYOUT, Choices, Observer
from .planned_distance import PlannedDistance
from .scenarios import Scenario, ScenarioError, get_scenario

__all__ = ["NavigationEnv", "RewardConfig"]


class NavigationEnv(gym.Env[dict[str, np.ndarray], int]):
    """One mobile Catom navigates, by single rotations, to a goal cell of a static scaffold.

    ## Description
    The scenario's mover moves while every other Catom stays put (VisibleSim's motion rule, see
    ``catomnav.sim.motion_rules``). It knows only what its connectors and its neighbours' answers
    tell it (``catomnav.sim.local_view``); faults (broken connectors, faulty cells, dead modules)
    show only through that view. The policy picks the target cell of the next rotation.

    ## Action Space
    ``Discrete(18)`` in the default ``local-v1`` layout: one slot per candidate direction (12
    neighbour directions, then the 6 square-face directions), the same world direction in both
    layer parities. ``Discrete(20)`` in the paper's ``padded-v1`` layout: an index into the list of
    candidates. Masks come from :meth:`action_masks` (sb3-contrib's convention). A masked action
    is a failed attempt (the Catom stays and pays the penalties, ``info["invalid_action"]``); an
    action outside the space raises ``ValueError``.

    ## Observation Space
    ``Dict`` of float32 boxes, keys in the order SB3 flattens them:

    | layout | key | shape | meaning |
    |---|---|---|---|
    | local-v1 | goal | 3 | goal minus own centre, in block units |
    | local-v1 | mask | 18 | slots believed feasible (not yet denied here) |
    | local-v1 | occupancy | 54 | known Catoms within two lattice steps |
    | local-v1 | visited | 18 | visits so far of each slot's target cell, capped at 3, / 3 |
    | hop-v1 | (local-v1's keys) and planned | 18 | change in planned motions to the (local) goal, -1..1; 2: a trap |
    | padded-v1 | candidates | 20x3 | feasible target cells, zero padded; last row = goal |
    | padded-v1 | goal | 3 | goal cell |

    ## Rewards
    ``r = (d(s_prev) - d(s)) - c1 - c2 * [s visited before] + R_goal * [s = goal]`` where ``d`` is
    the number of motions to the goal on the current (faulty) motion graph; a cell from which the
    goal cannot be reached counts as one motion further than the farthest reachable cell.

    ## Starting State
    The scenario's start cell (``start="fixed"``, the paper's protocol) or a goal cell drawn at
    random (``start="goals"``, the paper's proposed extension); a goal drawn from the scenario's
    goals (another one than the start); faults drawn by the fault model, if any.

    ## Routes
    With a ``router`` (a planner's route, computed before the run: ``catomnav.planner.mm_route``),
    the Catom navigates hop by hop: the observation's goal is the local goal of the plan
    (:class:`~catomnav.sim.hop_plan.HopPlan`), the final goal on the last hop; the reward and the
    episode's end stay those of the final goal. ``info["hops"]`` is the plan's number of hops and
    ``info["hop_retries"]`` how often a closed local goal was replaced (both only with a router).

    ## Episode End
    Terminated on reaching the goal, or when no action is left (``info["stuck"]``, so that an
    all-false mask never reaches the learner). Truncated after ``max_steps`` attempts.

    ## Arguments
    ``scenario`` (name or :class:`Scenario`), ``goals`` (override), ``start``, ``max_steps``,
    ``reward`` (:class:`RewardConfig`), ``layout``, ``rule`` (a physical motion rule), ``fault_model``,
    ``render_mode`` (``"rgb_array"``: :meth:`render` returns the picture; ``"human"``: a matplotlib
    window, drawn off screen when there is no display), ``render`` (a :class:`RenderConfig`).
    ``router`` (default: none, towards the goal directly; ``reset`` option ``router`` for one episode).
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": RenderConfig().fps}

    def __init__(
        self,
        scenario: str | Scenario = "paper-3mm",
        *,
        goals: Sequence[Cell] | None = None,
        start: str = "fixed",
        max_steps: int = 50,
        reward: RewardConfig | None = None,
        layout: str = DEFAULT_LAYOUT,
        rule: str = DEFAULT_RULE,
        fault_model: FaultModel | None = None,
        render_mode: str | None = None,
        render: RenderConfig | None = None,
        router: Router | None = None,
    ) -> None:
        self.render_mode = check_render_mode(render_mode)
        self._renderer = EnvRenderer(render_mode, render) if render_mode is not None else None
        if render is not None:
            self.metadata = {**type(self).metadata, "render_fps": render.fps}
        self.scenario = get_scenario(scenario) if isinstance(scenario, str) else scenario
        if start not in ("fixed", "goals"):
            raise ValueError(f"start must be 'fixed' or 'goals', got {start!r}")
        rules = motion_rules(rule)
        if rules.variant.start_rule is not None:
            raise ValueError(f"rule {rule!r} is a graph-building variant, not a physical motion rule")
        if max_steps < 1:
            raise ValueError("max_steps must be at least 1")
        self.rules = rules
        self.start_mode = start
        self.max_steps = max_steps
        self.reward_config = reward or RewardConfig()
        self.fault_model = fault_model
        self.router = router
        world = self.scenario.world()
        self.graph = MotionGraph(world, self.scenario.mover, rule)
        self.goals: tuple[Cell, ...] = tuple(goals) if goals is not None else self.scenario.goals
        if not self.goals:
            raise ScenarioError(f"scenario {self.scenario.name} has no goal to navigate to")
        for g in self.goals:
            if g not in self.graph.index:
                raise ScenarioError("goal {},{},{} is not a cell the mover can ever reach".format(*g))
        self._grid = world.grid
        self._static = frozenset(self.graph.module_at)
        self.observer = Observer(layout)
        self.planned = PlannedDistance(self.graph) if layout == "hop-v1" else None  # the plan's designed structure
        self.observation_space = navigation_observation_space(layout, self._grid)
        self.action_space = spaces.Discrete(self.observer.layout.n_actions)
        self._views = ViewCache()
        self._faults: tuple[Fault, ...] = ()
        self._resolved = self.graph.resolve(())
        self._goal: Cell = self.goals[0]
        self._memory = NavigationMemory(self.scenario.start, self._goal)
        self._log = TripLog(self._goal, [self.scenario.start], None)
        self._plan = HopPlan(None, self.scenario.start, self._goal)
        self._choices: Choices | None = None

    # --- what the Catom sees ---------------------------------------------------------------
    def _view(self, cell: Cell) -> CellView:
        """The static structure around ``cell`` never changes: the cell and the faults near it decide the view."""
        key = (self.graph.index[cell], local_faults(cell, self._resolved))
        return self._views.get(key) or self._views.put(
            key, cell_view(cell, self._grid, self._static.__contains__, self._resolved, self.rules, self.observer)
        )

    def _observe(self) -> dict[str, np.ndarray]:
        view = self._view(self._memory.cell)
        memory = self._memory
        self._choices, obs = memory.question(self.observer, view.believed, view.occupancy.copy(), self.planned, view.sensed)
        return obs

    @property
    def current_choices(self) -> Choices:
        """The actions of the current state: each action's target cell (None if masked)."""
        assert self._choices is not None, "call reset() first"
        return self._choices

    @property
    def current_faults(self) -> tuple[Fault, ...]:
        return self._faults

    def observations_everywhere(self, goal: Cell) -> list[tuple[dict[str, np.ndarray], np.ndarray]]:
        """The first observation and mask the Catom would get in every reachable cell, for ``goal``.

        A fixed probe set for comparing policies decision by decision (export parity, quantisation).
        """
        out = []
        for cell in self.graph.nodes:
            view = self._view(cell)
            choices = self.observer.choices(cell, view.believed)
            if choices.mask.any():
                towards = None if self.planned is None else (lambda c, planned=self.planned: planned(c, goal))
                obs = self.observer.observe(cell, goal, choices, view.occupancy.copy(), {cell}, towards)
                out.append((obs, choices.mask))
        return out

    def action_masks(self) -> np.ndarray:
        """Valid actions in the current state (what sb3-contrib's MaskablePPO asks for)."""
        assert self._choices is not None, "call reset() first"
        return self._choices.mask.copy()

    # --- dynamics --------------------------------------------------------------------------
    def _set_faults(self, faults: Sequence[Fault]) -> None:
        self._faults = tuple(faults)
        self._resolved = self.graph.resolve(self._faults)
        self._succ = self.graph.mask(self._faults).successors
        self._distances = GoalDistances.to(self.graph, self._goal, self._faults)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Options: ``goal``, ``start`` (cells), ``faults`` (a list of faults or a :class:`FaultSchedule`), ``router``."""
        super().reset(seed=seed)
        options = options or {}
        rng = self.np_random
        self._goal = tuple(options["goal"]) if "goal" in options else self.goals[rng.integers(len(self.goals))]
        if "start" in options:
            start = tuple(options["start"])
        elif self.start_mode == "goals":
            starts = [g for g in self.goals if g != self._goal and self.graph.distance(g, self._goal) is not None]
            start = starts[rng.integers(len(starts))] if starts else self.scenario.start
        else:
            start = self.scenario.start
        for name, cell in (("goal", self._goal), ("start", start)):
            if cell not in self.graph.index:
                raise ValueError("{} {},{},{} is not a cell the mover can reach".format(name, *cell))
        self._plan = HopPlan(options.get("router", self.router), start, self._goal)  # type: ignore[arg-type]
        self._memory = NavigationMemory(start, self._plan.local_goal)  # type: ignore[arg-type]
        schedule = options.get("faults")
        if schedule is None and self.fault_model is not None:
            schedule = self.fault_model.sample(rng, self.graph, start, self._goal)  # type: ignore[arg-type]
        if not isinstance(schedule, FaultSchedule):
            schedule = FaultSchedule(tuple(schedule or ()))
        self._schedule = schedule
        self._set_faults(schedule.initial)
        self._log = TripLog(self._goal, [start], self._distances.exact(start))  # type: ignore[arg-type]
        obs = self._observe()
        if self.render_mode == "human":
            self.render()
        return obs, self._info(stuck=False, invalid=False)

    def step(self, action: int):
        if self._choices is None:
            raise RuntimeError("call reset() before step()")
        index = action_index(action, int(self.action_space.n))
        log, memory = self._log, self._memory
        before = self._distances(memory.cell)
        target = self._choices.targets[index]
        invalid = target is None
        hop_made = False
        if target is not None and self.graph.index.get(target, -1) in self._succ[self.graph.index[memory.cell]]:
            revisit = memory.moved(target)
            log.motions += 1
            log.path.append(target)
            hop_made = self._plan.advance(target)
        elif target is not None:
            memory.refused(target)
            log.denials += 1
            revisit = True
        else:
            memory.steps += 1  # a masked action: a failed attempt, nothing learnt
            revisit = True
        if not hop_made:
            self._plan.attempted(memory.cell)
        memory.goal = self._plan.local_goal
        for fault in self._schedule.appearing_at(memory.steps):
            self._set_faults((*self._faults, fault))
        reached = memory.cell == self._goal
        reward = shaped_reward(self.reward_config, before, self._distances(memory.cell), revisit, reached)
        obs = self._observe()
        stuck = not reached and not self._choices.mask.any()
        terminated = reached or stuck
        truncated = not terminated and memory.steps >= self.max_steps
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, self._info(stuck, invalid)

    def _info(self, stuck: bool, invalid: bool) -> dict[str, Any]:
        memory = self._memory
        info = self._log.info(self._distances.exact(memory.cell), memory.steps, stuck, invalid, self._faults)
        if self._plan.router is None:
            return info
        return {**info, "hops": self._plan.hops, "hop_retries": self._plan.retries}

    # --- pictures --------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """The structure, the mover, its goal, its path so far and the faults (``render_mode`` decides where)."""
        if self._renderer is None:
            gym.logger.warn("render() without a render_mode: pass render_mode='rgb_array' or 'human' to the environment")
            return None
        memory = self._memory
        faulty = [f.cell if isinstance(f, FaultyCell) else self.graph.static_cells.get(f.module) for f in self._faults]
        frame = Frame(
            static=sorted(self._static),
            movers=[memory.cell],
            goals=[self._goal],
            paths=[self._log.path],
            title=f"{self.scenario.name}: step {memory.steps}, {self._log.motions} motions",
            faulty=[c for c in faulty if c is not None],
        )
        return self._renderer.render(frame)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
