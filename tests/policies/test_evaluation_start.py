"""An evaluation episode whose faults leave the start without a motion ends at once, counted apart, never asking the agent."""

from catomnav.policies.evaluation import run_episode
from catomnav.sim.faults import FaultyCell
from catomnav.sim.navigation_env import NavigationEnv


class NeverAsked:
    name = "never-asked"

    def begin(self, env, info):
        raise AssertionError("the agent was asked to begin")

    def act(self, env, obs, info):
        raise AssertionError("the agent was asked to act")


def test_a_start_closed_on_every_side_ends_the_episode_as_stuck_and_unreachable():
    env = NavigationEnv("paper-3mm")
    start, goal = env.scenario.start, env.goals[0]
    closed = [FaultyCell(cell) for cell in env.graph.successors(start, [])]
    info = run_episode(NeverAsked(), env, {"goal": goal, "start": start, "faults": closed})
    assert info["stuck"] and not info["success"] and info["unreachable"] and info["motions"] == 0
