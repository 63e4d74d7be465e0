"""The ``gtpmip`` command line.

``gtpmip check DOMAIN PROBLEM`` parses and grounds a domain/problem pair and prints what it holds.
``gtpmip solve DOMAIN PROBLEM [--json F] [--start F]`` plans it (from a plan JSON of the same
problem with ``--start``); the robots add ``--execute [--gif F] [--png F]`` (the pymunk warehouse)
and ``gtpmip view PLAN.json`` (Digit's meshcat replay) through :mod:`gtpmip.cli.plugins`.
``gtpmip validate DOMAIN PROBLEM PLAN.json`` re-executes a plan against the problem and prints
VALID or its errors (exit 0 valid, 1 invalid).  ``gtpmip bench DOMAIN PROBLEM`` solves a pair
several times, each in a process of its own, and prints the medians as a markdown table.  Errors a
user can cause print as one line with the file, line and column, and exit with status 2; no
traceback.  The command line, not the library, installs the Ctrl-C handler and SoPlex's stderr
filter (``handle_sigint`` and ``filter_stderr`` of :func:`gtpmip.solve`).
"""

from __future__ import annotations

import argparse
import json
import logging
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from gtpmip.dsl.errors import GtpmipError
from gtpmip.solve.options import ORDERS

from .args import count, output_path, seconds
from .plugins import Registry, load_plugins


def _check(args: argparse.Namespace) -> int:
    from gtpmip.dsl import load
    from gtpmip.hfg.ground import ground

    t0 = time.perf_counter()
    problem = load(args.domain, args.problem)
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
    from gtpmip.dsl import load
    from gtpmip.solve import solve

    t0 = time.perf_counter()
    problem = load(args.domain, args.problem)
    parse_s = time.perf_counter() - t0
    if not args.quiet:
        _print_notes(problem)
    plan = solve(problem, order=args.order, start=args.start, horizon=args.horizon, extra_levels=args.extra_levels,
                 time_limit=args.time_limit, gap=args.gap, threads=args.threads, verbose=args.verbose,
                 max_levels=args.max_levels, disc_sides=args.disc_sides, jobs=args.jobs,
                 order_search=not args.no_order_search, order_bound=not args.no_order_bound,
                 first_orders=not args.no_first_orders, handle_sigint=True, filter_stderr=True)
    plan.timing_s = {"parse": round(parse_s, 4), **plan.timing_s}
    plan.timing_s["total"] = round(time.perf_counter() - t0, 4)
    _report(plan)
    if args.json:
        plan.to_json(args.json)
        print(f"plan written to {args.json}")
    if plan.objective is None:
        return 1
    for hook in args.after_solve:
        status = hook(args, plan.to_dict(), problem)
        if status is not None:
            return status
    return 0


def _report(plan) -> None:
    """The plan's table, then how its horizon was chosen, its model's size, its timings, its message."""
    print(plan.table())
    if plan.horizon_reason:
        print(f"horizon {plan.horizon}: {plan.horizon_reason}")
    if plan.model:
        print("model: " + ", ".join(f"{v} {k}" for k, v in plan.model.items()))
    print("time: " + ", ".join(f"{k} {v:.3f} s" for k, v in plan.timing_s.items()))
    if plan.message:
        print(plan.message)


def _validate(args: argparse.Namespace) -> int:
    from gtpmip.dsl import load
    from gtpmip.solve.plan.plan import read_plan_file
    from gtpmip.solve.plan.validate import validate

    problem = load(args.domain, args.problem)
    result = validate(problem, read_plan_file(args.plan))
    if result.valid:
        print(f"VALID (objective {result.objective:.9g})")
        return 0
    print(f"INVALID: {len(result.errors)} error(s)")
    for line in result.errors:
        print(f"  {line}")
    return 1


def _bench(args: argparse.Namespace) -> int:
    """``gtpmip bench``: ``--runs`` solves of one pair, each a ``gtpmip solve`` process of its own (the
    import of the solver counted, as a user's run pays it), then one markdown table of medians."""
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for run in range(args.runs):
            out = str(Path(folder) / f"plan{run}.json")
            command = [sys.executable, "-m", "gtpmip", "solve", args.domain, args.problem, "--quiet", "--json", out]
            if args.time_limit:
                command += ["--time-limit", str(args.time_limit)]
            t0 = time.perf_counter()
            done = subprocess.run(command, capture_output=True, text=True)
            wall = time.perf_counter() - t0
            if not Path(out).exists():
                print(f"error: run {run + 1} wrote no plan (exit {done.returncode}): {done.stderr.strip()[-300:]}",
                      file=sys.stderr)
                return 2
            rows.append((wall, json.loads(Path(out).read_text(encoding="utf-8"))))
    plan = rows[0][1]
    solve_s = statistics.median(p["timing_s"].get("total", float("nan")) for _, p in rows)
    print("| problem | runs | status | objective | bound | horizon | process s | solve s |")
    print("|---|---:|---|---:|---:|---:|---:|---:|")
    print(f"| {plan['problem']} | {len(rows)} | {plan['status']} | {plan['objective']} | {plan['bound']} | "
          f"{plan['horizon']} | {statistics.median(w for w, _ in rows):.3f} | {solve_s:.3f} |")
    return 0


def _solve_parser(sub) -> argparse.ArgumentParser:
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
                     help="free order: skip the local search over the order of objects (solve/policy/order_search.py)")
    sol.add_argument("--no-order-bound", action="store_true",
                     help="free order: skip the bound over orders with the objects apart (solve/bounds/order_bound.py)")
    sol.add_argument("--no-first-orders", action="store_true",
                     help="free order: let each skeleton's model take every order of first times, not only "
                          "those the order bound leaves below the incumbent")
    sol.add_argument("--max-levels", type=int, default=500)
    sol.add_argument("--disc-sides", type=int, default=None,
                     help="switched disc guards as inscribed polygons with this many sides (fast, not certified)")
    sol.add_argument("--verbose", action="store_true", help="show SCIP's log")
    sol.add_argument("--quiet", action="store_true", help="no progress lines")
    sol.set_defaults(run=_solve)
    return sol


def build_parser() -> argparse.ArgumentParser:
    """The parser of every subcommand, the plugins' included (their hooks in ``after_solve``)."""
    parser = argparse.ArgumentParser(prog="gtpmip", description="Optimal constrained task planning with mixed-integer convex programs (SCIP).")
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
    bench = sub.add_parser("bench", help="solve a pair --runs times, each in its own process; print the medians")
    bench.add_argument("domain")
    bench.add_argument("problem")
    bench.add_argument("--runs", type=count, default=3)
    bench.add_argument("--time-limit", type=seconds, default=None, help="seconds for each solve")
    bench.set_defaults(run=_bench)
    registry = Registry(sub, _solve_parser(sub))
    load_plugins(registry)
    parser.set_defaults(after_solve=registry.after_solve)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one ``gtpmip`` subcommand; returns its exit status."""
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
