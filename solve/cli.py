"""The ``gtpmip`` command line.

``gtpmip check DOMAIN PROBLEM`` parses and grounds a domain/problem pair and
prints what it holds.  ``gtpmip solve DOMAIN PROBLEM [--json F] [--start F]
[--execute [--gif F] [--png F]]`` plans it (from a plan JSON of the same
problem with ``--start``); ``--execute`` then runs the plan in the
pymunk warehouse (``robots.warehouse``) and draws it over the placement
regions the problem gives (the letter).  ``gtpmip validate DOMAIN PROBLEM PLAN.json``
re-executes a plan against the problem and prints VALID or its errors (exit
0 valid, 1 invalid).  Errors a user can cause print as one line with the
file, line and column, and exit with status 2; no traceback.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import sys
import time
from collections.abc import Callable, Iterable

from dsl.errors import GtpmipError

from .options import ORDERS


def output_path(path: str) -> str:
    """An argparse type for a file to write: refused at once where it cannot be, not after a solve
    of minutes (a missing folder ended ``--json`` in a traceback there)."""
    folder = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        raise argparse.ArgumentTypeError(f"{path} is a folder, not a file")
    if not os.path.isdir(folder):
        raise argparse.ArgumentTypeError(f"no folder {folder} to write {os.path.basename(path)} in")
    return path


def seconds(text: str) -> float:
    """An argparse type for a time limit: a positive, finite number of seconds."""
    return _number(text, float, "a number of seconds", lambda v: v > 0 and math.isfinite(v),
                   "a time limit is a positive number of seconds")


def count(text: str) -> int:
    """An argparse type for a number of runs or repeats: an integer of at least 1."""
    return _number(text, int, "an integer", lambda v: v >= 1, "at least 1")


def _number(text: str, kind: type, what: str, ok: Callable, why: str):
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None
    if not ok(value):
        raise argparse.ArgumentTypeError(f"{text}: {why}")
    return value


def choices_of(allowed: Iterable[int]) -> Callable[[str], list[int]]:
    """An argparse type for a comma-separated list of integers from ``allowed`` (``--tasks 1,3``,
    ``--sizes 2,4``): a bad item is named at once, not a traceback after the earlier items' runs."""
    allowed = list(allowed)

    def parse(text: str) -> list[int]:
        items = []
        for item in text.split(","):
            try:
                value = int(item)
            except ValueError:
                raise argparse.ArgumentTypeError(f"{item!r} is not an integer") from None
            if value not in allowed:
                shown = (f"{allowed[0]} to {allowed[-1]}" if allowed == list(range(allowed[0], allowed[-1] + 1))
                         else ", ".join(map(str, allowed)))
                raise argparse.ArgumentTypeError(f"{value} is not one of {shown}")
            items.append(value)
        return items
    return parse


def _check(args: argparse.Namespace) -> int:
    import dsl
    from hfg.ground import ground

    t0 = time.perf_counter()
    problem = dsl.load(args.domain, args.problem)
    t1 = time.perf_counter()
    task = ground(problem)
    t2 = time.perf_counter()
    print(task.describe())
    print(f"  time                 parse {t1 - t0:.3f} s, ground {t2 - t1:.3f} s")
    _print_notes(problem, "  ")
    return 0


def _print_notes(problem, indent: str = "") -> None:
    """The reader's notes (what a file left open, or names a typo may have left unread), after the
    first, which only says which files were read."""
    for note in problem.notes[1:]:
        print(f"{indent}note: {note}")


def _solve(args: argparse.Namespace) -> int:
    import dsl
    from solve.solver import solve

    t0 = time.perf_counter()
    problem = dsl.load(args.domain, args.problem)
    parse_s = time.perf_counter() - t0
    if not args.quiet:
        _print_notes(problem)
    plan = solve(problem, order=args.order, start=args.start, horizon=args.horizon, extra_levels=args.extra_levels,
                 time_limit=args.time_limit, gap=args.gap, threads=args.threads, verbose=args.verbose,
                 max_levels=args.max_levels, disc_sides=args.disc_sides, jobs=args.jobs,
                 order_search=not args.no_order_search,
                 order_bound=not args.no_order_bound, first_orders=not args.no_first_orders)
    plan.timing_s = {"parse": round(parse_s, 4), **plan.timing_s}
    plan.timing_s["total"] = round(time.perf_counter() - t0, 4)
    print(plan.table())
    if plan.horizon_reason:
        print(f"horizon {plan.horizon}: {plan.horizon_reason}")
    if plan.model:
        print("model: " + ", ".join(f"{v} {k}" for k, v in plan.model.items()))
    print("time: " + ", ".join(f"{k} {v:.3f} s" for k, v in plan.timing_s.items()))
    if plan.message:
        print(plan.message)
    if args.json:
        plan.to_json(args.json)
        print(f"plan written to {args.json}")
    if plan.objective is None:
        return 1
    if args.execute or args.gif or args.png:
        from hfg.ground import ground

        return execute_and_draw(plan.to_dict(), placement_regions(ground(problem)), args.gif, args.png)
    return 0


