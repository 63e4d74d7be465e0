"""Build a warehouse task from the Python DSL, plan it with one MICP, run it in pymunk and draw it.

    python examples/warehouse/run.py --task 3 --time-limit 60 --gif build_i.gif --png build_i.png
    python examples/warehouse/run.py --task two_boxes --json plan.json
    python examples/warehouse/run.py --task 1 --mode paper

Tasks 1-5 are the paper's letters U, M, I, C, H (19, 30, 9, 19, 19 boxes).
For them the script first solves *paper mode* (the authors' setting: boxes
fetched in the order b1, b2, ..., box i to the i-th slot of the letter),
then the free problem, where the MICP chooses the order and the placements,
at paper mode's horizon and starting from its plan, so the free plan is
never worse.  ``--mode paper`` stops after the first, ``--mode free`` skips
it (the solver then finds its own first plan).  The time limit is for the
whole run.  ``--gif``/``--png`` (or ``--execute``) run the plan in the
pymunk simulator and draw it over the letter.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time

from gtpmip.cli.args import output_path, seconds
from gtpmip.examples.warehouse.tasks import PAPER_TASKS, paper_task, serve, two_boxes
from gtpmip.robots.warehouse.cli import execute_and_draw

OTHER_TASKS = {"two_boxes": two_boxes, "serve": serve}
# as `gtpmip solve` does: a Ctrl-C ends a solve with its best plan, SoPlex's tolerance complaints are dropped
AS_A_COMMAND = {"handle_sigint": True, "filter_stderr": True}


def _report(label: str, plan) -> None:
    print(plan.table())
    print(f"horizon {plan.horizon}: {plan.horizon_reason}")
    print("time: " + ", ".join(f"{k} {v:.3f} s" for k, v in plan.timing_s.items()))
    print(plan.message or f"{label}: validated: {plan.valid}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="3", choices=sorted(OTHER_TASKS) + [str(k) for k in PAPER_TASKS])
    parser.add_argument("--boxes", type=int, default=None, help="tasks 1-5: only the first N boxes")
    parser.add_argument("--mode", default=None, choices=["both", "paper", "free"], help="tasks 1-5 (default both)")
    parser.add_argument("--time-limit", type=seconds, default=120.0, help="seconds for the whole run")
    parser.add_argument("--json", type=output_path, default=None, help="write the plan JSON here")
    parser.add_argument("--execute", action="store_true", help="run the plan in the pymunk simulator")
    parser.add_argument("--gif", type=output_path, default=None, help="write an animation of the simulated run here")
    parser.add_argument("--png", type=output_path, default=None,
                        help="write the final scene with the robot's path here")
    args = parser.parse_args(argv)
    if args.task in OTHER_TASKS and (args.boxes is not None or args.mode is not None):
        parser.error(f"--boxes and --mode are for tasks 1-5, not {args.task} (solved with a free order)")
    if args.task not in OTHER_TASKS:
        most = PAPER_TASKS[int(args.task)][2]
        if args.boxes is not None and not 1 <= args.boxes <= most:
            parser.error(f"--boxes {args.boxes}: task {args.task} has {most} boxes; give 1 to {most}")
    mode = args.mode or "both"
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    logging.getLogger("jax").setLevel(logging.WARNING)
    t0 = time.perf_counter()
    left = lambda: max(1.0, args.time_limit - (time.perf_counter() - t0))  # noqa: E731
    letter = None
    if args.task in OTHER_TASKS:
        plan = OTHER_TASKS[args.task]().solve(time_limit=args.time_limit, **AS_A_COMMAND)
        _report(args.task, plan)
    else:
        number = int(args.task)
        letter = PAPER_TASKS[number][1]
        paper = None
        if mode in ("both", "paper"):
            paper = paper_task(number, args.boxes, fixed_slots=True).solve(order="fixed", time_limit=left(), **AS_A_COMMAND)
            _report("paper mode", paper)
        plan = paper
        if mode == "free" or (mode == "both" and paper is not None and paper.objective is not None
                                   and not paper.stopped):  # the user's Ctrl-C stops the whole run
            plan = paper_task(number, args.boxes).solve(start=paper, time_limit=left(), **AS_A_COMMAND)
            _report("free order", plan)
            if paper is not None and paper.objective is not None:
                print(f"free order {plan.objective:.6g} against paper mode {paper.objective:.6g} "
                      f"({100 * (1 - plan.objective / paper.objective):.2f}% less)")
    if args.json and plan.objective is not None:
        plan.to_json(args.json)
        print(f"plan written to {args.json}")
    if plan.objective is None:
        return 1
    if args.execute or args.gif or args.png:
        return execute_and_draw(plan.to_dict(), letter, args.gif, args.png)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:  # a second Ctrl-C (the first ends the solve with its best plan)
        sys.exit(130)
