"""Pure symbolic planning against pyperplan and Fast Downward (A* with LM-cut), whole-process times.

    pip install -e '.[bench]'
    python benchmarks/symbolic.py [--runs 3] [--limit 120] [--only blocks/probBLOCKS-4]

For every instance of ../shared/benchmarks/pddl/ (or those whose name starts
with --only), each planner runs as its own process with the time limit;
the table gives plan lengths beside optimal.csv, median wall-clock seconds,
and our time as a ratio of each peer's, all measured in this run.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_common import SHARED

from gtpmip.cli.args import count, seconds


def _timed(cmd: list[str], limit: float, cwd: str) -> tuple[float | None, str]:
    t0 = time.perf_counter()
    try:
        out = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=limit)
    except subprocess.TimeoutExpired:
        return None, ""
    return time.perf_counter() - t0, out.stdout + out.stderr


def ours(domain: Path, problem: Path, limit: float, cwd: str) -> tuple[float | None, int | None]:
    """Seconds and plan length when the plan is proven optimal within the limit, else (None, None)."""
    plan = os.path.join(cwd, "plan.json")
    secs, _ = _timed([sys.executable, "-m", "gtpmip", "solve", str(domain), str(problem), "--quiet",
                      "--time-limit", str(limit), "--json", plan], limit + 30, cwd)
    if secs is None or not os.path.exists(plan):
        return None, None
    with open(plan) as fh:
        data = json.load(fh)
    os.remove(plan)
    return (secs, len(data["steps"])) if data["status"] == "optimal" else (None, None)


def pyperplan(domain: Path, problem: Path, limit: float, cwd: str) -> tuple[float | None, int | None]:
    secs, text = _timed(["pyperplan", "-s", "astar", "-H", "lmcut", str(domain), str(problem)], limit, cwd)
    m = re.search(r"Plan length: (\d+)", text)
    return (secs, int(m.group(1))) if secs is not None and m else (None, None)


def fast_downward(domain: Path, problem: Path, limit: float, cwd: str) -> tuple[float | None, int | None]:
    import importlib.util

    spec = importlib.util.find_spec("up_fast_downward")
    if spec is None or spec.origin is None:
        return None, None
    script = os.path.join(os.path.dirname(spec.origin), "downward", "fast-downward.py")
    secs, text = _timed([sys.executable, script, str(domain), str(problem), "--search", "astar(lmcut())"],
                        limit, cwd)
    m = re.search(r"Plan length: (\d+) step", text)
    return (secs, int(m.group(1))) if secs is not None and m else (None, None)


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=count, default=3)
    parser.add_argument("--limit", type=seconds, default=120.0)
    parser.add_argument("--only", default="", help="instance name prefixes, comma-separated, e.g. "
                        "blocks/probBLOCKS-7,gripper")
    args = parser.parse_args()
    with open(SHARED / "benchmarks" / "optimal.csv") as fh:
        optimal = {r["instance"]: int(r["optimal_length"]) for r in csv.DictReader(fh)}
    planners = {"ours": ours, "pyperplan": pyperplan, "fd": fast_downward}
    print(f"time limit {args.limit:g} s per instance and planner, median of {args.runs} runs, wall clock; "
          f"'>{args.limit:g}': not solved (ours: not proven optimal) within the limit")
    print()
    print("| instance | optimal | ours | ours s | pyperplan s | FD s | ours / pyperplan | ours / FD |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for inst in sorted(optimal, key=_natural):
        if not inst.startswith(tuple(args.only.split(","))):
            continue
        folder, name = inst.split("/")
        domain = SHARED / "benchmarks" / "pddl" / folder / "domain.pddl"
        problem = SHARED / "benchmarks" / "pddl" / folder / name
        med, length = {}, None
        with tempfile.TemporaryDirectory() as cwd:
            for key, run in planners.items():
                times = []
                for _ in range(args.runs):
                    secs, n = run(domain, problem, args.limit, cwd)
                    if secs is None:
                        break
                    times.append(secs)
                    if key == "ours":
                        length = n
                med[key] = statistics.median(times) if len(times) == args.runs else None
        print(f"| {inst} | {optimal[inst]} | {length if length is not None else '-'} | {_cell(med['ours'], args.limit)} | "
              f"{_cell(med['pyperplan'], args.limit)} | {_cell(med['fd'], args.limit)} | "
              f"{_ratio(med['ours'], med['pyperplan'], args.limit)} | {_ratio(med['ours'], med['fd'], args.limit)} |",
              flush=True)
    return 0


def _cell(v: float | None, limit: float) -> str:
    return f"{v:.2f}" if v is not None else f">{limit:g}"


def _ratio(a: float | None, b: float | None, limit: float) -> str:
    """ours / peer; a peer that timed out counts as the limit, so the ratio is an upper bound."""
    if a is None:
        return "-"
    return f"{a / b:.2f}" if b is not None else f"<{a / limit:.2f}"


def _natural(s: str):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", s)]


if __name__ == "__main__":
    sys.exit(main())
