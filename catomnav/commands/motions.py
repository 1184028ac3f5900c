"""``catomnav motions``: the one-step motions VisibleSim allows every module of a config file."""

from __future__ import annotations

import argparse

from ..console import cell_key, print_json, schema_id, stdout, table
from ..sim.config_xml import read_config
from ..sim.motion_rules import DEFAULT_RULE, RULE_NAMES, VARIANTS


def register(sub: argparse._SubParsersAction) -> None:
    rules = "\n".join(f"  {name:12s} {VARIANTS[name].summary}" for name in RULE_NAMES)
    p = sub.add_parser(
        "motions",
        help="list the one-step motion targets of every module of VisibleSim config files",
        description="For every module of every file, the sorted distinct target cells of its one-step motions"
        " (all other modules static), under the chosen motion rule.",
        epilog=f"rules:\n{rules}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("configs", nargs="+", metavar="CONFIG.xml", help="VisibleSim configuration files")
    p.add_argument("--rule", default=DEFAULT_RULE, choices=RULE_NAMES, help=f"motion rule (default: {DEFAULT_RULE})")
    p.add_argument(
        "--json",
        action="store_true",
        help='print {"schema": ..., "rule": RULE, "configs": {"<config>": {"x,y,z": ["x,y,z", ...]}}} instead of tables',
    )
    p.set_defaults(run=run)


def targets_by_module(path: str, rule: str) -> dict[str, list[str]]:
    world = read_config(path).world
    return {cell_key(world.cell_of(i)): [cell_key(t) for t in world.targets(i, rule)] for i in world.ids}


def run(args: argparse.Namespace) -> int:
    result = {path: targets_by_module(path, args.rule) for path in args.configs}
    if args.json:
        print_json({"rule": args.rule, "configs": result}, schema=schema_id("motions"))
        return 0
    for path, motions in result.items():
        rows = [(cell, len(targets), " ".join(targets) or "-") for cell, targets in motions.items()]
        stdout.print(table(f"{path} (rule {args.rule})", ["module cell", "targets", "target cells"], rows))
    return 0
