"""Switched disc guards: the exact disc against inscribed polygons (``disc_sides``), at fixed horizons.

    python benchmarks/polygons.py [--runs 1] [--limit 60] [--sides 8,16,32] [--boxes 2,3,4]

For two_boxes and the first n boxes of task 2 (free order), the exact
problem's smallest horizon H is found first; then the exact model and each
polygon are solved at H + extra (default 3 for two_boxes, 2 for the letter
tasks: at H itself polygons are often infeasible, since they cut off the
tangent points the shortest plans use).  The table gives each status, the
objective after the exact re-optimisation of the polygon plan's sequence,
SCIP's own polygon objective, and median seconds, with the ratio to the
exact model's time measured in the same run.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

from gtpmip.cli.args import choices_of, count, seconds
from gtpmip.examples.warehouse.tasks import paper_task, two_boxes
from gtpmip.solve import solve


def _timed(build, limit: float, runs: int, **options):
    times, plan = [], None
    for _ in range(runs):
        t0 = time.perf_counter()
        plan = solve(build(), time_limit=limit, **options)
        times.append(time.perf_counter() - t0)
    return plan, statistics.median(times)


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=count, default=1)
    parser.add_argument("--limit", type=seconds, default=60.0)
    parser.add_argument("--sides", type=choices_of(range(3, 1000)), default="8,16,32")
    parser.add_argument("--boxes", type=choices_of(range(1, 31)), default="2,3,4")
    args = parser.parse_args()
    cases = [("two_boxes", two_boxes, 3)] + [
        (f"first {n} boxes of task 2", lambda n=n: paper_task(2, boxes=n), 2) for n in args.boxes]
    print(f"time limit {args.limit:g} s per solve, median of {args.runs} runs, wall clock")
    print()
    print("| problem | horizon | guards | status | objective | SCIP's polygon objective | s | s / exact s |")
    print("|---|---:|---|---|---:|---:|---:|---:|")
    for name, build, extra in cases:
        smallest = solve(build(), time_limit=args.limit)
        H = smallest.horizon + extra
        exact_s = None
        for sides in [None] + args.sides:
            plan, secs = _timed(build, args.limit, args.runs, horizon=H, disc_sides=sides)
            exact_s = secs if sides is None else exact_s
            inner = plan.checks.get("polygon", {}).get("objective")
            obj = f"{plan.objective:.5g}" if plan.objective is not None else "-"
            print(f"| {name} | {H} (smallest {smallest.horizon}) | {f'{sides}-gon' if sides else 'exact'} | "
                  f"{plan.status} | {obj} | {f'{inner:.5g}' if inner is not None else '-'} | {secs:.2f} | "
                  f"{secs / exact_s:.3f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
