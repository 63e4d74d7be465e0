"""Digit's tasks (shelf stocking, table serving, six items): the fewest-actions skeleton against the full model.

    python benchmarks/digit.py [--runs 3] [--limit 300] [--tasks shelf_stocking,table_serving,shelf_stocking_6]

Per task, the default solve (the model on the skeleton of the fewest actions over the task's atoms,
:func:`gtpmip.solve.model.skeleton.fewest_actions_skeleton`) and the baseline ``skeleton=False`` (the full model
at every horizon the policy tries), each the median of the runs, alternating, in one process:
total and SCIP seconds, the objective, status and bound of the first run, and the ratio of the
totals.  The tasks need no shared data (they are the DSL examples in ``examples/digit``).
"""

from __future__ import annotations

import argparse
import logging
import statistics
import sys

from bench_common import number

from gtpmip.cli.args import count, seconds
from gtpmip.examples.digit.tasks import TASKS
from gtpmip.solve import solve

SETTINGS = {"skeleton": {}, "full model": {"skeleton": False}}


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=count, default=3)
    parser.add_argument("--limit", type=seconds, default=300.0, help="seconds per solve")
    parser.add_argument("--tasks", default=",".join(TASKS))
    args = parser.parse_args()
    unknown = [name for name in args.tasks.split(",") if name not in TASKS]
    if unknown:
        parser.error(f"--tasks: {unknown[0]!r} is not one of {', '.join(TASKS)}")
    logging.getLogger("jax").setLevel(logging.WARNING)
    print("| task | horizon | model | total s | solve s | status | objective | bound | full / skeleton total |")
    print("|---|---:|---|---:|---:|---|---:|---:|---:|")
    for name in args.tasks.split(","):
        problem = TASKS[name]().problem
        solve(problem, time_limit=args.limit)  # warm-up: JAX compiles the graph kernels for these shapes
        plans: dict[str, list] = {k: [] for k in SETTINGS}
        for _ in range(args.runs):
            for label, options in SETTINGS.items():
                plans[label].append(solve(problem, time_limit=args.limit, **options))
        total = {k: statistics.median(p.timing_s["total"] for p in ps) for k, ps in plans.items()}
        for label, ps in plans.items():
            p = ps[0]
            ratio = f"{total[label] / total['skeleton']:.2f}" if label != "skeleton" else "1"
            print(f"| {name} | {p.horizon} | {label} | {total[label]:.2f} | "
                  f"{statistics.median(q.timing_s.get('solve', 0.0) for q in ps):.2f} | {p.status} | "
                  f"{number(p.objective, '.6g')} | {number(p.bound, '.6g')} | {ratio} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
