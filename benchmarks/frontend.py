"""Parse and ground times of the front end (median of 5 runs), as a markdown table.

    python benchmarks/frontend.py

Needs the project's ../shared data folder beside the checkout.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

from bench_common import SHARED

import gtpmip
from gtpmip.hfg.ground import ground

CASES = [
    ("task2 (M, 30 boxes, largest HPD)", "hpd/paper/task2/domain.hpd", "hpd/paper/task2/problem.hpd"),
    ("task3 (I, 9 boxes)", "hpd/paper/task3/domain.hpd", "hpd/paper/task3/problem.hpd"),
    ("blocks-12-0", "benchmarks/pddl/blocks/domain.pddl", "benchmarks/pddl/blocks/probBLOCKS-12-0.pddl"),
    ("depot p02", "benchmarks/pddl/depot/domain.pddl", "benchmarks/pddl/depot/p02.pddl"),
    ("logistics-6-1", "benchmarks/pddl/logistics00/domain.pddl",
     "benchmarks/pddl/logistics00/probLOGISTICS-6-1.pddl"),
]


def measure(domain: Path, problem: Path, runs: int = 5) -> tuple[float, float, dict]:
    parse, grounding = [], []
    for _ in range(runs):
        t0 = time.perf_counter()
        ir = gtpmip.load(str(domain), str(problem))
        t1 = time.perf_counter()
        task = ground(ir)
        t2 = time.perf_counter()
        parse.append(t1 - t0)
        grounding.append(t2 - t1)
    return statistics.median(parse), statistics.median(grounding), task.summary()


def main() -> int:
    if not SHARED.exists():
        print(f"needs the shared data folder at {SHARED}")
        return 1
    print("| instance | parse (ms) | ground (ms) | grounded actions | atoms | state entries |")
    print("|---|---:|---:|---:|---:|---:|")
    for label, d, p in CASES:
        tp, tg, s = measure(SHARED / d, SHARED / p)
        print(f"| {label} | {tp * 1e3:.1f} | {tg * 1e3:.1f} | {s['actions']} | {s['atoms']} | {s['state_entries']} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
