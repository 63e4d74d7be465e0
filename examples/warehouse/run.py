"""Build a warehouse letter task from the Python DSL and plan it.

    python examples/warehouse/run.py --task 3

Until the MICP solver lands this grounds the task and prints what it holds
(objects, atoms, grounded actions, continuous variables, constraints).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

from examples.warehouse.tasks import serve, task3  # noqa: E402
from hfg.ground import ground  # noqa: E402

TASKS = {"3": task3, "serve": serve}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="3", choices=sorted(TASKS))
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    problem = TASKS[args.task]()
    task = ground(problem.ir)
    print(task.describe())
    print(f"  time                 build and ground {time.perf_counter() - t0:.3f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
