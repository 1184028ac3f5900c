"""Evaluation in the multi-agent form: a shared policy against independent A* agents, under one conflict rule.

Runs on numpy alone (no torch). Both kinds of agents play the same episodes (same seeds, hence the
same starts and goals) in :class:`~catomnav.sim.multi_navigation_env.MultiNavigationEnv`, whose
conflict rule resolves their simultaneous motions alike. Metrics:

* ``success_rate``: the share of agents that reached their goal;
* ``all_arrived``: the share of episodes in which every agent did;
* ``makespan``: steps until the last agent arrived, averaged over the episodes in which every agent
  arrived (None if there is none);
* ``sum_of_motions``: the motions of all agents in an episode, averaged over all episodes;
* ``conflicts``: motions lost to the conflict rule in an episode, averaged over all episodes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any, Protocol

import numpy as np

from ..sim.motion_graph import UNREACHABLE
from ..sim.multi_navigation_env import MultiNavigationEnv
from .numpy_policy import NumpyPolicy

DEFAULT_EPISODES = 20


class MultiAgent(Protocol):
    name: str

    def actions(self, env: MultiNavigationEnv, obs: dict[str, dict[str, np.ndarray]]) -> dict[str, int | None]:
        """One action (None: wait) for every agent in ``env.agents``."""


class SharedPolicyAgent:
    """One numpy policy acting for every agent, deterministic (argmax over the valid actions), one batch per step."""

    def __init__(self, policy: NumpyPolicy, name: str = "policy") -> None:
        self.policy = policy
        self.name = name

    def actions(self, env: MultiNavigationEnv, obs: dict[str, dict[str, np.ndarray]]) -> dict[str, int | None]:
        agents = env.agents
        masks = np.stack([obs[a]["action_mask"] > 0 for a in agents])
        chosen = self.policy.act_batch(np.stack([self.policy.flatten(obs[a]) for a in agents]), masks)
        return {a: int(k) if m.any() else None for a, k, m in zip(agents, chosen, masks, strict=True)}


class IndependentAStarAgents:
    """Each agent follows a shortest path of the static structure to its goal, blind to the other agents.

    It takes the first offered motion that lies on a shortest path, and waits when none is offered
    (a neighbour in the way, a lost claim): the classic baseline that other Catoms can block.
    """

    name = "astar"

    def actions(self, env: MultiNavigationEnv, obs: dict[str, dict[str, np.ndarray]]) -> dict[str, int | None]:
        index = env.graph.index
        out: dict[str, int | None] = {}
        for agent in env.agents:
            dist = env.graph.distances_to(env.goal_of(agent), env.current_faults)
            d = int(dist[index[env.cell_of(agent)]])
            targets = env.current_choices(agent).targets
            on_path = (k for k, t in enumerate(targets) if t is not None and d != UNREACHABLE and dist[index[t]] == d - 1)
            out[agent] = next(on_path, None)
        return out


def run_multi_episode(
    agent: MultiAgent, env: MultiNavigationEnv, seed: int | None = None, options: dict[str, Any] | None = None
) -> dict[str, dict[str, Any]]:
    """Play one episode; returns every agent's last info."""
    obs, infos = env.reset(seed=seed, options=options)
    final = dict(infos)
    while env.agents:
        obs, _, _, _, infos = env.step(agent.actions(env, obs))
        final.update(infos)
    return final


@dataclass
class MultiAgentReport:
    """The JSON shape of ``catomnav evaluate --multi-agent`` for one kind of agent."""

    agent: str
    agents: int
    episodes: int
    success_rate: float
    all_arrived: float
    makespan: float | None
    sum_of_motions: float
    conflicts: float

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out.pop("agent")
        return out


def evaluate_multi(
    agent: MultiAgent,
    env: MultiNavigationEnv,
    episodes: int = DEFAULT_EPISODES,
    seed: int = 0,
    progress: Callable[[int], None] | None = None,
) -> MultiAgentReport:
    """Run ``episodes`` episodes with seeds ``seed``, ``seed + 1``, ...; the seed decides starts and goals."""
    arrived, makespans, motions, conflicts, everyone = [], [], [], [], []
    for k in range(episodes):
        final = run_multi_episode(agent, env, seed=seed + k)
        success = [i["success"] for i in final.values()]
        arrived += success
        everyone.append(all(success))
        if all(success):
            makespans.append(max(i["steps"] for i in final.values()))
        motions.append(sum(i["motions"] for i in final.values()))
        conflicts.append(sum(i["conflicts"] for i in final.values()))
        if progress:
            progress(k + 1)
    return MultiAgentReport(
        agent=agent.name,
        agents=len(env.possible_agents),
        episodes=episodes,
        success_rate=float(np.mean(arrived)),
        all_arrived=float(np.mean(everyone)),
        makespan=float(np.mean(makespans)) if makespans else None,
        sum_of_motions=float(np.mean(motions)),
        conflicts=float(np.mean(conflicts)),
    )
