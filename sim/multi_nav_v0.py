"""The multi-agent navigation task, importable the way PettingZoo's own environments are.

>>> from catomnav.sim import multi_nav_v0
>>> env = multi_nav_v0.parallel_env(scenario="paper-3mm", agents=3)  # ParallelEnv
>>> aec = multi_nav_v0.env(scenario="paper-3mm", agents=3)  # AEC form, through PettingZoo's conversion

Keyword arguments are those of :class:`~catomnav.sim.multi_navigation_env.MultiNavigationEnv`.
"""

from __future__ import annotations

from typing import Any

from pettingzoo import AECEnv
from pettingzoo.utils import conversions, wrappers

from .multi_navigation_env import MultiNavigationEnv

__all__ = ["env", "parallel_env", "raw_env"]

parallel_env = MultiNavigationEnv


def raw_env(**kwargs: Any) -> AECEnv:
    """The AEC form, PettingZoo's conversion of the parallel environment."""
    return conversions.parallel_to_aec(parallel_env(**kwargs))


def env(**kwargs: Any) -> AECEnv:
    """The AEC form with PettingZoo's usual guards (actions in bounds, calls in order)."""
    return wrappers.OrderEnforcingWrapper(wrappers.AssertOutOfBoundsWrapper(raw_env(**kwargs)))
