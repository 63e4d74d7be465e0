"""Solving: the horizon policy and the order of the models, from :func:`solve` to the returned plan.

What it calls lives beside it: the solve's context and time shares in :mod:`gtpmip.solve.policy.context`,
one model built and solved in :mod:`gtpmip.solve.policy.models` (SCIP itself in
:mod:`gtpmip.solve.backend.scip_run`), the first plans in :mod:`gtpmip.solve.policy.starts`, the
policy of compressed runs in :mod:`gtpmip.solve.policy.runs`, a free order's models before the full
one in :mod:`gtpmip.solve.policy.free_order`, the returned plan (validation, repair, cvxpy
cross-check) in :mod:`gtpmip.solve.policy.answer`, the options in :mod:`gtpmip.solve.options`.

Horizon policy (default).  Every model allows idle steps, so the model at
horizon T contains every plan with at most T actions.  The graph's first goal
level T0 is a lower bound on the number of actions, so:

1. solve at T0 with the problem's objective; if it is feasible, T0 is the
   smallest feasible horizon and we are done.  Where the symbolic
   abstraction is small enough to walk (:func:`gtpmip.solve.model.skeleton.fewest_actions_skeleton`),
   T0 is first raised to the fewest actions of any path over the task's
   atoms, and that model is the skeleton of those paths: at a horizon no
   plan can leave an idle step in, each level takes one of the actions the
   paths take there (Digit's six items: 67 s to optimal with the full model,
   17 s on the skeleton, which counts each item's pick once and takes each
   level's hull; ``benchmarks/digit.py``);
2. otherwise grow T geometrically (x1.5) solving *feasibility* models whose
   objective is the number of actions, until one is feasible (or the graph's
   ``max_levels`` is passed).  Its optimum k* is the smallest feasible horizon
   (an idle step can always be dropped), found with one infeasible solve per
   growth step instead of one per horizon;
3. solve at k* with the problem's objective, starting from the plan of step 2
   (on the skeleton of k* actions when step 2 proved k* the fewest).

``extra_levels=k`` solves the last model at k* + k instead, which can only
lower a motion cost (more, shorter steps).  ``horizon=T`` skips the search.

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

import math
import os
import time
from typing import Any

import numpy as np

from gtpmip.dsl.errors import GtpmipError
from gtpmip.dsl.ir import ProblemIR
from gtpmip.hfg.graph import build_graph
from gtpmip.hfg.ground import GroundTask, ground
from gtpmip.logs import logger
from gtpmip.solve.backend.interrupt import stop_on_ctrl_c
from gtpmip.solve.model.compress import analyse
from gtpmip.solve.model.graphs import backend_for
from gtpmip.solve.model.skeleton import Skeleton, fewest_actions_skeleton
from gtpmip.solve.options import Options
from gtpmip.solve.plan.plan import STOPPED, Plan, build_plan, read_plan_file
from gtpmip.solve.plan.validate import validate
from gtpmip.solve.status import AT_LIMIT, LARGER, Status
from gtpmip.solve.strips.search import is_strips
from gtpmip.solve.strips.search import search as strips_search

from . import models  # models.run: called through its module, one name to wrap
from .answer import exact_guards, finish, record_check
from .context import SolveContext, solve_context
from .models import Guide, ModelSpec, Run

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
    opts = Options(**options)
    if isinstance(opts.start, (str, os.PathLike)):  # read once, before anything is built
        opts.start = read_plan_file(opts.start)
    t_start = time.perf_counter() if started is None else started
    ctx = solve_context(ir, ground(ir), opts, t_start=t_start)
    with stop_on_ctrl_c(opts.stop, opts.handle_sigint):
        plan = _solve(ctx)
    if opts.stop.is_set():  # what ended the solve (the models after the Ctrl-C were not solved)
        plan.checks["stopped"] = True
        plan.message = STOPPED + ": " + (
            "the best plan found by then" if plan.objective is not None else "no plan had been found by then")
    return exact_guards(ir, ctx.task, plan, opts.disc_sides) if opts.disc_sides and plan.steps else plan


def _solve(ctx: SolveContext) -> Plan:
    """The horizon policy from the unit graph: STRIPS by feasibility tests, compressed motion by runs
    (:func:`gtpmip.solve.policy.runs.solve_runs`), anything else one model at the fewest actions."""
    task, opts = ctx.task, ctx.opts
    ctx.timing["ground"] = task.seconds
    graph = build_graph(task, max_levels=opts.max_levels, backend=backend_for(task, opts.backend))
    ctx.timing["graph"] = graph.seconds
    log.info("graph: %d levels, first goal level %s", len(graph.levels), graph.first_goal_level)
    if opts.horizon is None and graph.first_goal_level is None:
        return Plan(**ctx.names, status=_no_plan(graph), objective=None, bound=None, gap=None, horizon=0,
                    timing_s=ctx.timing_s(), message=f"no plan: {graph.unsolvable_reason}",
                    validation={"valid": False, "errors": []})
    if is_strips(task) and opts.horizon is None and opts.extra_levels == 0:
        return _solve_strips(ctx, graph)
    ctx.objective = "count" if ctx.ir.objective.stage is None and not _has_costs(task) else "problem"
    comp, why = analyse(task) if opts.compress else (None, "compression turned off")
    if comp is not None:
        from .runs import solve_runs  # the free order's bounds (cvxpy, scipy.optimize) load only here

        ctx.comp = comp
        return solve_runs(ctx, graph)
    log.info("no compressed motion: %s", why)
    if opts.horizon is not None:
        run = models.run(ctx, ModelSpec(task, graph, opts.horizon, ctx.objective), ctx.deadline)
        return finish(ctx, run, f"fixed by the caller (horizon={opts.horizon})")
    return _solve_unit(ctx, graph)


def _solve_unit(ctx: SolveContext, graph) -> Plan:
    """No compressed motion and no horizon given: the fewest actions, then the objective there.

    The first model is at the graph's first goal level (or the fewest actions of any path over the
    task's atoms, where that is more); where it is infeasible, count models grow the horizon until
    one has a plan (:func:`_grow`), and the objective is minimised at its number of actions."""
    task, opts = ctx.task, ctx.opts
    T0 = graph.first_goal_level
    T = T0 + opts.extra_levels
    tried = f"the graph's first goal level {T0}"
    sk = _fewest(task, opts, T0, opts.max_levels)
    if sk is not None and len(sk.levels) > T0:
        T = len(sk.levels)
        tried = f"{T} actions (the fewest of any path over the task's atoms; the graph's first goal level is {T0})"
    reason = tried + (f" + {opts.extra_levels} extra" if opts.extra_levels else "")
    run = models.run(ctx, ModelSpec(task, graph, T, ctx.objective, skeleton=sk.levels if sk else None), ctx.deadline)
    # a skeleton's model leaves out actions, so an entry it cannot change may still be changed: not permanent
    if run.status != Status.INFEASIBLE or (run.enc.permanent and sk is None):
        return finish(ctx, run, reason)
    grown, status, why = _grow(ctx, graph, T)
    if grown is None:
        return Plan(**ctx.names, status=status, objective=None, bound=None, gap=None, horizon=T,
                    timing_s=ctx.timing_s(), message=f"no plan: the MICP was {why}", horizon_reason=reason)
    states, runs = grown.enc.read_runs()
    k = len(runs)
    proven = "the fewest" if grown.status == Status.OPTIMAL else "at most"
    reason = f"{tried} is infeasible; feasible at {grown.enc.T}, where {proven} actions is {k}"
    if ctx.objective == "count" and opts.extra_levels == 0:
        return finish(ctx, grown, reason)
    order = sorted(runs, key=lambda s: s[0])
    start = (states[[0] + [t + 1 for t, *_ in order]], [(i, a, u, 1) for i, (_, a, u, _) in enumerate(order)])
    # fewer actions than k are proven none only where the count model is optimal; where the first walk of the
    # abstraction found no skeleton (too many atom sets, or the options), a second walk finds none either
    sk = _fewest(task, opts, k, k) if grown.status == Status.OPTIMAL and sk is not None else None
    spec = ModelSpec(task, graph, k + opts.extra_levels, ctx.objective, skeleton=sk.levels if sk else None)
    return finish(ctx, models.run(ctx, spec, ctx.deadline, Guide(start=start)), reason)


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
        return Plan(**ctx.names, status=found.status, objective=None, gap=None,
                    bound=None if found.status == Status.INFEASIBLE else float(found.lower),
                    horizon=found.lower, timing_s=ctx.timing_s(), model=size,
                    message=f"no plan: {found.reason}", horizon_reason=found.reason)
    T = len(found.actions)
    states = np.zeros((T + 1, 0))
    steps = [(t, a, np.zeros(0)) for t, a in enumerate(found.actions)]
    plan = build_plan(task, states, steps, status=found.status, objective=float(T), bound=float(found.lower),
                      horizon=T, model=size, horizon_reason=found.reason)
    plan.checks["feasibility_tests"] = [[t.T, t.status] for t in found.tests]
    record_check(plan, validate(ctx.ir, plan))
    plan.timing_s = ctx.timing_s()
    return plan


def _fewest(task: GroundTask, opts: Options, at_least: int, at_most: int) -> Skeleton | None:
    """The skeleton of a horizon that only plans of exactly its number of actions fit (the fewest any
    plan takes, :func:`gtpmip.solve.model.skeleton.fewest_actions_skeleton`), where the options allow it: none with
    extra levels (plans may then idle) or with skeletons off."""
    if not opts.skeleton or opts.extra_levels:
        return None
    return fewest_actions_skeleton(task, opts.order, at_least, at_most)


def _no_plan(graph) -> str:
    """A graph without a goal level proves the problem unsolvable, unless it stopped at max_levels."""
    return "error" if graph.at_level_limit else "infeasible"


def _grow(ctx: SolveContext, graph, T: int) -> tuple[Run | None, Status, str]:
    """Geometric growth of feasibility (fewest-actions) models until one has a plan: that run, or None
    with the status and the reason there is none (``error`` at the max_levels cap: not proven)."""
    opts = ctx.opts
    while True:
        if T >= opts.max_levels:
            return None, Status.ERROR, f"{AT_LIMIT} {opts.max_levels}{LARGER}"
        T = min(max(T + 1, math.ceil(T * 1.5)), opts.max_levels)  # the last try is max_levels itself
        run = models.run(ctx, ModelSpec(ctx.task, graph, T, "count"), ctx.deadline)
        if run.objective is not None:
            return run, Status.FEASIBLE, "feasible"
        if run.enc.permanent:
            return None, Status.INFEASIBLE, f"infeasible: {run.enc.infeasible_reason}"
        if run.status != Status.INFEASIBLE:
            return None, Status.TIME_LIMIT, f"not solved within the time limit at horizon {T}"


def _has_costs(task: GroundTask) -> bool:
    return any(a.cost is not None for a in task.actions)
