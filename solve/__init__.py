"""Encoding a task as mixed-integer models, solving them with SCIP, and checking the plan.

Stages, each a sub-package that imports only those listed before it (``gtpmip.dsl`` and
``gtpmip.hfg`` below all of them): :mod:`.plan` (the plan record, its JSON, the validator, the
cvxpy polish), :mod:`.model` (the encoder, compressed runs, skeletons), :mod:`.backend` (one SCIP
run, the only importer of pyscipopt), :mod:`.bounds` (path and order bounds), :mod:`.strips` (the
pure STRIPS path) and :mod:`.policy` (the horizon policy and the free order's portfolio, from
:func:`solve` to the returned plan).  :mod:`.options` and :mod:`.status` are read by all of them.
"""

from __future__ import annotations

import sys
import time
import types


def solve(problem, **options):
    """Plan ``problem`` (a DSL Problem or a ProblemIR) and return a validated :class:`gtpmip.Plan`.

    Options are those of :func:`gtpmip.solve.policy.horizon.solve`.  The time limit counts from
    this call, the first call's import of the solver included."""
    started = time.perf_counter()
    from .policy.horizon import solve as _solve  # imported on use: `gtpmip check` needs no JAX or SCIP

    return _solve(problem, started=started, **options)


class _SolveModule(types.ModuleType):
    """``gtpmip.solve`` is both this package and the function: calling the package calls
    :func:`solve`, so ``gtpmip.solve(problem)`` and ``gtpmip.solve.plan`` both read naturally."""

    def __call__(self, problem, **options):
        return solve(problem, **options)


sys.modules[__name__].__class__ = _SolveModule

__all__ = ["solve"]
