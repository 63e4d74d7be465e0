"""The MICP on the paper's serve task, a two-box warehouse problem and blocks 4-0..6-2.

    python benchmarks/micp.py [--runs 3]

Per instance: the horizon the policy chose, the final model's size, graph /
encode / solve / whole-process times (median of the runs, the first run's
JAX compile excluded by a warm-up), objective, bound and gap, and for blocks
the optimal length from ../shared/benchmarks/optimal.csv beside ours.
"""

from __future__ import annotations

import argparse
import csv
import logging
import statistics
import sys

from bench_common import SHARED

import gtpmip
from gtpmip.cli.args import count
from gtpmip.examples.warehouse.tasks import two_boxes
from gtpmip.solve import solve


def cases():
    yield "serve (HPD)", lambda: gtpmip.load(str(SHARED / "hpd/paper/serve/domain.hpd"),
                                         str(SHARED / "hpd/paper/serve/problem.hpd")), None
    yield "two boxes (DSL)", lambda: two_boxes().ir, None
    with open(SHARED / "benchmarks" / "optimal.csv") as fh:
        optimal = {r["instance"]: int(r["optimal_length"]) for r in csv.DictReader(fh)}
    for n in (4, 5, 6):
        for k in (0, 1, 2):
            inst = f"blocks/probBLOCKS-{n}-{k}.pddl"
            yield (f"blocks {n}-{k}",
                   lambda inst=inst: gtpmip.load(str(SHARED / "benchmarks/pddl/blocks/domain.pddl"),
                                              str(SHARED / "benchmarks/pddl" / inst)),
                   optimal[inst])


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=count, default=3)
    args = parser.parse_args()
    logging.getLogger("jax").setLevel(logging.WARNING)
    if not SHARED.exists():
        print(f"needs the shared data folder at {SHARED}")
        return 1
    print("| instance | horizon | binaries | continuous | constraints | graph s | encode s | solve s | total s "
          "| objective | bound | gap | optimal length |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for label, make, optimal in cases():
        solve(make(), time_limit=300)  # warm-up: JAX compiles the graph kernels for these shapes
        plans = [solve(make(), time_limit=300) for _ in range(args.runs)]
        med = {k: statistics.median(p.timing_s.get(k, 0.0) for p in plans)
               for k in ("graph", "encode", "solve", "total")}
        p = plans[0]
        m = p.model
        print(f"| {label} | {p.horizon} | {m.get('binaries', '-')} | {m.get('continuous', '-')} | "
              f"{m.get('constraints', '-')} | {med['graph']:.3f} | {med['encode']:.3f} | {med['solve']:.3f} | "
              f"{med['total']:.3f} | {p.objective:.6g} | {p.bound:.6g} | {p.gap:.2g} | {optimal or '-'} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
