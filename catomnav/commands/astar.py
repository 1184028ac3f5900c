"""``catomnav astar``: shortest motion paths of a mover to its goals (A*, number of motions)."""

from __future__ import annotations

import argparse

from ..console import UsageError, cell_argument, cell_key, print_json, schema_id, stdout, table
from ..planner.astar import plan
from ..sim.config_xml import read_config
from ..sim.lattice import Cell
from ..sim.motion_rules import DEFAULT_RULE, RULE_NAMES
from ..sim.scenarios import get_scenario
from ..sim.world import World


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "astar",
        help="shortest paths (A*) of the mobile Catom to its goals",
        description="Plan, with A* over the true motion rule, the shortest motion sequence of one Catom to each goal,"
        " every other Catom static. Goals that cannot be reached are reported with length null.",
    )
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scenario", help="built-in scenario (default: paper-3mm); see `catomnav scenario list`")
    where.add_argument("--config", metavar="FILE", help="a VisibleSim config.xml instead of a scenario (needs --mover)")
    p.add_argument("--mover", type=cell_argument, metavar="x,y,z", help="cell of the moving Catom (with --config)")
    p.add_argument(
        "--goal",
        type=cell_argument,
        action="append",
        metavar="x,y,z",
        help="goal cell (repeatable; default: the scenario's goals, or the config's targetList)",
    )
    p.add_argument("--rule", default=DEFAULT_RULE, choices=RULE_NAMES, help=f"motion rule (default: {DEFAULT_RULE})")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(run=run)


def _setting(args: argparse.Namespace) -> tuple[World, int, list[Cell]]:
    if args.config:
        config = read_config(args.config)
        if args.mover is None:
            raise UsageError("--config needs --mover x,y,z (the cell of the moving Catom)")
        mover = config.world.module_at(args.mover)
        if mover is None:
            raise UsageError(f"no module in cell {cell_key(args.mover)} of {args.config}")
        return config.world, mover, args.goal or config.goal_cells
    if args.mover is not None:
        raise UsageError("--mover goes with --config; a scenario names its own mover")
    scenario = get_scenario(args.scenario or "paper-3mm")
    return scenario.world(), scenario.mover, args.goal or list(scenario.goals)


def run(args: argparse.Namespace) -> int:
    world, mover, goals = _setting(args)
    if not goals:
        raise UsageError("no goal: give --goal x,y,z")
    for goal in goals:
        if not world.grid.contains(goal):
            raise UsageError("goal {} is outside the grid {}x{}x{}".format(cell_key(goal), *world.grid.size))
    results = []
    for goal in goals:
        found = plan(world, mover, goal, args.rule)
        results.append({"goal": list(goal), "length": found.length, "path": [list(c) for c in found.path or []]})
    lengths = [r["length"] for r in results if r["length"] is not None]
    report = {
        "start": list(world.cell_of(mover)),
        "goals": results,
        "mean_length": sum(lengths) / len(lengths) if lengths else None,
    }
    if args.json:
        print_json(report, schema=schema_id("astar"))
        return 0
    rows = [(cell_key(r["goal"]), r["length"], " > ".join(cell_key(c) for c in r["path"]) or "unreachable") for r in results]
    stdout.print(table(f"A* from {cell_key(report['start'])} (rule {args.rule})", ["goal", "motions", "path"], rows))
    mean = report["mean_length"]
    stdout.print(f"mean length over {len(lengths)} reachable goals: {'-' if mean is None else f'{mean:.3f}'}")
    return 0
