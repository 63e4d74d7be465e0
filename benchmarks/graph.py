"""Graph-building benchmark: the paper's tasks 1-5, and warehouse scaling with JAX against numpy.

Prints two markdown tables (and writes them as JSON with ``--json``):

1. For tasks 1-5 of the paper (``../shared/hpd/paper/``, read unchanged):
   levels reached (the first goal level), funnels applicable in the last
   level, and the graph-building time: the first, compile-including JAX run
   (JAX's caches are cleared before each task, so every first run compiles),
   the median of 5 warm JAX runs after one warm-up, and the same for numpy;
   with the paper's own Table III times beside.
2. The warehouse domain (the paper's letter M, boxes at seeded random
   positions) with 10, 50, 200 and 1000 boxes: JAX and numpy medians in the
   same run and their ratio, for the whole build and for the level expansion
   alone (the whole build includes packing the task into arrays, which both
   paths share), and the growth exponent of the time between sizes.

Usage: ``python benchmarks/graph.py [--repeat 5] [--sizes 10,50,200,1000] [--json out.json]``
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from bench_common import SHARED

import gtpmip
from gtpmip.cli.args import choices_of, count
from gtpmip.examples.warehouse.tasks import letter_task
from gtpmip.hfg import build_graph
from gtpmip.hfg.ground import ground

PAPER_TABLE_III = {"task1": 21.12, "task2": 87.41, "task3": 5.20, "task4": 29.92, "task5": 32.06}
LETTER_M = [  # the paper's task 2 placement segments, as rows lo <= a . g <= hi
    [(0.0, (1.0, 0.0), 0.0), (0.0, (0.0, 1.0), 5.0)],
    [(6.0, (1.0, 0.0), 6.0), (0.0, (0.0, 1.0), 5.0)],
    [(4.5, (1.6, 1.0), 5.0), (0.0, (1.0, 0.0), 3.0), (0.0, (0.0, 1.0), 4.0)],
    [(-5.0, (-1.6, 1.0), -4.5), (3.0, (1.0, 0.0), 6.0), (0.0, (0.0, 1.0), 4.0)],
]


def _clear_jax() -> None:
    import jax

    jax.clear_caches()


def timed(task, backend: str, repeat: int) -> tuple[list, list, object]:
    """``repeat`` builds after one warm-up: (total seconds, expansion seconds, last graph)."""
    build_graph(task, backend=backend)
    totals, expansions, g = [], [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        g = build_graph(task, backend=backend)
        totals.append(time.perf_counter() - t0)
        expansions.append(g.seconds - g.pack_seconds)
    return totals, expansions, g


def paper_table(repeat: int) -> list[dict]:
    rows = []
    for name in ["task1", "task2", "task3", "task4", "task5"]:
        d = SHARED / "hpd" / "paper" / name
        task = ground(gtpmip.load(str(d / "domain.hpd"), str(d / "problem.hpd")))
        _clear_jax()
        t0 = time.perf_counter()
        first = build_graph(task, backend="jax")
        first_s = time.perf_counter() - t0
        jt, _, g = timed(task, "jax", repeat)
        nt, _, gn = timed(task, "numpy", repeat)
        assert all(a.same_as(b) for a, b in zip(g.levels, gn.levels)) and len(g.levels) == len(gn.levels)
        rows.append(dict(task=name, problem=task.problem.name, objects=len(task.problem.objects),
                         funnels=len(task.actions), goal_level=first.first_goal_level,
                         last_funnels=len(g.levels[-1].actions), jax_first=first_s,
                         jax_warm=statistics.median(jt), numpy_warm=statistics.median(nt),
                         paper=PAPER_TABLE_III[name]))
    return rows


def warehouse(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    boxes = [tuple(float(v) for v in np.round(rng.uniform(-8.0, 0.0, 2), 2)) for _ in range(n)]
    return ground(letter_task(f"warehouse_{n}", boxes, LETTER_M).ir)


def scaling_table(sizes: list[int], repeat: int) -> list[dict]:
    rows = []
    for n in sizes:
        task = warehouse(n)
        t0 = time.perf_counter()
        first = build_graph(task, backend="jax")
        first_s = time.perf_counter() - t0
        reps = repeat if n < 1000 else max(3, repeat // 2)
        jt, je, g = timed(task, "jax", reps)
        nt, ne, gn = timed(task, "numpy", reps)
        assert all(a.same_as(b) for a, b in zip(g.levels, gn.levels)) and len(g.levels) == len(gn.levels)
        rows.append(dict(boxes=n, atoms=len(task.atoms), funnels=len(task.actions), state=task.n_state,
                         goal_level=first.first_goal_level, levels=len(g.levels),
                         last_funnels=len(g.levels[-1].actions), jax_first=first_s,
                         pack=g.pack_seconds, jax=statistics.median(jt), numpy=statistics.median(nt),
                         jax_expand=statistics.median(je), numpy_expand=statistics.median(ne)))
    for a, b in zip(rows, rows[1:]):
        f = math.log(b["boxes"] / a["boxes"])
        b["growth_jax"] = math.log(b["jax"] / a["jax"]) / f
        b["growth_numpy"] = math.log(b["numpy"] / a["numpy"]) / f
    return rows


def print_tables(paper: list[dict], scale: list[dict]) -> None:
    print("## Graph building: the paper's tasks (HPD files read unchanged)\n")
    print("| task | problem | boxes | funnels | levels reached (first goal level) | funnels in last level "
          "| JAX first run, compile incl. (s) | JAX warm, median of 5 (s) | numpy warm, median of 5 (s) "
          "| paper Table III (s) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in paper:
        print(f"| {r['task']} | {r['problem']} | {r['objects']} | {r['funnels']} | {r['goal_level']} | "
              f"{r['last_funnels']} | {r['jax_first']:.2f} | {r['jax_warm']:.4f} | {r['numpy_warm']:.4f} | "
              f"{r['paper']:.2f} |")
    print("\n## Warehouse scaling (letter M, seeded random boxes): JAX against numpy, same run\n")
    print("| boxes | atoms | funnels | first goal level | funnels in last level | JAX first (s) "
          "| packing (s) | JAX (s) | numpy (s) | numpy / JAX | levels only: JAX (s) | levels only: numpy (s) "
          "| numpy / JAX, levels only | growth exponent JAX / numpy |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in scale:
        growth = f"{r['growth_jax']:.2f} / {r['growth_numpy']:.2f}" if "growth_jax" in r else "-"
        print(f"| {r['boxes']} | {r['atoms']} | {r['funnels']} | {r['goal_level']} | {r['last_funnels']} | "
              f"{r['jax_first']:.2f} | {r['pack']:.3f} | {r['jax']:.3f} | {r['numpy']:.3f} | "
              f"{r['numpy'] / r['jax']:.1f}x | {r['jax_expand']:.3f} | {r['numpy_expand']:.3f} | "
              f"{r['numpy_expand'] / r['jax_expand']:.1f}x | {growth} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=count, default=5)
    ap.add_argument("--sizes", type=choices_of(range(1, 10 ** 6)), default="10,50,200,1000")
    ap.add_argument("--json", default=None, help="also write the rows to this JSON file")
    args = ap.parse_args()
    if not (SHARED / "hpd" / "paper").exists():
        sys.exit(f"needs the shared data folder {SHARED} beside the checkout")
    paper = paper_table(args.repeat)
    scale = scaling_table(args.sizes, args.repeat)
    print_tables(paper, scale)
    if args.json:
        Path(args.json).write_text(json.dumps(dict(paper=paper, scaling=scale), indent=2))


if __name__ == "__main__":
    main()