def execute_and_draw(plan: dict, letter, gif: str | None, png: str | None) -> int:
    """Run a plan in the pymunk warehouse, print the report, write the pictures; 0 when within tolerance."""
    from robots.warehouse import execute
    from robots.warehouse.render import render_gif, render_png

    report = execute(plan)
    print(report.summary())
    if gif:
        frames = render_gif(report, gif, letter=letter)
        print(f"animation written to {gif} ({frames} frames)")
    if png:
        render_png(report, png, letter=letter)
        print(f"final scene written to {png}")
    return 0 if report.ok else 1


def placement_regions(task) -> list:
    """The union of regions a two-component control of some action must lie in (a letter), as rows.

    Each region becomes a list of rows ``(lo, (ax, ay), hi)`` (see ``robots.warehouse.letter``); only
    affine constraints on the action's own two controls are drawn.
    """
    n = task.n_state
    for act in task.actions:
        if act.n_controls != 2:
            continue
        for union in act.conditioned:
            segments = []
            for region in union:
                rows = []
                for gc in region:
                    low = gc.lowered
                    if not low.is_affine or not all(c >= n for c in low.cols):
                        break
                    a = [0.0, 0.0]
                    for c, w in zip(low.cols, low.lin):
                        a[int(c) - n] += float(w)
                    lo = -low.const if gc.sense == "==" else float("-inf")
                    rows.append((lo, (a[0], a[1]), -low.const))
                else:
                    segments.append(rows)
            if segments:
                return segments
    return []


def _validate(args: argparse.Namespace) -> int:
    import dsl
    from solve.validate import read_plan_file, validate

    problem = dsl.load(args.domain, args.problem)
    result = validate(problem, read_plan_file(args.plan))
    if result.valid:
        print(f"VALID (objective {result.objective:.9g})")
        return 0
    print(f"INVALID: {len(result.errors)} error(s)")
    for line in result.errors:
        print(f"  {line}")
    return 1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gtpmip", description=__doc__.splitlines()[0])
    parser.add_argument("--log", default="WARNING", help="logging level (DEBUG, INFO, WARNING)")
    sub = parser.add_subparsers(dest="command", required=True)
    check = sub.add_parser("check", help="parse and ground a domain/problem pair and print a summary")
    check.add_argument("domain")
    check.add_argument("problem")
    check.set_defaults(run=_check)
    val = sub.add_parser("validate", help="re-execute a plan JSON against a domain/problem pair")
    val.add_argument("domain")
    val.add_argument("problem")
    val.add_argument("plan", help="the plan JSON file")
    val.set_defaults(run=_validate)
    sol = sub.add_parser("solve", help="plan a domain/problem pair with one MICP (SCIP)")
    sol.add_argument("domain")
    sol.add_argument("problem")
    sol.add_argument("--json", type=output_path, help="write the plan JSON here")
    sol.add_argument("--time-limit", type=seconds, default=None, help="seconds for the whole solve")
    sol.add_argument("--gap", type=float, default=None, help="stop at this relative gap")
    sol.add_argument("--order", default="free", choices=ORDERS,
                     help="fixed: objects handled in their declared order (the paper's setting)")
    sol.add_argument("--start", default=None, metavar="PLAN.json",
                     help="a valid plan of this problem: its horizon, and the solve starts from it")
    sol.add_argument("--horizon", type=int, default=None, help="fix the horizon instead of searching it")
    sol.add_argument("--extra-levels", type=int, default=0, help="also allow this many more steps")
    sol.add_argument("--threads", type=int, default=1)
    sol.add_argument("--jobs", type=int, default=None,
                     help="models solved at once (default: two on two or more cores)")
    sol.add_argument("--no-order-search", action="store_true",
                     help="free order: skip the local search over the order of objects (solve/order_search.py)")
    sol.add_argument("--no-order-bound", action="store_true",
                     help="free order: skip the bound over orders with the objects apart (solve/order_bound.py)")
    sol.add_argument("--no-first-orders", action="store_true",
                     help="free order: let each skeleton's model take every order of first times, not only "
                          "those the order bound leaves below the incumbent")
    sol.add_argument("--max-levels", type=int, default=500)
    sol.add_argument("--disc-sides", type=int, default=None,
                     help="switched disc guards as inscribed polygons with this many sides (fast, not certified)")
    sol.add_argument("--verbose", action="store_true", help="show SCIP's log")
    sol.add_argument("--quiet", action="store_true", help="no progress lines")
    sol.add_argument("--execute", action="store_true", help="run the plan in the pymunk warehouse simulator")
    sol.add_argument("--gif", type=output_path, help="with --execute: write an animation of the run here")
    sol.add_argument("--png", type=output_path,
                     help="with --execute: write the final scene with the robot's path here")
    sol.set_defaults(run=_solve)
    from robots.digit.view import add_subcommand as add_view  # `gtpmip view PLAN.json`: Digit replay

    add_view(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    level = args.log.upper()
    if args.command == "solve" and not args.quiet and level == "WARNING":
        level = "INFO"  # progress: graph levels, horizons, incumbents
    logging.basicConfig(level=level, format="%(message)s")
    logging.getLogger("jax").setLevel(logging.WARNING)
    try:
        return args.run(args)
    except GtpmipError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # a second Ctrl-C, or one outside a solve (the first ends it with its best plan)
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
