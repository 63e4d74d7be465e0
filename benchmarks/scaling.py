"""How the MICP scales with the number of boxes: free order against the authors' fixed order (paper mode).

    python benchmarks/scaling.py [--runs 3] [--limit 300] [--sizes 2,3,4,6,9,19,30] [--jobs N]
                                [--no-order-search] [--no-order-bound] [--no-first-orders] [--paper-only]
                                [--no-start]

Problems: the first n boxes of the paper's task 2 (initial positions of its
HPD file) onto its letter M.  Per size:

- *paper mode*: ``order="fixed"`` and box i on slot i of the letter
  (``gtpmip.examples.warehouse.tasks.slots``), the authors' setting; its horizon is
  the fewest unit steps under that order (the count model), then the
  squared-step objective is minimised;
- *free*: the MICP chooses which box next and where on the letter it goes,
  at the paper plan's horizon, started from the paper plan (so its first
  valid plan exists as soon as paper mode's does, and it is never worse).

Columns: horizon, paper mode's objective and time, the time to the first
valid plan (paper mode's first: its forced sequence's count model with the
run lengths relaxed and rounded up, ``solve/policy/rounding.py``, else that model's
own plan, ``solve/model/skeleton.py``, or else the goal-by-goal plan,
``solve/policy/greedy.py``), free's time to proven optimum (or the limit), objective, the ratio free / paper, the path bound
(``solve/bounds/path_bound.py``: valid for every plan of the horizon), the path and order bounds together
(``solve/bounds/order_bound.py``: the boxes kept apart; for each number of non-motion actions the larger of
the two, the least over them: ``PathBound.floor``) and the order bound's median seconds; past
``MAX_OBJECTS`` boxes the order bound is its legs apart alone, with no search), SCIP's root bound of the full model
("-" where the skeletons left it nothing to do) and the final bound (the largest of SCIP's, the path
and order bounds and the bound by lengths) and the gap, the bound
by lengths (:func:`gtpmip.solve.policy.free_order.by_lengths`: for each number of non-motion actions, its skeleton's model or
the path and order bounds; "over k orders": its model took only the k orders of first times the
order bound leaves below the incumbent), and the schema skeleton's result (free order: each box picked and placed
once, in any order, ``solve/skeleton.schema_skeletons``): its status, objective, bound and SCIP's root
bound, a certificate over those plans only; last, the plan the order search found before those models
ran (``solve/policy/order_search.py``) and its median seconds.  ``--no-order-search`` measures the free
solve without it, the search's baseline; ``--no-order-bound`` without the order bound, its baseline;
``--no-first-orders`` with the order bound but every model over every order, the restriction's baseline;
``--no-start`` the free solve as a user calls it, with no start: its first plan is its goal-by-goal
plan, "first plan s" its own, paper mode the baseline of its objective.
Times are medians of ``--runs``; objectives and bounds are the first run's (they differ between runs
only at the limit).
"""

from __future__ import annotations

import argparse
import gc
import importlib
import logging
import math
import statistics
import sys
import time

from bench_common import number

from gtpmip.cli.args import choices_of, count, seconds
from gtpmip.examples.warehouse.tasks import PAPER_TASKS, paper_task
from gtpmip.solve import solve

importlib.import_module("gtpmip.solve.policy.horizon")  # imported on first use otherwise: 5 s of cvxpy and JAX in the first row


def measure(n: int, limit: float, task: int = 2, jobs: int | None = None, free: bool = True,
            from_paper: bool = True, **free_options) -> dict:
    """Paper mode, then (``free``) the free solve from its plan, or with ``from_paper`` False from
    nothing, its own first plan timed (``free_options``: the solver's, e.g. ``order_bound``)."""
    # a solve leaves cycles (SCIP's and cvxpy's objects) whose collection would fall in the next one
    # timed: nine boxes' paper mode right after six boxes' free solve took 1.8 s, 0.8 s after a collection
    gc.collect()
    t0 = time.perf_counter()
    paper = solve(paper_task(task, boxes=n, fixed_slots=True), order="fixed", time_limit=limit)
    paper_s = time.perf_counter() - t0
    row = dict(n=n, paper=paper, paper_s=paper_s, first_s=paper.timing_s.get("first_plan", paper_s))
    if paper.objective is None or not free:
        return row
    gc.collect()
    t1 = time.perf_counter()
    free = solve(paper_task(task, boxes=n), start=paper if from_paper else None, time_limit=limit, jobs=jobs,
                 **free_options)
    row.update(free=free, free_s=time.perf_counter() - t1)
    # where each run's time went, on stderr beside the table: a run past its limit shows what overran
    print(f"{n} boxes, free solve: {row['free_s']:.1f} s, {free.status} {number(free.objective)}, timing_s "
          f"{ {k: round(v, 1) for k, v in free.timing_s.items()} }", file=sys.stderr, flush=True)
    if not from_paper:
        row["first_s"] = free.timing_s.get("first_plan", math.nan)
    return row



def _lengths(proof: dict | None) -> str:
    """``bound (L: how, ...)``, e.g. ``81.04 (8: optimal over 4 orders, 10: infeasible over 2 orders, 12: path
    and order bounds)``."""
    if not proof:
        return "-"
    orders = dict(proof.get("first_orders", []))
    return f"{proof['bound']:.5g} (" + ", ".join(
        f"{L}: {how}" + (f" over {orders[L]} order{'s' * (orders[L] != 1)}" if L in orders else "")
        for L, how, _ in proof["lengths"]) + ")"


