"""PettingZoo environment: several 3D Catoms navigate at once through one scaffold, each to its own goal."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from .env_render import RENDER_MODES, EnvRenderer, Frame, RenderConfig, check_render_mode
from .faults import Fault, FaultyCell
from .lattice import Cell, neighbours
from .local_view import BelievedMotion
from .motion_graph import MotionGraph
from .motion_rules import DEFAULT_RULE, EMPTY, OCCUPIED, motion_rules
from .navigation_core import (
    GoalDistances,
    RewardConfig,
    TripLog,
    ViewCache,
    action_index,
    local_faults,
    navigation_observation_space,
    shaped_reward,
)
from .navigation_memory import NavigationMemory
from .observation import DEFAULT_LAYOUT, Choices, Observer
from .scenarios import Scenario, get_scenario
from .state_view import StateViews
from .world import Motion, StateArray


@dataclass(frozen=True)
class MultiRewardConfig(RewardConfig):
    """The single-agent reward constants plus the cost of losing a conflict (a forced wait)."""

    conflict_penalty: float = 0.5


@dataclass
class _Catom:
    """One agent during an episode: its memory (what it observes), its metrics, its module id."""

    memory: NavigationMemory
    log: TripLog
    distances: GoalDistances
    module: int
    choices: Choices | None = None
    believed: tuple[BelievedMotion, ...] = ()
    around: bytes = b""  # occupancy within two steps when it last observed
    conflicts: int = 0


VIEW_CACHE_LIMIT = 100_000  # views (about 1.3 kB each) kept before the cache starts over

# What became of an agent's attempt in one step (and whether it ends in a cell visited before).
MOVED, DENIED, CONFLICT, INVALID, WAIT, STUCK = "moved", "denied", "conflict", "invalid", "wait", "stuck"


class MultiNavigationEnv(ParallelEnv[str, dict[str, np.ndarray], int | None]):
    """Several mobile Catoms navigate, by single rotations and all at once, each to a goal cell of a static scaffold.

    ## Description
    The single-agent task (:class:`~catomnav.sim.navigation_env.NavigationEnv`) with ``agents`` mobile
    Catoms in one structure. Each agent sees what its own connectors and neighbours tell it, and the
    other agents are modules like any other there: they fill cells, answer queries, serve as pivots,
    and change which motions are feasible. Every step, all agents choose at once; the motions are
    then resolved by the rule below and carried out.

    ## Conflict rule
    The agents are taken in a priority order that rotates with the step (at step ``t``, the agents
    still present in index order, starting from the ``t % n``-th of those ``n``). The motions are
    carried out one after another in that order: an agent carries out one of the motions it believes
    in (a pivot and link of its view into the target it chose), if the true occupancy that the
    earlier motions left allows it, so every motion obeys the motion rule on the real world. On top
    of that, the Catom-level guard of the traffic light holds for the step: a cell that a Catom
    leaves or enters is claimed, and no other Catom enters it; a Catom that moves is never a pivot
    (neither before nor after its motion); a Catom that served as a pivot stays put. An agent that
    loses a claim, or whose motion the earlier motions made infeasible, waits: that is a *conflict*
    (``info["conflict"]``; it costs ``conflict_penalty``). A motion that the world would have
    refused anyway (the lock test that the local view cannot see) is a *denial*, remembered as in
    the single env; an agent forgets its denials when it moves or when the occupancy within two
    steps of it changes. Agents move only through the cells of the static structure's motion graph
    (where a lone Catom could go): a motion elsewhere, which only another agent as pivot could
    allow, is not offered, so every agent stays in the scaffold. Two agents side by side in a narrow
    passage can freeze each other for good (each one's rotation needs the other's cell empty).

    ## Action Space
    ``Discrete(18)`` per agent (``local-v1``), the single env's action slots. A masked action is a
    failed attempt (the agent stays and pays the penalties, ``info["invalid_action"]``); ``None`` is a
    wait. An agent with no valid action at all waits whatever it asks (``info["stuck"]``): unlike in
    the single env this does not end its episode, since the other Catoms may free its way.

    ## Observation Space
    Per agent, the single env's ``Dict`` (same :class:`~catomnav.sim.observation.Observer` and
    layout, so a single-agent policy reads it unchanged) plus ``action_mask`` (int8, PettingZoo's
    convention; the same as ``mask``).

    ## Rewards
    Per agent, the single env's ``r = (d(s_prev) - d(s)) - c1 - c2 * [s visited before] + R_goal *
    [s = goal]`` (staying counts as a revisit), minus ``conflict_penalty`` for a conflict. ``d`` is
    the number of motions to the agent's goal on the motion graph of the static structure alone (the
    other agents are left out: they move, and the oracle must not depend on them).

    ## Starting State
    The placement rule: the cells of the scenario mover's motion graph in breadth-first order from
    its start (so agent 0 is the scenario's mover, in its cell, and the others the nearest cells,
    next to the bottom meta-modules), skipping goal cells and cells from which no goal can be
    reached, first keeping the agents apart (no two touch), then, if the structure has no room for
    that, letting them touch. ``start="random"`` applies the same rule to the cells in a
    random order. Each agent's goal is drawn among the scenario's goals reachable from its start;
    agents may share a goal.

    ## Episode End
    An agent is terminated when it reaches its goal: it leaves the scaffold there (handed on to the
    next unit, as in RePoSt's streams), so its Catom leaves the world and the agent leaves
    ``agents``. Every agent left is truncated after ``max_steps`` steps.

    ## Arguments
    ``scenario`` (name or :class:`Scenario`), ``agents``, ``start`` (``"fixed"`` or ``"random"``),
    ``max_steps``, ``reward`` (:class:`MultiRewardConfig`), ``layout``, ``rule``, ``view_cache``
    (one :class:`ViewCache` shared by environments of the same scenario and rule, such as the
    parallel copies of a training run, so that they compute each view once), ``render_mode``
    (``"rgb_array"`` or ``"human"``, as the single env's) and ``render`` (a :class:`RenderConfig`).
    Reset options: ``starts`` and ``goals`` (a cell per agent), ``faults`` (present from the start).

    ## State
    :meth:`state` (in ``state_space``, a float32 ``Box`` of ``7 * len(possible_agents)`` values in
    [0, 1]): for each possible agent in order, its cell and its goal divided by the grid's size per
    axis, then 1 while it is in ``agents`` (0 once it arrived or was truncated, its last cell kept).
    The structure itself is static, so the agents' cells and goals are the whole changing state.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": RenderConfig().fps, "name": "multi_nav_v0"}

    def __init__(
        self,
        scenario: str | Scenario = "paper-3mm",
        agents: int = 2,
        *,
        start: str = "fixed",
        max_steps: int = 50,
        reward: RewardConfig | None = None,
        layout: str = DEFAULT_LAYOUT,
        rule: str = DEFAULT_RULE,
        render_mode: str | None = None,
        view_cache: ViewCache | None = None,
        render: RenderConfig | None = None,
    ) -> None:
        self.scenario = get_scenario(scenario) if isinstance(scenario, str) else scenario
        if agents < 1:
            raise ValueError("agents must be at least 1")
        if start not in ("fixed", "random"):
            raise ValueError(f"start must be 'fixed' or 'random', got {start!r}")
        if max_steps < 1:
            raise ValueError("max_steps must be at least 1")
        self.rules = motion_rules(rule)
        if self.rules.variant.start_rule is not None:
            raise ValueError(f"rule {rule!r} is a graph-building variant, not a physical motion rule")
        self.start_mode = start
        self.max_steps = max_steps
        if reward is None or not isinstance(reward, MultiRewardConfig):
            reward = MultiRewardConfig(**asdict(reward or RewardConfig()))
        self.reward_config: MultiRewardConfig = reward
        self.render_mode = check_render_mode(render_mode)
        self._renderer = EnvRenderer(render_mode, render) if render_mode is not None else None
        if render is not None:
            self.metadata = {**type(self).metadata, "render_fps": render.fps}
        world = self.scenario.world()
        self.graph = MotionGraph(world, self.scenario.mover, rule)
        self.goals: tuple[Cell, ...] = self.scenario.goals
        for g in self.goals:
            if g not in self.graph.index:
                raise ValueError("goal {},{},{} is not a cell the mover can ever reach".format(*g))
        world.remove(self.scenario.mover)
        self._structure: StateArray = world.states
        self._structure_cells = sorted(world.cells)
        self.observer = Observer(layout)
        self._views = view_cache if view_cache is not None else ViewCache(VIEW_CACHE_LIMIT)
        self._state_views = StateViews(world.states, self.rules, targets=self.graph.index)
        # goal k reachable from node i of the graph (and not already there)
        self._reach = np.array([self.graph.distances_to(g, []) > 0 for g in self.goals])
        self._goal_cells = frozenset(self.goals)
        self.possible_agents: list[str] = [f"catom_{k}" for k in range(agents)]
        first_id = max(self.scenario.base_world.ids) + 1
        self._module_ids = {a: self.scenario.mover if k == 0 else first_id + k - 1 for k, a in enumerate(self.possible_agents)}
        n_actions = self.observer.layout.n_actions
        self._observation_spaces = {
            a: spaces.Dict(
                {
                    **navigation_observation_space(layout, world.grid).spaces,
                    "action_mask": spaces.Box(0, 1, (n_actions,), np.int8),
                }
            )
            for a in self.possible_agents
        }
        self._action_spaces = {a: spaces.Discrete(n_actions) for a in self.possible_agents}
        self.state_space = spaces.Box(0.0, 1.0, (7 * agents,), np.float32)
        self._state_scale = np.array(world.grid.size * 2, dtype=np.float32)
        self._fixed_starts = self._place(self.graph.nodes)
        self._np_random: np.random.Generator | None = None
        self.agents: list[str] = []
        self.step_motions: list[Motion] = []
        self._catoms: dict[str, _Catom] = {}
        self._faults: tuple[Fault, ...] = ()
        self._resolved = self.graph.resolve(())
        self._steps = 0

    def observation_space(self, agent: str) -> spaces.Dict:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self._action_spaces[agent]

    @property
    def np_random(self) -> np.random.Generator:
        if self._np_random is None:
            self._np_random, _ = seeding.np_random()
        return self._np_random

    # --- what an agent sees ----------------------------------------------------------------
    def _observe(self, agent: str) -> dict[str, np.ndarray]:
        catom = self._catoms[agent]
        cell = catom.memory.cell
        around = self._state_views.around(self._states, cell)
        if around != catom.around:
            catom.memory.denied.clear()
            catom.around = around
        key = (cell, around, local_faults(cell, self._resolved))
        view = self._views.get(key) or self._views.put(key, self._state_views.view(self._states, cell, self._resolved))
        catom.believed = view.believed
        catom.choices, obs = catom.memory.question(self.observer, view.believed, view.occupancy.copy())
        obs["action_mask"] = catom.choices.mask.astype(np.int8)
        return obs

    def cell_of(self, agent: str) -> Cell:
        return self._catoms[agent].memory.cell

    def goal_of(self, agent: str) -> Cell:
        return self._catoms[agent].log.goal

    def current_choices(self, agent: str) -> Choices:
        """The agent's actions in the current state: each action's target cell (None if masked)."""
        choices = self._catoms[agent].choices
        assert choices is not None, "call reset() first"
        return choices

    @property
    def current_faults(self) -> tuple[Fault, ...]:
        return self._faults

    # --- episodes --------------------------------------------------------------------------
    def _place(self, order: Sequence[Cell]) -> list[Cell]:
        """The placement rule (class docstring) applied to the cells in ``order``."""
        index = self.graph.index
        eligible = [c for c in order if c not in self._goal_cells and self._reach[:, index[c]].any()]
        n = len(self.possible_agents)
        starts: list[Cell] = []
        near: set[Cell] = set()
        for c in eligible:
            if len(starts) < n and c not in near:
                starts.append(c)
                near.add(c)
                near.update(neighbours(c))
        placed = set(starts)
        for c in eligible:
            if len(starts) < n and c not in placed:
                starts.append(c)
        if len(starts) < n:
            raise ValueError(f"scenario {self.scenario.name} has room for {len(starts)} navigating Catoms, not {n}")
        return starts

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        """Options: ``starts``, ``goals`` (one cell per agent), ``faults`` (a list of faults)."""
        if seed is not None or self._np_random is None:
            self._np_random, _ = seeding.np_random(seed)
        rng = self.np_random
        options = options or {}
        n = len(self.possible_agents)
        if "starts" in options:
            starts = [tuple(c) for c in options["starts"]]
        elif self.start_mode == "fixed":
            starts = list(self._fixed_starts)
        else:
            starts = self._place([self.graph.nodes[i] for i in rng.permutation(self.graph.n_nodes)])
        if len(starts) != n or len(set(starts)) != n:
            raise ValueError(f"starts must be {n} distinct cells")
        for cell in starts:
            if cell not in self.graph.index:
                raise ValueError("start {},{},{} is not a cell the mover can reach".format(*cell))
        if "goals" in options:
            goals = [tuple(c) for c in options["goals"]]
            if len(goals) != n:
                raise ValueError(f"goals must be {n} cells")
        else:
            goals = []
            for cell in starts:
                reachable = np.flatnonzero(self._reach[:, self.graph.index[cell]])
                if not len(reachable):
                    raise ValueError("no goal can be reached from start {},{},{}".format(*cell))
                goals.append(self.goals[int(reachable[rng.integers(len(reachable))])])
        self._faults = tuple(options.get("faults", ()))
        self._resolved = self.graph.resolve(self._faults)
        self._states = self._structure.copy()
        self._at: dict[Cell, str] = {}
        self._catoms = {}
        for agent, cell, goal in zip(self.possible_agents, starts, goals, strict=True):
            if goal not in self.graph.index:
                raise ValueError("goal {},{},{} is not a cell the mover can reach".format(*goal))
            self._states.set(cell, OCCUPIED)
            self._at[cell] = agent  # type: ignore[index]
            distances = GoalDistances.to(self.graph, goal, self._faults)  # type: ignore[arg-type]
            log = TripLog(goal, [cell], distances.exact(cell))  # type: ignore[arg-type]
            memory = NavigationMemory(cell, goal)  # type: ignore[arg-type]
            self._catoms[agent] = _Catom(memory, log, distances, self._module_ids[agent])
        self.agents = list(self.possible_agents)
        self._steps = 0
        self.step_motions = []
        observations = {a: self._observe(a) for a in self.agents}
        if self.render_mode == "human":
            self.render()
        return observations, {a: self._info(a, WAIT, done=False) for a in self.agents}

    def step(self, actions: dict[str, int | None]):
        if not self.agents:
            raise RuntimeError("no agent is left: call reset()")
        live = self.agents
        missing = [a for a in live if a not in actions]
        if missing:
            raise ValueError(f"no action for {', '.join(missing)}")
        shift = self._steps % len(live)
        self._steps += 1
        before = {a: self._catoms[a].distances(self._catoms[a].memory.cell) for a in live}
        pre = self._states.copy()
        claimed: set[Cell] = set()
        pivots: set[Cell] = set()
        self.step_motions = []
        outcomes = {a: self._attempt(a, actions[a], pre, claimed, pivots) for a in live[shift:] + live[:shift]}
        arrived = set()
        for agent in live:
            cell = self._catoms[agent].memory.cell
            if cell == self._catoms[agent].log.goal:
                arrived.add(agent)
                self._states.set(cell, EMPTY)
                del self._at[cell]
        cfg = self.reward_config
        truncate = self._steps >= self.max_steps
        observations, rewards, terminations, truncations, infos = {}, {}, {}, {}, {}
        for agent in live:
            catom = self._catoms[agent]
            outcome, revisit = outcomes[agent]
            done = agent in arrived
            reward = shaped_reward(cfg, before[agent], catom.distances(catom.memory.cell), revisit, done)
            rewards[agent] = reward - cfg.conflict_penalty if outcome == CONFLICT else reward
            observations[agent] = self._observe(agent)
            terminations[agent] = done
            truncations[agent] = truncate and not done
            infos[agent] = self._info(agent, outcome, done)
        self.agents = [a for a in live if not (terminations[a] or truncations[a])]
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    # --- the global state and pictures -----------------------------------------------------
    def state(self) -> np.ndarray:
        """Every agent's cell, goal and presence, scaled into [0, 1] (class docstring, ``## State``)."""
        if not self._catoms:
            raise RuntimeError("call reset() before state()")
        out = np.zeros(self.state_space.shape, np.float32)
        live = set(self.agents)
        for k, agent in enumerate(self.possible_agents):
            catom = self._catoms[agent]
            out[7 * k : 7 * k + 6] = np.array((*catom.memory.cell, *catom.log.goal), np.float32) / self._state_scale
            out[7 * k + 6] = agent in live
        return out

    def render(self) -> np.ndarray | None:
        """The structure, every agent still present (one colour each), the goals, the paths and the faults."""
        if self._renderer is None:
            warnings.warn("render() without a render_mode: pass render_mode='rgb_array' or 'human'", stacklevel=2)
            return None
        live = [self._catoms[a] for a in self.agents]
        faulty = [f.cell if isinstance(f, FaultyCell) else self.graph.static_cells.get(f.module) for f in self._faults]
        frame = Frame(
            static=self._structure_cells,
            movers=[c.memory.cell for c in live],
            goals=sorted({c.log.goal for c in live}),
            paths=[c.log.path for c in live],
            title=f"{self.scenario.name}: step {self._steps}, {len(live)} of {len(self.possible_agents)} Catoms on their way",
            faulty=[c for c in faulty if c is not None],
        )
        return self._renderer.render(frame)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()

    def _attempt(
        self, agent: str, action: int | None, pre: StateArray, claimed: set[Cell], pivots: set[Cell]
    ) -> tuple[str, bool]:
        """Resolve one agent's action under the conflict rule; returns the outcome and whether it revisits."""
        catom = self._catoms[agent]
        memory = catom.memory
        assert catom.choices is not None
        if not catom.choices.mask.any() or action is None:
            memory.steps += 1
            return (STUCK if not catom.choices.mask.any() else WAIT), True
        target = catom.choices.targets[action_index(action, self.observer.layout.n_actions)]
        if target is None:
            memory.steps += 1
            return INVALID, True
        cell = memory.cell
        # The true motions are among the believed ones (same faults; the view only misses cells), so
        # checking the believed links into the target against the true neighbourhood is enough.
        candidates = [m for m in catom.believed if m.target == target]
        p, rules = cell[2] & 1, self.rules
        motion = None
        if cell not in pivots and target not in claimed:
            now = self._states.neighbourhood(rules, cell)
            motion = next((m for m in candidates if m.pivot not in claimed and rules.allows(p, now, m.link)), None)
        if motion is None:
            before = pre.neighbourhood(rules, cell)
            if any(rules.allows(p, before, m.link) for m in candidates):
                memory.steps += 1
                catom.conflicts += 1
                return CONFLICT, True
            memory.refused(target)
            catom.log.denials += 1
            return DENIED, True
        self._states.set(cell, EMPTY)
        self._states.set(target, OCCUPIED)
        del self._at[cell]
        self._at[target] = agent
        claimed.update((cell, target))
        pivots.add(motion.pivot)
        self.step_motions.append(Motion(catom.module, cell, motion.pivot, target, motion.link))
        catom.log.path.append(target)
        catom.log.motions += 1
        return MOVED, memory.moved(target)

    def _info(self, agent: str, outcome: str, done: bool) -> dict[str, Any]:
        catom = self._catoms[agent]
        assert catom.choices is not None
        stuck = not done and not catom.choices.mask.any()
        distance = catom.distances.exact(catom.memory.cell)
        info = catom.log.info(distance, catom.memory.steps, stuck, outcome == INVALID, self._faults)
        info["conflict"] = outcome == CONFLICT
        info["conflicts"] = catom.conflicts
        return info
