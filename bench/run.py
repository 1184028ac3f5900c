"""Run the benchmarks (all, or those named): `.venv/bin/python bench/run.py [sim_core ...]`.

Each prints a table and writes bench/results/<name>.json. Numbers are single runs on a shared
machine: compare ratios measured in one run, not absolute times across runs.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

BENCHMARKS = [
    "sim_core",
    "navigation_env",
    "launch",
    "multi_agent",
    "compare",
    "reconfigure",
    "reconfigure_scenarios",
    "scale",
    "route_scale",
]


def main(names: list[str]) -> int:
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        print(f"unknown benchmark(s) {', '.join(unknown)}; known: {', '.join(BENCHMARKS)}", file=sys.stderr)
        return 2
    for name in names or BENCHMARKS:
        importlib.import_module(name).main()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
