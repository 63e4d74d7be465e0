"""How a solve ended: the ``status`` of every plan and of every model run."""

from __future__ import annotations

from enum import StrEnum


class Status(StrEnum):
    """A plan's status, as the plan JSON writes it (DESIGN.md, "Plan JSON").

    A ``StrEnum``: ``Status.OPTIMAL == "optimal"``, so JSON and string comparisons read it as text.
    """

    OPTIMAL = "optimal"  # the plan meets its bound within the optimality gap
    FEASIBLE = "feasible"  # a valid plan, its gap not closed (a gap the caller accepted)
    INFEASIBLE = "infeasible"  # proven: no plan at all (or none within a horizon the caller fixed)
    UNBOUNDED = "unbounded"  # the objective has no lower bound
    TIME_LIMIT = "time_limit"  # the time limit (or a Ctrl-C) ended the solve; a plan if one was found
    ERROR = "error"  # no plan found and none proven impossible (max_levels reached, a numerical failure)


# the start of a no-plan message at the max_levels cap: not proven unsolvable, so status ERROR
AT_LIMIT = "infeasible at every horizon up to"
LARGER = " (not proven unsolvable: a larger max_levels, --max-levels, searches further)"
