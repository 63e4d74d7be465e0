"""Paper mode on the paper's tasks 1-5: the forced skeleton against the full model, beside Table III.

    python benchmarks/paper_mode.py [--runs 3] [--limit 300] [--tasks 1,2,3,4,5] [--baseline-runs 1]

Paper mode is the authors' setting: boxes fetched in the order b1, b2, ...,
box i onto slot i of the letter (``order="fixed"``, ``fixed_slots=True``).
Its symbols force one sequence (pick b1, place b1, pick b2, ...), so the
solver builds the model of that sequence alone (``solve/model/skeleton.py``): the
fewest unit steps, then the squared-step objective at that horizon.  The
baseline is the same problem with ``skeleton=False`` (the full compressed
model, every action binary at every level), measured in the same run.

Columns: horizon, objective, status and gap; SCIP's seconds (``timing_s
["solve"]``: count and objective models) beside the paper's Table III MICP
column (Julia + Gurobi on the authors' machine), and the whole solve's
seconds; the cvxpy cross-check's relative difference on the same sequence
(negative: cvxpy found the sequence cheaper than SCIP's optimum); then the
full model's status, objective and seconds, and the time ratio.  Times are
medians of ``--runs`` (``--baseline-runs`` for the full model); the other
columns are the first run's.
"""

from __future__ import annotations

import argparse
import gc
import logging
import statistics
import sys
import time

from bench_common import LETTERS, PAPER_MICP_S

from gtpmip.cli.args import choices_of, count, seconds
from gtpmip.examples.warehouse.tasks import PAPER_TASKS, paper_task
from gtpmip.solve import solve


def timed(k: int, limit: float, skeleton: bool):
    gc.collect()  # the last solve's cycles, not this one's time (benchmarks/scaling.py)
    t0 = time.perf_counter()
    plan = solve(paper_task(k, fixed_slots=True), order="fixed", time_limit=limit, skeleton=skeleton)
    return plan, time.perf_counter() - t0


def _f(v, fmt=".5g") -> str:
    return "-" if v is None else format(v, fmt)


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=count, default=3)
    parser.add_argument("--baseline-runs", type=count, default=1)
    parser.add_argument("--limit", type=seconds, default=300.0, help="seconds per solve")
    parser.add_argument("--tasks", type=choices_of(sorted(PAPER_TASKS)), default="1,2,3,4,5")
    args = parser.parse_args()
    logging.getLogger("jax").setLevel(logging.WARNING)
    logging.getLogger("gtpmip").setLevel(logging.ERROR)
    print(f"time limit {args.limit:g} s per solve; medians of {args.runs} (full model: {args.baseline_runs})\n")
    print("| task | boxes | horizon | objective | status | gap | SCIP s (paper's MICP s) | total s | cvxpy diff "
          "| full model: status | objective | total s | total s / full |")
    print("|---|---:|---:|---:|---|---:|---:|---:|---:|---|---:|---:|---:|")
    for k in args.tasks:
        runs = [timed(k, args.limit, True) for _ in range(args.runs)]
        full = [timed(k, args.limit, False) for _ in range(args.baseline_runs)]
        plan, ref = runs[0][0], full[0][0] if full else None
        scip_s = statistics.median(p.timing_s.get("solve", 0.0) for p, _ in runs)
        total_s = statistics.median(s for _, s in runs)
        cells = [f"{k} ({LETTERS[k]})", str(PAPER_TASKS[k][2]), str(plan.horizon), _f(plan.objective), plan.status,
                 _f(plan.gap, ".2g"), f"{scip_s:.2f} ({PAPER_MICP_S[k]})", f"{total_s:.1f}",
                 _f(plan.checks.get("polish_relative_difference"), ".2g")]
        if ref is not None:
            full_s = statistics.median(s for _, s in full)
            cells += [f"{ref.status} (horizon {ref.horizon})", _f(ref.objective), f"{full_s:.1f}",
                      f"{total_s / full_s:.3f}" + ("" if ref.status == "optimal" else " (full at its limit)")]
        else:
            cells += ["-"] * 4
        print("| " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
