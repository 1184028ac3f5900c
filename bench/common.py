"""Shared helpers of the benchmarks: timing, a result table on stdout, JSON under bench/results/."""

from __future__ import annotations

import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from catomnav.sim.output_files import write_csv, write_json

RESULTS = Path(__file__).resolve().parent / "results"


def best_rate(fn: Callable[[], int], repeats: int = 5) -> dict[str, float]:
    """Run ``fn`` (which returns how many operations it did) several times; report ops/s."""
    rates = []
    for _ in range(repeats):
        t = time.perf_counter()
        n = fn()
        rates.append(n / (time.perf_counter() - t))
    return {"best_per_s": max(rates), "median_per_s": statistics.median(rates)}


def best_time(fn: Callable[[], Any], repeats: int = 5) -> dict[str, float]:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return {"best_s": min(times), "median_s": statistics.median(times)}


def machine() -> dict[str, Any]:
    return {"python": sys.version.split()[0], "platform": platform.platform(), "cpus": os.cpu_count()}


def report(name: str, rows: list[tuple[str, str, str]], data: dict[str, Any]) -> Path:
    """Print ``rows`` (metric, value, goal) as a table; write ``data`` to bench/results/NAME.json, the rows to NAME.csv."""
    width = max(len(r[0]) for r in rows)
    print(f"\n{name}")
    print(f"{'metric':<{width}}  {'measured':>14}  goal")
    for metric, value, goal in rows:
        print(f"{metric:<{width}}  {value:>14}  {goal}")
    RESULTS.mkdir(exist_ok=True)
    out = RESULTS / f"{name}.json"
    write_json(out, {"schema": "catomnav.bench/1", "benchmark": name, "machine": machine(), **data})
    write_csv(out.with_suffix(".csv"), [{"metric": m, "measured": v, "goal": g} for m, v, g in rows])
    print(f"-> {out.relative_to(Path.cwd()) if out.is_relative_to(Path.cwd()) else out}")
    return out
