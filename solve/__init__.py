"""Encoding a task as one MICP, solving it with SCIP, and checking the plan.

``solve(problem, ...)`` is the entry point (see :func:`solve.solver.solve`);
it is also available as ``problem.solve(...)`` on DSL problems.
"""

from __future__ import annotations

import time

from dsl.model import Problem


def solve(problem, **options):
    """Plan ``problem`` (a DSL Problem or a ProblemIR) and return a validated :class:`solve.plan.Plan`.

    The time limit counts from this call, the first call's import of the solver included."""
    started = time.perf_counter()
    from .solver import solve as _solve  # imported on use: `gtpmip check` needs no JAX or SCIP

    return _solve(problem, started=started, **options)


Problem.solve = solve  # type: ignore[attr-defined]

__all__ = ["solve"]
