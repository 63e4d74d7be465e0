"""The options of one solve, and what "optimal" means (:func:`gtpmip.solve.policy.horizon.solve`)."""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
import threading
from dataclasses import dataclass
from typing import Any

from gtpmip.dsl.errors import OptionError

# "optimal" means proven within this relative gap (the cvxpy cross-check's tolerance too): with cone
# constraints SCIP's incumbents sit about 1e-6 above the optimum (feasibility tolerance), and closing
# the rest took 8 of 11 s on two boxes of the letter M.
OPTIMALITY_GAP = 1e-5
ORDERS = ("free", "fixed")  # ``order``: the MICP chooses it, or objects are handled as declared (paper mode)


@dataclass
class Options:
    """The keyword options of :func:`gtpmip.solve.policy.horizon.solve` (documented there), read by every part of a solve."""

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
    start: Any = None  # a valid plan of this problem (Plan, its dict, or its JSON file, read by solve()): its horizon and a MIP start
    disc_sides: int | None = None  # switched disc guards as inscribed polygons (see Encoding._inner_polygon)
    skeleton: bool = True  # when the symbols force one action sequence, solve its model alone (gtpmip.solve.model.skeleton)
    # with a free order (and skeleton on), search the order of objects first (gtpmip.solve.policy.order_search)
    order_search: bool = True
    # with a free order (and skeleton on), bound the lengths by orders with the objects apart (gtpmip.solve.bounds.order_bound)
    order_bound: bool = True
    # and restrict each skeleton's model to the orders of first times that bound leaves below the incumbent
    first_orders: bool = True
    # models solved at once (the proof by lengths' cutoff models beside the schema skeleton's); None:
    # two where the machine has two cores or more
    jobs: int | None = None
    # process-wide changes, made only when asked (the command line asks for both): a Ctrl-C handler that
    # ends the solve with its best plan (solve.backend.interrupt), and SoPlex's tolerance complaints
    # dropped from file descriptor 2 while SCIP solves (solve.backend.stderr_filter)
    handle_sigint: bool = False
    filter_stderr: bool = False
    # set when the user's Ctrl-C stops a model: the solve then starts no other and returns its best plan
    stop: threading.Event = dataclasses.field(default_factory=threading.Event, init=False, repr=False,
                                              compare=False)

    def __post_init__(self):
        """Refuse a value that would otherwise be read as another (``time_limit=0`` as no limit) or fail
        deep inside (``gap=-1`` in SCIP, ``horizon=-1`` as a bound on the initial state)."""
        _count("horizon", self.horizon, 0, none=True)
        _count("extra_levels", self.extra_levels, 0)
        _count("extra_slots", self.extra_slots, 0)
        _count("threads", self.threads, 1)
        _count("max_levels", self.max_levels, 1)
        _count("jobs", self.jobs, 1, none=True, why="at least one model must be solved at a time")
        _count("disc_sides", self.disc_sides, 3, none=True, why="an inscribed polygon needs at least 3 sides")
        if self.time_limit is not None and not (_real(self.time_limit) and self.time_limit > 0):
            raise OptionError(f"time_limit={self.time_limit!r}: seconds, a number above 0 (None: no limit)")
        if self.gap is not None and not (_real(self.gap) and self.gap >= 0):
            raise OptionError(f"gap={self.gap!r}: a relative gap, a number of at least 0 (None: SCIP's own)")
        for name, allowed in (("order", ORDERS), ("backend", ("auto", "jax", "numpy"))):
            if getattr(self, name) not in allowed:
                raise OptionError(f"{name}={getattr(self, name)!r}: one of {', '.join(map(repr, allowed))}")


def _real(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)


def _count(name: str, value, least: int, none: bool = False, why: str | None = None) -> None:
    """An integer option of at least ``least`` (or None where ``none``)."""
    if value is None and none:
        return
    if not isinstance(value, numbers.Integral) or isinstance(value, bool) or value < least:
        raise OptionError(f"{name}={value!r}: " + (why or f"an integer of at least {least}")
                         + (" (or None)" if none else ""))


def options_from(given: dict[str, Any]) -> Options:
    """:class:`Options` from a caller's keywords; a misspelt one (``time_limt=60``) is refused with the
    nearest option's name, not Python's bare ``TypeError``."""
    known = [f.name for f in dataclasses.fields(Options) if f.init]
    for name in given:
        if name not in known:
            near = difflib.get_close_matches(name, known, n=1)
            hint = f"did you mean {near[0]!r}? " if near else ""
            raise OptionError(f"solve(): no option {name!r}: {hint}the options are {', '.join(known)}")
    return Options(**given)