def _ordered(rows: list[dict]) -> str:
    """The path and order bounds' floor and the order bound's median seconds: ``105.65 (4.7 s)``; "-"
    where the order bound was not computed (the task lacks its structure).  Not the order bound's own least over every number of
    non-motion actions: where its searches stopped at their deadline, those of many re-handled boxes
    (whose terms the path bound covers) are far below it (nine boxes: 42.6 against 105.86 in one run)."""
    found = [r["free"].checks.get("path_bound") or {} for r in rows if r.get("free") is not None]
    if not found or found[0].get("orders") is None:
        return "-"
    return f"{found[0]['floor']:.5g} ({statistics.median(f['orders']['seconds'] for f in found):.1f} s)"


def _searched(rows: list[dict]) -> str:
    """The order search's plan and its median seconds, those from every start it searched from
    (:func:`gtpmip.solve.policy.order_search.search_from_each`): ``111.66 (45 s)``; "-" where it did not run."""
    found = [r["free"].checks.get("order_search") for r in rows if r.get("free") is not None]
    if not found or found[0] is None:
        return "-"
    seconds = statistics.median(f["seconds"] + sum(o["seconds"] for o in f["others"]) for f in found)
    return f"{found[0]['cost']:.5g} ({seconds:.1f} s)"


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=count, default=3)
    parser.add_argument("--limit", type=seconds, default=300.0, help="seconds per solve")
    parser.add_argument("--sizes", type=choices_of(range(1, 1000)), default="2,3,4,6,9,19,30")
    parser.add_argument("--task", type=int, default=2, choices=sorted(PAPER_TASKS),
                        help="the paper task whose boxes and letter are used")
    parser.add_argument("--jobs", type=int, default=None,
                        help="models solved at once by the free solve (default: the solver's, two on two cores)")
    parser.add_argument("--no-order-search", action="store_true",
                        help="the free solve without its search over orders (the baseline of solve/policy/order_search.py)")
    parser.add_argument("--no-order-bound", action="store_true",
                        help="the free solve without the bound over orders (the baseline of solve/bounds/order_bound.py)")
    parser.add_argument("--paper-only", action="store_true",
                        help="paper mode alone: its objective, times and the time to the first plan")
    parser.add_argument("--no-start", action="store_true",
                        help="the free solve from no start (its goal-by-goal plan first): 'first plan s' is then "
                        "its own, and its horizon the one it chooses")
    parser.add_argument("--no-first-orders", action="store_true",
                        help="the free solve's models over every order of first times (the restriction's baseline)")
    args = parser.parse_args()
    for n in args.sizes:  # paper mode puts box i on the letter's slot i: the letter must have room
        try:
            paper_task(args.task, boxes=n, fixed_slots=True)
        except ValueError as err:
            parser.error(f"--sizes {n}: {err}")
    logging.getLogger("jax").setLevel(logging.WARNING)
    jobs = "" if args.jobs is None else f"; free solve with jobs={args.jobs}"
    jobs += "; free solve without the order search" if args.no_order_search else ""
    jobs += "; free solve without the order bound" if args.no_order_bound else ""
    jobs += "; free solve's models over every order" if args.no_first_orders else ""
    jobs += "; paper mode only" if args.paper_only else ""
    jobs += "; free solve from no start (first plan s: its own)" if args.no_start else ""
    print(f"task {args.task}'s boxes and letter; time limit {args.limit:g} s per solve; medians of {args.runs}{jobs}\n")
    print("| boxes | horizon | paper objective | paper s | paper status | first plan s | free s | free status "
          "| free objective | free / paper | path bound | path and order bounds | root bound | final bound | gap | by lengths "
          "| schema status | schema objective | schema bound | schema root | order search |")
    print("|---:|---:|---:|---:|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|")
    for n in args.sizes:
        rows = [measure(n, args.limit, args.task, args.jobs, not args.paper_only, not args.no_start,
                        order_search=not args.no_order_search,
                        order_bound=not args.no_order_bound, first_orders=not args.no_first_orders)
                for _ in range(args.runs)]
        r = rows[0]
        paper, free = r["paper"], r.get("free")
        paper_s = statistics.median(x["paper_s"] for x in rows)
        first_s = statistics.median(x["first_s"] for x in rows)
        if paper.objective is None:
            print(f"| {n} | - | - | {paper_s:.2f} | {paper.status}: {paper.message} | - | - | - | - | - | - | - | - "
                  f"| - | - | - | - | - | - | - | - |")
            continue
        if free is None:  # --paper-only
            print(f"| {n} | {paper.horizon} | {paper.objective:.5g} | {paper_s:.2f} | {paper.status} | {first_s:.2f} "
                  f"| - | - | - | - | - | - | - | - | - | - | - | - | - | - | - |", flush=True)
            continue
        free_s = statistics.median(x["free_s"] for x in rows)
        if free.objective is None:  # --no-start: no plan by the limit
            print(f"| {n} | - | {paper.objective:.5g} | {paper_s:.2f} | {paper.status} | - | {free_s:.1f} "
                  f"| {free.status}: {free.message} | - | - | - | - | - | - | - | - | - | - | - | - | - |", flush=True)
            continue
        ratio = free.objective / paper.objective
        schema = free.checks.get("schema_skeleton") or {}
        floor = (free.checks.get("path_bound") or {}).get("path_floor")
        print(f"| {n} | {free.horizon} | {paper.objective:.5g} | {paper_s:.2f} | {paper.status} | {first_s:.2f} | "
              f"{free_s:.1f} | {free.status} | {free.objective:.5g} | {ratio:.4f} | {number(floor)} | {_ordered(rows)} | "
              f"{number(free.checks.get('root_bound'))} | {number(free.bound)} | {number(free.gap, '.3g')} | "
              f"{_lengths(free.checks.get('by_lengths'))} | "
              f"{schema.get('status', '-')} | {number(schema.get('objective'))} | {number(schema.get('bound'))} | "
              f"{number(schema.get('root_bound'))} | "
              f"{_searched(rows)} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
