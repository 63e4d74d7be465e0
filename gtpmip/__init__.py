"""gtpmip: optimal constrained task planning as mixed-integer convex programs, solved by SCIP.

The public names a user needs::

    import gtpmip
    d = gtpmip.Domain("warehouse")          # a domain in Python (gtpmip.dsl)
    problem = gtpmip.load(domain, problem)  # or an HPD / STRIPS PDDL file pair
    plan = gtpmip.solve(problem, time_limit=60)
    plan.status is gtpmip.Status.OPTIMAL

The stages live in sub-packages: :mod:`gtpmip.dsl` (modelling language, readers, IR),
:mod:`gtpmip.hfg` (grounding, the Hybrid Funnel Graph), :mod:`gtpmip.solve` (models, SCIP, plans),
:mod:`gtpmip.robots` (the pymunk warehouse, Digit), :mod:`gtpmip.cli` (the command line).
Importing this package loads none of JAX, SCIP or cvxpy; a solve does.
"""

from __future__ import annotations

from . import solve  # the package, callable as the function (gtpmip.solve(problem))
from .dsl import Constraint, Domain, Expr, Problem, Vec, any_of, between, delta, load, norm, sum_squares
from .dsl.errors import GtpmipError
from .solve.plan.plan import Plan
from .solve.status import Status


def __getattr__(name: str):
    """``__version__``, read from the installed distribution when first asked for (importlib.metadata
    costs a command-line run more than the rest of this package's own modules)."""
    if name != "__version__":
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from importlib.metadata import PackageNotFoundError, version

    try:
        found = version("gtpmip")
    except PackageNotFoundError:  # run from a checkout that was never installed
        found = "0+unknown"
    globals()["__version__"] = found
    return found

__all__ = ["Constraint", "Domain", "Expr", "GtpmipError", "Plan", "Problem", "Status", "Vec", "any_of",
           "between", "delta", "load", "norm", "solve", "sum_squares", "__version__"]
