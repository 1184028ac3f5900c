"""Sub-commands of ``catomnav``; each module has ``register(subparsers)`` and a ``run(args)``."""

from . import astar, motions, render, scenario

COMMANDS = (motions, astar, scenario, render)
