"""Sub-commands of ``catomnav``; each module has ``register(subparsers)`` and a ``run(args)``."""

from . import astar, evaluate, motions, policy, render, scenario, train

COMMANDS = (motions, astar, scenario, render, train, evaluate, policy)
