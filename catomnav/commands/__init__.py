"""Sub-commands of ``catomnav``; each module has ``register(subparsers)`` and a ``run(args)``."""

from . import (
    astar,
    compare,
    evaluate,
    fault_curves,
    finetune,
    join,
    launch,
    motions,
    policy,
    reconfigure,
    relay,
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
    join,
    relay,
    view,
)
