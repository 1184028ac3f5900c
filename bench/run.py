"""Run the benchmarks (all, or those named): `.venv/bin/python bench/run.py [sim_core ...]`.

Each prints a table and writes bench/results/<name>.json and .csv; when stderr is not a terminal, a progress
line every 10 s tells which benchmark runs. Numbers are single runs on a shared
machine: compare ratios measured in one run, not absolute times across runs.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

BENCHMARKS = [
    "sim_core",
    "messaging",
    "navigation_env",
    "launch",
    "multi_agent",
    "compare",
    "reconfigure",
    "reconfigure_scenarios",
    "reconfigure_faults",
    "scale",
    "route_scale",
]


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="bench/run.py",
        description=__doc__.split("\n\n")[1].replace("\n", " "),
        epilog=f"benchmarks: {', '.join(BENCHMARKS)}",
    )
    parser.add_argument("names", nargs="*", metavar="NAME", help="benchmarks to run (default: all)")
    names = parser.parse_args(argv).names
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        print(f"unknown benchmark(s) {', '.join(unknown)}; known: {', '.join(BENCHMARKS)}", file=sys.stderr)
        return 2
    from rich.progress import Progress

    from catomnav.runners.progress import ProgressConfig, ProgressLines

    chosen = names or BENCHMARKS
    # On a terminal the tables show how it goes; in a log, a line every ProgressConfig.interval_s.
    lines = Progress(disable=True) if sys.stderr.isatty() else ProgressLines(interval_s=ProgressConfig().interval_s)
    with lines:
        task = lines.add_task("benchmarks", total=len(chosen))
        for k, name in enumerate(chosen):
            lines.update(task, completed=k, description=f"benchmarks (now {name})")
            importlib.import_module(name).main()
        lines.update(task, completed=len(chosen), description="benchmarks")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
