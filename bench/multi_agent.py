"""Multi-agent navigation: agent-steps per second with 8 and 64 Catoms at once, random and policy actions.

An agent-step is one agent acting for one step (a step with n agents left counts n). Random agents
draw a valid action each; the policy is the shipped default acting for every agent in one batch.
"Cold" is the first window of a fresh process; "warm" the best of three after a warm-up.
POGEMA, a popular multi-agent pathfinding grid, does about 30,000-40,000 agent-steps/s on this machine.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from common import best_rate, report

from catomnav.policies.multi_evaluation import SharedPolicyAgent
from catomnav.policies.numpy_policy import load_policy
from catomnav.sim.multi_navigation_env import MultiNavigationEnv

SCENARIO = "scaffold-3x3x3"  # 27 meta-modules, 271 Catoms
WINDOW = 20_000  # agent-steps per timed run
WARM_UP = 60_000  # agent-steps played first, so that the view and rule caches hold the common cases
# (agents, placement, actions): fixed starts crowd the agents at the bottom, random ones spread them out
CASES = [(n, *case) for n in (8, 64) for case in (("fixed", "random"), ("random", "random"), ("fixed", "policy"))]


def runner(env: MultiNavigationEnv, choose: Callable[[dict], dict]) -> Callable[[int], int]:
    """A function playing ``n`` more agent-steps (resetting as episodes end) and returning how many it played."""
    state = {"obs": env.reset(seed=0)[0]}

    def play(n: int) -> int:
        done = 0
        obs = state["obs"]
        while done < n:
            agents = env.agents
            obs = env.step(choose(obs))[0]
            done += len(agents)
            if not env.agents:
                obs = env.reset()[0]
        state["obs"] = obs
        return done

    return play


def random_chooser(env: MultiNavigationEnv) -> Callable[[dict], dict]:
    rng = np.random.default_rng(0)

    def choose(obs: dict) -> dict:
        agents = env.agents
        masks = np.stack([obs[a]["action_mask"] for a in agents]) > 0
        picks = np.argmax(np.where(masks, rng.random(masks.shape), -1.0), axis=1)
        return dict(zip(agents, picks.tolist(), strict=True))

    return choose


def main() -> None:
    policy = SharedPolicyAgent(load_policy("default"))
    rows, data = [], {"scenario": SCENARIO, "window_agent_steps": WINDOW, "warm_up_agent_steps": WARM_UP}
    for n, start, acting in CASES:
        env = MultiNavigationEnv(SCENARIO, n, start=start, max_steps=100)
        choose = random_chooser(env) if acting == "random" else (lambda obs, env=env: policy.actions(env, obs))
        play = runner(env, choose)
        cold = best_rate(lambda play=play: play(WINDOW), repeats=1)
        play(WARM_UP)
        warm = best_rate(lambda play=play: play(WINDOW), repeats=3)
        data[f"{n}_agents_{start}_{acting}"] = {"cold": cold, "warm": warm}
        label = f"{n} agents, {start} starts, {acting} actions: agent-steps/s"
        rows.append((f"{label} (cold)", f"{cold['best_per_s']:,.0f}", ""))
        rows.append((f"{label} (warm)", f"{warm['best_per_s']:,.0f}", "POGEMA: 30,000-40,000" if acting == "random" else ""))
    report("multi_agent", rows, data)


if __name__ == "__main__":
    main()
