"""catomnav's Gymnasium ids, registered as soon as both ``catomnav.sim`` and gymnasium are imported.

Importing gymnasium takes about a second, and a Catom's process imports ``catomnav.sim`` but never
gymnasium; so ``import catomnav.sim`` registers the ids at once if gymnasium is already loaded, and
otherwise right after gymnasium's own import (a hook on the import system), never importing it itself.
Either way ``gym.make("catomnav/Navigate-v0")`` works after ``import catomnav.sim``.
"""

from __future__ import annotations

import importlib.abc
import sys
from collections.abc import Sequence
from importlib.machinery import ModuleSpec, PathFinder
from types import ModuleType

#: Gymnasium id -> entry point (module:class), loaded by ``gym.make`` only.
ENVIRONMENTS: dict[str, str] = {"catomnav/Navigate-v0": f"{__package__}.navigation_env:NavigationEnv"}


def register_environments() -> None:
    """Register every id of :data:`ENVIRONMENTS` that gymnasium does not know yet."""
    import gymnasium

    for env_id, entry_point in ENVIRONMENTS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point)


class _AfterGymnasiumImport(importlib.abc.MetaPathFinder):
    """Finds gymnasium on ``sys.path`` as Python would, and registers the ids once its module has run."""

    def find_spec(self, fullname: str, path: Sequence[str] | None, target: ModuleType | None = None) -> ModuleSpec | None:
        if fullname != "gymnasium":
            return None
        spec = PathFinder.find_spec(fullname, path)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        run_module = spec.loader.exec_module

        def exec_module(module: ModuleType) -> None:
            run_module(module)
            if self in sys.meta_path:
                sys.meta_path.remove(self)
            register_environments()

        spec.loader.exec_module = exec_module  # type: ignore[method-assign]
        return spec


def register_when_gymnasium_loads() -> None:
    """Register now if gymnasium is loaded, else on its import (at most one hook)."""
    if "gymnasium" in sys.modules:
        register_environments()
    elif not any(isinstance(finder, _AfterGymnasiumImport) for finder in sys.meta_path):
        sys.meta_path.insert(0, _AfterGymnasiumImport())
