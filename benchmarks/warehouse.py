"""The paper's warehouse experiments (its Tables II and III): tasks 1-5, free order against paper mode.

    python benchmarks/warehouse.py [--runs 3] [--limit 300] [--tasks 1,2,3,4,5] [--out DIR]

Per task (letters U, M, I, C, H with 19, 30, 9, 19, 19 boxes):

- *paper mode* (DSL): boxes in the order b1, b2, ..., box i on slot i of the
  letter (the authors' setting), ``order="fixed"``; its horizon is the
  fewest unit steps found under that order;
- *free* (DSL): the MICP chooses order and placements, at paper mode's
  horizon, started from its plan (never worse);
- *HPD*: the authors' own files read by ``gtpmip.dsl.hpd``, solved free with the
  default policy (its own horizon: the goal-by-goal plan's, improved).

Every plan is validated by the solver; the free DSL plan is also executed in
the pymunk simulator (``gtpmip.robots.warehouse``), and with ``--out`` its GIF and
PNG are written there.  Times are medians of ``--runs``; objectives, bounds
and model sizes are the first run's.  The paper's Table III times (Julia +
Gurobi on the authors' machine) are printed beside ours.
"""

from __future__ import annotations

import argparse
import gc
import logging
import statistics
import sys
import time
from pathlib import Path

from bench_common import LETTERS, PAPER_GRAPH_S, PAPER_MICP_S, SHARED

import gtpmip
from gtpmip.cli.args import choices_of, count, seconds
from gtpmip.examples.warehouse.tasks import PAPER_TASKS, paper_task
from gtpmip.solve import solve


def run_task(k: int, limit: float, hpd: bool) -> dict:
    gc.collect()  # the last solve's cycles, not this one's time (benchmarks/scaling.py)
    t0 = time.perf_counter()
    paper = solve(paper_task(k, fixed_slots=True), order="fixed", time_limit=limit)
    out = dict(paper=paper, paper_s=time.perf_counter() - t0)
    if paper.objective is not None:
        out["free"] = solve(paper_task(k), start=paper, time_limit=limit)
    if hpd and SHARED.exists():
        folder = SHARED / "hpd" / "paper" / f"task{k}"
        out["hpd"] = solve(gtpmip.load(str(folder / "domain.hpd"), str(folder / "problem.hpd")), time_limit=limit)
    return out


def _f(v, fmt=".5g") -> str:
    return "-" if v is None else format(v, fmt)


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=count, default=3)
    parser.add_argument("--limit", type=seconds, default=300.0, help="seconds per solve")
    parser.add_argument("--tasks", type=choices_of(sorted(PAPER_TASKS)), default="1,2,3,4,5")
    parser.add_argument("--no-hpd", action="store_true", help="skip the HPD files")
    parser.add_argument("--out", default=None, help="write each free plan's JSON, GIF and PNG here")
    args = parser.parse_args()
    logging.getLogger("jax").setLevel(logging.WARNING)
    out_dir = Path(args.out) if args.out else None
    if out_dir:
        out_dir.mkdir(parents=True, exist_ok=True)
    print(f"time limit {args.limit:g} s per solve, medians of {args.runs}\n")
    print("| task | boxes | horizon | binaries | constraints | graph s (paper's) | paper mode: objective | s | "
          "free: s | MICP s (paper's) | objective | bound | gap | free / paper | pymunk | HPD: horizon | objective | "
          "status |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|---|")
    for k in args.tasks:
        rows = [run_task(k, args.limit, not args.no_hpd) for _ in range(args.runs)]
        r = rows[0]
        paper, free, hpd = r["paper"], r.get("free"), r.get("hpd")
        graph_s = statistics.median(x["paper"].timing_s.get("graph", 0.0) for x in rows)
        paper_s = statistics.median(x["paper_s"] for x in rows)
        cells = [f"{k} ({LETTERS[k]})", str(PAPER_TASKS[k][2])]
        if free is None:
            cells += ["-", "-", "-", f"{graph_s:.3f} ({PAPER_GRAPH_S[k]})", f"{paper.status}", f"{paper_s:.1f}"]
            cells += ["-"] * 7  # free s ... pymunk
        else:
            free_s = statistics.median(x["free"].timing_s["total"] for x in rows)  # against the limit
            micp_s = statistics.median(x["free"].timing_s.get("solve", 0.0) for x in rows)
            sim = _execute(free, k, out_dir)
            cells += [str(free.horizon), str(free.model.get("binaries", "-")), str(free.model.get("constraints", "-")),
                      f"{graph_s:.3f} ({PAPER_GRAPH_S[k]})", f"{paper.objective:.5g} ({paper.status})",
                      f"{paper_s:.1f}", f"{free_s:.1f}", f"{micp_s:.1f} ({PAPER_MICP_S[k]})",
                      f"{free.objective:.5g} ({free.status})",
                      _f(free.bound), _f(free.gap, ".3g"), f"{free.objective / paper.objective:.4f}", sim]
        if hpd is not None:
            cells += [str(hpd.horizon), _f(hpd.objective), hpd.status]
        else:
            cells += ["-", "-", "-"]
        print("| " + " | ".join(cells) + " |", flush=True)
    return 0


def _execute(plan, k: int, out_dir: Path | None) -> str:
    """Run the plan in pymunk; write its JSON, GIF and PNG when asked."""
    from gtpmip.robots.warehouse import execute
    from gtpmip.robots.warehouse.render import render_gif, render_png

    report = execute(plan.to_dict())
    if out_dir is not None:
        name = f"task{k}_{LETTERS[k]}"
        plan.to_json(str(out_dir / f"{name}.json"))
        render_gif(report, out_dir / f"{name}.gif", letter=PAPER_TASKS[k][1])
        render_png(report, out_dir / f"{name}.png", letter=PAPER_TASKS[k][1])
    worst = max((b.error for b in report.boxes), default=0.0)
    return f"{'ok' if report.ok else 'FAILED'} ({worst:.1e} m)"


if __name__ == "__main__":
    sys.exit(main())
