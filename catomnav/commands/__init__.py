"""Sub-commands of ``catomnav``; each module has ``register(subparsers)`` and a ``run(args)``."""

from . import (
    astar,
    compare,
    evaluate,
    fault_curves,
    finetune,
    launch,
    motions,
    policy,
    reconfigure,
    render,
    scenario,
    train,
    view,
)

COMMANDS = (
    motions,
    astar,
    scenario,
    render,
    train,
    finetune,
    evaluate,
    fault_curves,
    policy,
    launch,
    compare,
    reconfigure,
    view,
)
