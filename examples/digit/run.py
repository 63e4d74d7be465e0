"""Plan a Digit task with one MICP, check every stance and grasp with the whole-body IK, write the plan.

    python examples/digit/run.py --task shelf_stocking
    python examples/digit/run.py --task table_serving --json plan.json --html replay.html

Prints the plan, the solve timings, one IK line per pick and place (reach
error, forearm angle error, CoM margin, time) and the totals; exits 1 when
the solve finds no plan or any step fails the IK (an error, not a warning).
``--json`` writes the plan with the IK results and the scene under
``checks`` (``gtpmip view plan.json`` replays it); ``--html`` writes the
self-contained replay page.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time

from gtpmip.cli.args import output_path, seconds
from gtpmip.examples.digit.tasks import TASKS
from gtpmip.robots.digit.check import check_plan


def plan_task(name: str, time_limit: float = 120.0):
    """Solve a task and IK-check the plan; returns (plan, IK check).  The plan carries both in ``checks``."""
    task = TASKS[name]()
    plan = task.problem.solve(time_limit=time_limit, handle_sigint=True, filter_stderr=True)
    ik = check_plan(plan) if plan.steps else None
    plan.checks["scene"] = task.digit.scene.to_dict()
    if ik is not None:
        plan.checks["ik"] = ik.summary()
    return plan, ik


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="shelf_stocking", choices=sorted(TASKS))
    parser.add_argument("--time-limit", type=seconds, default=120.0)
    parser.add_argument("--json", type=output_path, default=None, help="write the plan JSON here")
    parser.add_argument("--html", type=output_path, default=None, help="write the self-contained replay page here")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    logging.getLogger("jax").setLevel(logging.WARNING)
    t0 = time.perf_counter()
    plan, ik = plan_task(args.task, args.time_limit)
    print(plan.table())
    print(f"horizon {plan.horizon}: {plan.horizon_reason}")
    print("time: " + ", ".join(f"{k} {v:.3f} s" for k, v in plan.timing_s.items()))
    print(plan.message or f"validated: {plan.valid}")
    if ik is None:
        print("no plan: nothing to check")
        return 1
    print(f"whole-body IK on {len(ik.steps)} stances and grasps:")
    for s in ik.steps:
        print("  " + s.line())
    print(f"IK: {len(ik.steps)} checks in {ik.time_s:.3f} s, {len(ik.failures)} failed; "
          f"total {time.perf_counter() - t0:.2f} s")
    if args.json:
        plan.to_json(args.json)
        print(f"plan written to {args.json}")
    if args.html:
        from gtpmip.robots.digit.replay import export_html

        print(f"replay written to {export_html(plan.to_dict(), args.html)}")
    if not ik.ok:
        print(f"error: {len(ik.failures)} of {len(ik.steps)} plan steps fail the whole-body IK (FAILED above)",
              file=sys.stderr)
        return 1
    return 0 if plan.valid else 1


if __name__ == "__main__":
    sys.exit(main())
