"""Training in the PettingZoo form: one MaskablePPO policy shared by every Catom (needs torch).

SuperSuit's route (``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1``) gives SB3 one VecEnv
slot per agent, but MaskablePPO cannot get the masks through it, agents that finish early need
``black_death_v3``, and time limits lose their bootstrap (docs/learning.md §2.3).
:class:`AgentSlotVecEnv` is that route in one class of our own, with the masks kept. The policy sees
the single-agent observation (``action_mask`` goes to MaskablePPO, not into the network), so it
exports to the same firmware form and a single-agent policy's weights would fit it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from ..sim.multi_navigation_env import VIEW_CACHE_LIMIT, MultiNavigationEnv, MultiRewardConfig
from ..sim.navigation_core import ViewCache
from .export import export_actor
from .multi_evaluation import DEFAULT_EPISODES, MultiAgentReport, SharedPolicyAgent, evaluate_multi
from .training import GreedyEvaluation, TrainConfig, TrainResult, learn

MASK_KEY = "action_mask"


class AgentSlotVecEnv(VecEnv):
    """An SB3 VecEnv with one slot per (environment, agent), for a policy shared by all agents.

    Slot ``k * n + i`` is agent ``i`` of environment ``k``. Observations are the agents' dicts without
    ``action_mask``; the masks are answered to ``env_method("action_masks")``, as MaskablePPO asks.

    * An agent that finishes ends its slot's episode (``terminal_observation`` in its info, and
      ``TimeLimit.truncated`` on a time limit so that SB3 bootstraps it). Until its environment
      resets, when every agent has finished, the slot plays one-step dummy episodes: a zero
      observation, reward 0, and a one-action mask.
    * An agent with no valid action (it waits) also gets a one-action mask. With a single allowed
      action, the log-probability is 0 whatever the weights, so these steps carry no policy gradient
      and no entropy, instead of the wrong log-probability of an all-false mask.
    """

    def __init__(
        self, env_fns: Sequence[Callable[[], ParallelEnv]], reward_scale: float = 1.0, clock: list[float] | None = None
    ) -> None:
        self.envs = [fn() for fn in env_fns]
        first = self.envs[0]
        self.n_agents = len(first.possible_agents)
        full = first.observation_space(first.possible_agents[0])
        space = spaces.Dict({k: s for k, s in full.spaces.items() if k != MASK_KEY})
        action_space = first.action_space(first.possible_agents[0])
        self.reward_scale = reward_scale
        self.clock = clock if clock is not None else [0.0]
        super().__init__(len(self.envs) * self.n_agents, space, action_space)
        self._obs = {k: np.zeros((self.num_envs, *s.shape), dtype=s.dtype) for k, s in space.spaces.items()}
        self._masks = np.zeros((self.num_envs, int(action_space.n)), dtype=bool)
        self._actions = np.zeros(self.num_envs, dtype=np.int64)

    def _write(self, slot: int, obs: dict[str, np.ndarray] | None) -> None:
        """Store a slot's observation and mask (None: the slot has no agent now)."""
        mask = self._masks[slot]
        if obs is None:
            for buffer in self._obs.values():
                buffer[slot] = 0
            mask[:] = False
        else:
            for key, buffer in self._obs.items():
                buffer[slot] = obs[key]
            mask[:] = obs[MASK_KEY] > 0
        if not mask.any():
            mask[0] = True

    def _reset_env(self, k: int, seed: int | None) -> None:
        options = self._options[k * self.n_agents] or None
        observations, _ = self.envs[k].reset(seed=seed, options=options)
        for i, agent in enumerate(self.envs[k].possible_agents):
            self._write(k * self.n_agents + i, observations.get(agent))

    def _observations(self) -> dict[str, np.ndarray]:
        return {k: v.copy() for k, v in self._obs.items()}

    def reset(self) -> dict[str, np.ndarray]:
        t = time.perf_counter()
        for k in range(len(self.envs)):
            self._reset_env(k, self._seeds[k * self.n_agents])
        self._reset_seeds()
        self._reset_options()
        self.clock[0] += time.perf_counter() - t
        return self._observations()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        t = time.perf_counter()
        rewards = np.zeros(self.num_envs, dtype=np.float32)
        dones = np.ones(self.num_envs, dtype=bool)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for k, env in enumerate(self.envs):
            base = k * self.n_agents
            slots = {agent: base + i for i, agent in enumerate(env.possible_agents)}
            observations, rew, terminated, truncated, step_infos = env.step(
                {agent: int(self._actions[slots[agent]]) for agent in env.agents}
            )
            for agent, obs in observations.items():
                slot = slots[agent]
                rewards[slot] = rew[agent] * self.reward_scale
                infos[slot] = step_infos[agent]
                if terminated[agent] or truncated[agent]:
                    infos[slot]["terminal_observation"] = {key: obs[key] for key in self._obs}
                    infos[slot]["TimeLimit.truncated"] = truncated[agent] and not terminated[agent]
                    self._write(slot, None)
                else:
                    dones[slot] = False
                    self._write(slot, obs)
            if not env.agents:
                self._reset_env(k, None)
        self.clock[0] += time.perf_counter() - t
        return self._observations(), rewards, dones, infos

    def action_masks(self) -> list[np.ndarray]:
        return list(self._masks.copy())

    def close(self) -> None:
        for env in self.envs:
            env.close()

    def _slot_envs(self, indices: VecEnvIndices) -> list[ParallelEnv]:
        return [self.envs[i // self.n_agents] for i in self._get_indices(indices)]

    def has_attr(self, attr_name: str) -> bool:
        return attr_name == "action_masks" or hasattr(self.envs[0], attr_name)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(env, attr_name) for env in self._slot_envs(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for env in self._slot_envs(indices):
            setattr(env, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        if method_name == "action_masks":
            return [self._masks[i].copy() for i in self._get_indices(indices)]
        return [getattr(env, method_name)(*method_args, **method_kwargs) for env in self._slot_envs(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


def make_env(config: TrainConfig, agents: int, views: ViewCache | None = None) -> MultiNavigationEnv:
    """The multi-agent environment of a training config (``start="goals"`` means random starts here)."""
    return MultiNavigationEnv(
        config.scenario,
        agents,
        start="fixed" if config.start == "fixed" else "random",
        max_steps=config.max_steps,
        reward=config.reward,
        layout=config.layout,
        view_cache=views,
    )


def make_vec_env(config: TrainConfig, agents: int, clock: list[float]) -> AgentSlotVecEnv:
    """``config.n_envs`` environments of ``agents`` agents each (``n_envs * agents`` slots), sharing their views."""
    views = ViewCache(VIEW_CACHE_LIMIT)
    factories = [partial(make_env, config, agents, views) for _ in range(config.n_envs)]
    vec = AgentSlotVecEnv(factories, config.reward_scale, clock)
    vec.seed(config.seed)
    return vec


class MultiAgentEvaluation(GreedyEvaluation):
    """Every ``every`` steps: export the actor and run it as the shared policy of ``agents`` Catoms."""

    def __init__(
        self,
        config: TrainConfig,
        agents: int,
        every: int,
        curve: list[dict[str, Any]],
        log: Callable[[str], None],
        episodes: int = DEFAULT_EPISODES,
    ) -> None:
        super().__init__(config, every, curve, log, env=make_env(config, agents))
        self.episodes = episodes

    def evaluate_now(self) -> MultiAgentReport:  # type: ignore[override]
        policy = export_actor(self.model.policy, self.env.observer.layout)
        report = evaluate_multi(SharedPolicyAgent(policy), self.env, self.episodes, self.config.seed)
        self.curve.append({"steps": int(self.num_timesteps), **report.to_json()})
        self.last = report
        makespan = "-" if report.makespan is None else f"{report.makespan:.1f}"
        self.log(
            f"{int(self.num_timesteps):>8} steps: {report.agents} agents, success {report.success_rate:.0%}, all arrived"
            f" {report.all_arrived:.0%}, makespan {makespan}, {report.sum_of_motions:.1f} motions,"
            f" {report.conflicts:.1f} conflicts per episode"
        )
        return report


def learn_multi_agent(
    config: TrainConfig,
    agents: int,
    out_dir: str | Path | None,
    progress_bar: bool = True,
    log: Callable[[str], None] = print,
    extra_callbacks: list[BaseCallback] | None = None,
) -> TrainResult:
    """Train one policy shared by ``agents`` Catoms; ``config.steps`` counts agent-steps (transitions)."""
    if agents < 1:
        raise ValueError("agents must be at least 1")
    if not isinstance(config.reward, MultiRewardConfig):  # so that training.json records the conflict penalty
        config = replace(config, reward=MultiRewardConfig(**asdict(config.reward)))
    return learn(
        config,
        out_dir,
        progress_bar=progress_bar,
        log=log,
        extra_callbacks=extra_callbacks,
        make_vec=partial(make_vec_env, config, agents),
        make_evaluation=partial(MultiAgentEvaluation, config, agents, config.eval_every),
    )
