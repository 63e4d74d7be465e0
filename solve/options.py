"""The options of one solve, and what "optimal" means (:func:`solve.solver.solve`)."""

from __future__ import annotations

import dataclasses
import threading
from dataclasses import dataclass
from typing import Any


# "optimal" means proven within this relative gap (the cvxpy cross-check's tolerance too): with cone
# constraints SCIP's incumbents sit about 1e-6 above the optimum (feasibility tolerance), and closing
# the rest took 8 of 11 s on two boxes of the letter M.
OPTIMALITY_GAP = 1e-5


@dataclass
class Options:
    """The keyword options of :func:`solve.solver.solve` (documented there), read by every part of a solve."""

    horizon: int | None = None
    extra_levels: int = 0
    time_limit: float | None = None
    gap: float | None = None
    threads: int = 1
    verbose: bool = False
    max_levels: int = 500
    backend: str = "auto"
    polish: bool = True
    compress: bool = True
    extra_slots: int = 0
    order: str = "free"
    greedy_free: bool = True  # with a free order, also build the cheapest-next goal-by-goal plan
    start: Any = None  # a valid plan (Plan or its dict) of this problem: its horizon and a MIP start
    disc_sides: int | None = None  # switched disc guards as inscribed polygons (see Encoding._inner_polygon)
    skeleton: bool = True  # when the symbols force one action sequence, solve its model alone (solve.skeleton)
    # with a free order (and skeleton on), search the order of objects first (solve.order_search)
    order_search: bool = True
    # with a free order (and skeleton on), bound the lengths by orders with the objects apart (solve.order_bound)
    order_bound: bool = True
    # and restrict each skeleton's model to the orders of first times that bound leaves below the incumbent
    first_orders: bool = True
    # models solved at once (the proof by lengths' cutoff models beside the schema skeleton's); None:
    # two where the machine has two cores or more
    jobs: int | None = None
    # set when the user's Ctrl-C stops a model: the solve then starts no other and returns its best plan
    stop: threading.Event = dataclasses.field(default_factory=threading.Event, init=False, repr=False,
                                              compare=False)
