"""The physics authority: lattice, VisibleSim's motion rules, worlds, faults, scaffolds, environments.

Importing ``catomnav.sim`` loads neither gymnasium nor pettingzoo (the firmware imports this
package), yet registers the Gymnasium id ``catomnav/Navigate-v0`` (``gym_registration``): after
``import catomnav.sim``, ``gym.make("catomnav/Navigate-v0", render_mode="rgb_array")`` works. The
environments load on first use: ``from catomnav.sim import NavigationEnv`` or ``from catomnav.sim import multi_nav_v0``.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

from .gym_registration import register_when_gymnasium_loads

_LAZY = {"NavigationEnv": "navigation_env", "RewardConfig": "navigation_core", "MultiNavigationEnv": "multi_navigation_env"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


register_when_gymnasium_loads()
