"""What the benchmark scripts share: where the project's shared data folder is, the paper's Table III
figures, and how a table prints a missing number.  Imported by the scripts beside it (run as
``python benchmarks/NAME.py``, the script's folder is on the path)."""

from __future__ import annotations

import os
from pathlib import Path

# ../shared beside the checkout (GTPMIP_SHARED elsewhere): the paper's HPD files, the IPC instances
SHARED = Path(os.environ.get("GTPMIP_SHARED", Path(__file__).resolve().parent.parent.parent / "shared"))
# The paper's Table III: graph and MICP seconds per task (Julia + Gurobi on the authors' machine).
PAPER_GRAPH_S = {1: 21.12, 2: 87.41, 3: 5.20, 4: 29.92, 5: 32.06}
PAPER_MICP_S = {1: 0.26, 2: 0.60, 3: 0.12, 4: 0.31, 5: 0.30}
LETTERS = {1: "U", 2: "M", 3: "I", 4: "C", 5: "H"}


def number(v, fmt: str = ".5g") -> str:
    """A table cell: ``v`` formatted, or "-" where there is none."""
    return "-" if v is None else format(v, fmt)
