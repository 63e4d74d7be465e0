"""Encoding a task as one MICP, solving it with SCIP, and checking the plan.

``solve(problem, ...)`` is the entry point (see :func:`solve.solver.solve`);
it is also available as ``problem.solve(...)`` on DSL problems.
"""

from __future__ import annotations

from dsl.model import Problem


def solve(problem, **options):
    """Plan ``problem`` (a DSL Problem or a ProblemIR) and return a validated :class:`solve.plan.Plan`."""
    from .solver import solve as _solve  # imported on use: `gtpmip check` needs no JAX or SCIP

    return _solve(problem, **options)


Problem.solve = solve  # type: ignore[attr-defined]

__all__ = ["solve"]
