"""Solving: the horizon policy and the order of the models, from :func:`solve` to the returned plan.

What it calls lives beside it: the solve's context and time shares in :mod:`gtpmip.solve.policy.context`,
one model built and solved in :mod:`gtpmip.solve.policy.models` (SCIP itself in
:mod:`gtpmip.solve.backend.scip_run`), the first plans in :mod:`gtpmip.solve.policy.starts`, the
policy of compressed runs in :mod:`gtpmip.solve.policy.runs`, a free order's models before the full
one in :mod:`gtpmip.solve.policy.free_order`, the returned plan (validation, repair, cvxpy
cross-check) in :mod:`gtpmip.solve.policy.answer`, the options in :mod:`gtpmip.solve.options`.

The unit-step policy (fewest actions, then the objective) is :mod:`gtpmip.solve.policy.unit`'s.
Compressed motion has its own policy (:func:`gtpmip.solve.policy.runs.solve_runs`; when the symbols
force one action sequence, :func:`gtpmip.solve.policy.runs.solve_skeleton`), and so do pure STRIPS
tasks (:mod:`gtpmip.solve.strips.search`: ascending feasibility tests).  With a free order,
:func:`gtpmip.solve.policy.runs.optimise` first solves the shortest schema skeleton, re-optimises the
start's own sequence, and tries to prove the incumbent by lengths (one bound
per number of non-motion actions, :func:`gtpmip.solve.policy.free_order.by_lengths`; their
cutoff models run meanwhile in a second thread,
:func:`gtpmip.solve.policy.free_order.skeletons_solved`) before the full model, which is
skipped where those skeletons hold every plan and used the time limit; every
plan's bound is at least the path bound (:mod:`gtpmip.solve.bounds.path_bound`).
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from gtpmip.dsl.errors import DslError, GtpmipError
from gtpmip.dsl.ir import ProblemIR
from gtpmip.hfg.graph import build_graph
from gtpmip.hfg.ground import GroundTask, ground
from gtpmip.logs import logger
from gtpmip.solve.backend.interrupt import stop_on_ctrl_c
from gtpmip.solve.model.compress import analyse
from gtpmip.solve.model.graphs import backend_for
from gtpmip.solve.options import options_from
from gtpmip.solve.plan.plan import STOPPED, Plan, build_plan, read_plan_file
from gtpmip.solve.plan.validate import validate
from gtpmip.solve.status import Status
from gtpmip.solve.strips.search import is_strips
from gtpmip.solve.strips.search import search as strips_search

from .answer import exact_guards, no_plan, record_check
from .context import SolveContext, solve_context

log = logger(__name__)


def solve(problem, *, started: float | None = None, **options: Any) -> Plan:
    """Plan a problem (a :class:`gtpmip.dsl.model.Problem` or a :class:`gtpmip.dsl.ir.ProblemIR`) with one MICP.

    ``started``: the ``time.perf_counter()`` reading that ``time_limit`` and ``timing_s["total"]``
    count from (default: this call's); :func:`gtpmip.solve.solve` passes its own call's, so that a process's
    first solve counts the two seconds of importing this module, JAX and cvxpy as the caller does.
    Options: ``horizon``, ``extra_levels``, ``time_limit`` (s, from the call), ``gap``,
    ``threads``, ``verbose`` (SCIP's log), ``max_levels``, ``backend`` ("auto"/"jax"/"numpy"),
    ``polish`` (cvxpy cross-check of the continuous part), ``compress``, ``order`` ("free"/"fixed"),
    ``start`` (a valid plan of this problem, or its JSON file: its horizon and a MIP start; one that is not is refused),
    ``disc_sides`` (disc guards as inscribed polygons: fast, not certified),
    ``skeleton`` (solve a forced action sequence's model alone, :mod:`gtpmip.solve.model.skeleton`; default on),
    ``jobs`` (models solved at once in threads; default two on two cores or more), ``order_search``
    (with a free order, a local search over the order of objects gives the models their start:
    :mod:`gtpmip.solve.policy.order_search`; default on), ``order_bound`` (with a free order, a bound over the
    orders of the objects with their placements apart: :mod:`gtpmip.solve.bounds.order_bound`; default on).
    Each option is checked first (:class:`gtpmip.solve.options.Options`: an ``OptionError`` names one out of
    range).  Returns a validated :class:`Plan`.  A Ctrl-C ends the solve (:mod:`gtpmip.solve.backend.interrupt`): no other
    model starts, and the best plan found by then comes back with status ``time_limit`` and a message
    that says so (:attr:`Plan.stopped`); a second one outside SCIP raises ``KeyboardInterrupt``.
    """
    ir: ProblemIR = getattr(problem, "ir", problem)
    if not isinstance(ir, ProblemIR):
        raise GtpmipError(f"solve() takes a DSL Problem or a ProblemIR (gtpmip.load(domain, problem) for files), "
                          f"not {problem!r}")
    opts = options_from(options)
    if isinstance(opts.start, (str, os.PathLike)):  # read once, before anything is built
        opts.start = read_plan_file(opts.start)
    t_start = time.perf_counter() if started is None else started
    task = ground(ir)
    _check_initial_values(ir, task)
    ctx = solve_context(ir, task, opts, t_start=t_start)
    with stop_on_ctrl_c(opts.stop, opts.handle_sigint):
        plan = _solve(ctx)
    if opts.stop.is_set():  # what ended the solve (the models after the Ctrl-C were not solved)
        plan.checks["stopped"] = True
        plan.message = STOPPED + ": " + (
            "the best plan found by then" if plan.objective is not None else "no plan had been found by then")
    return exact_guards(ir, ctx.task, plan, opts.disc_sides) if opts.disc_sides and plan.steps else plan


def _check_initial_values(ir: ProblemIR, task: GroundTask) -> None:
    """Every state entry needs an initial value: refused before the graph is built, at the problem's own
    line (the encoder found it seconds into the solve, without it)."""
    missing = task.missing_initial_values()
    if missing:
        raise DslError(f"problem '{ir.name}': no initial value for {', '.join(missing)}; give each one in "
                       f"init(), e.g. init({missing[0].split('[')[0]} == ...)", ir.location)


def _solve(ctx: SolveContext) -> Plan:
    """The horizon policy from the unit graph: STRIPS by feasibility tests, compressed motion by runs
    (:func:`gtpmip.solve.policy.runs.solve_runs`), anything else one model at the fewest actions."""
    task, opts = ctx.task, ctx.opts
    ctx.timing["ground"] = task.seconds
    graph = build_graph(task, max_levels=opts.max_levels, backend=backend_for(task, opts.backend))
    ctx.timing["graph"] = graph.seconds
    log.info("graph: %d levels, first goal level %s", len(graph.levels), graph.first_goal_level)
    if opts.horizon is None and graph.first_goal_level is None:
        return no_plan(ctx, _no_plan(graph), graph.unsolvable_reason, validation={"valid": False, "errors": []})
    if is_strips(task) and opts.horizon is None and opts.extra_levels == 0:
        return _solve_strips(ctx, graph)
    ctx.objective = "count" if ctx.ir.objective.stage is None and not _has_costs(task) else "problem"
    comp, why = analyse(task) if opts.compress else (None, "compression turned off")
    if comp is not None:
        from .runs import solve_runs  # the free order's bounds (cvxpy, scipy.optimize) load only here

        ctx.comp = comp
        return solve_runs(ctx, graph)
    log.info("no compressed motion: %s", why)
    from .unit import solve_unit  # the encoder loads only here (a STRIPS task needs none of it)

    return solve_unit(ctx, graph)


def _solve_strips(ctx: SolveContext, graph) -> Plan:
    """Pure STRIPS tasks: ascending feasibility tests (:mod:`gtpmip.solve.strips.search`), the plan validated."""
    task, opts = ctx.task, ctx.opts
    found = strips_search(task, graph, ctx.deadline, opts.max_levels, opts.verbose)
    ctx.timing["greedy"] = round(found.greedy_seconds, 4)
    ctx.timing["encode"] = sum(t.encode_seconds for t in found.tests)
    ctx.timing["solve"] = sum(t.solve_seconds for t in found.tests)
    size = found.tests[-1].size if found.tests else None
    log.info("strips: %d feasibility tests, %s", len(found.tests), found.reason)
    if found.actions is None:
        return no_plan(ctx, found.status, found.reason, found.lower, model=size, horizon_reason=found.reason,
                       bound=None if found.status == Status.INFEASIBLE else float(found.lower))
    T = len(found.actions)
    states = np.zeros((T + 1, 0))
    steps = [(t, a, np.zeros(0)) for t, a in enumerate(found.actions)]
    plan = build_plan(task, states, steps, status=found.status, objective=float(T), bound=float(found.lower),
                      horizon=T, model=size, horizon_reason=found.reason)
    plan.checks["feasibility_tests"] = [[t.T, t.status] for t in found.tests]
    record_check(plan, validate(ctx.ir, plan))
    plan.timing_s = ctx.timing_s()
    return plan


def _no_plan(graph) -> str:
    """A graph without a goal level proves the problem unsolvable, unless it stopped at max_levels."""
    return "error" if graph.at_level_limit else "infeasible"


def _has_costs(task: GroundTask) -> bool:
    return any(a.cost is not None for a in task.actions)
