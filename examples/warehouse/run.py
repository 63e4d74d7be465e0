"""Build a warehouse task from the Python DSL, plan it with one MICP, and write the plan.

    python examples/warehouse/run.py --task two_boxes
    python examples/warehouse/run.py --task serve --json plan.json

Task 3 (the letter I, nine boxes, free order and placement) needs the
scaling work of the next milestone; with today's encoder it stops at its
time limit without a plan.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

import solve  # noqa: E402,F401  (adds problem.solve())
from examples.warehouse.tasks import serve, task3, two_boxes  # noqa: E402

TASKS = {"two_boxes": two_boxes, "serve": serve, "3": task3}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="two_boxes", choices=sorted(TASKS))
    parser.add_argument("--time-limit", type=float, default=120.0)
    parser.add_argument("--order", default="free", choices=["free", "fixed"],
                        help="fixed: boxes laid in the order b1, b2, ... (the authors' setting)")
    parser.add_argument("--json", default=None, help="write the plan JSON here")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    logging.getLogger("jax").setLevel(logging.WARNING)
    plan = TASKS[args.task]().solve(time_limit=args.time_limit, order=args.order)
    print(plan.table())
    print(f"horizon {plan.horizon}: {plan.horizon_reason}")
    print("time: " + ", ".join(f"{k} {v:.3f} s" for k, v in plan.timing_s.items()))
    print(plan.message or f"validated: {plan.valid}")
    if args.json:
        plan.to_json(args.json)
        print(f"plan written to {args.json}")
    return 0 if plan.objective is not None else 1


if __name__ == "__main__":
    sys.exit(main())
