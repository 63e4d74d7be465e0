"""Solving: the horizon policy and the order of the models, from :func:`solve` to the returned plan.

What it calls lives beside it: one SCIP solve of one model in :mod:`solve.scip_run`, the first
plans in :mod:`solve.starts`, a free order's models before the full one in
:mod:`solve.free_order`, the returned plan (validation, repair, cvxpy cross-check) in
:mod:`solve.answer`, the compressed graphs in :mod:`solve.graphs`, the options in
:mod:`solve.options`.

Horizon policy (default).  Every model allows idle steps, so the model at
horizon T contains every plan with at most T actions.  The graph's first goal
level T0 is a lower bound on the number of actions, so:

1. solve at T0 with the problem's objective; if it is feasible, T0 is the
   smallest feasible horizon and we are done.  Where the symbolic
   abstraction is small enough to walk (:func:`solve.skeleton.fewest_actions_skeleton`),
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

Compressed motion has its own policy (:func:`_solve_runs`; when the symbols
force one action sequence, :func:`_solve_skeleton`), and so do pure STRIPS
tasks (:mod:`solve.strips`: ascending feasibility tests).  With a free order,
:func:`_optimise` first solves the shortest schema skeleton, re-optimises the
start's own sequence, and tries to prove the incumbent by lengths (one bound
per number of non-motion actions, :func:`solve.free_order.by_lengths`; their
cutoff models run meanwhile in a second thread,
:func:`solve.free_order.skeletons_solved`) before the full model, which is
skipped where those skeletons hold every plan and used the time limit; every
plan's bound is at least the path bound (:mod:`solve.path_bound`).
"""

from __future__ import annotations

import logging
import math
import time
from typing import Any

import numpy as np

from dsl.errors import GtpmipError
from dsl.ir import ProblemIR
from hfg.graph import build_graph
from hfg.ground import GroundTask, ground
from hfg.landmarks import action_landmarks

from . import scip_run, starts  # scip_run.run, starts.goal_by_goal: called through their module, one name to wrap
from .answer import (add_runs, cross_check, exact_guards, finish, plan_of_runs, plan_of_start, polished,
                     record_check, rounded_answer, start_cost, timing_with_total)
from .compress import Compression, analyse, length
from .encode import Encoding
from .free_order import (ORDER_BOUND_SHARE, by_lengths, deadline_share, path_floor, skeletons_solved,
                         with_proofs)
from .graphs import backend_for, compressed_graph
from .interrupt import stop_on_ctrl_c
from .options import OPTIMALITY_GAP, Options
from .order_bound import order_bound
from .plan import STOPPED, Plan, build_plan
from .rounding import rounded_plan
from .scip_run import Run
from .skeleton import Skeleton, fewest_actions_skeleton, forced_skeleton, schema_skeletons
from .starts import better_start, feasible_first, read_start
from .strips import is_strips
from .strips import search as strips_search
from .validate import validate

log = logging.getLogger("gtpmip")


def solve(problem, *, started: float | None = None, **options: Any) -> Plan:
    """Plan a problem (a :class:`dsl.model.Problem` or a :class:`dsl.ir.ProblemIR`) with one MICP.

    ``started``: the ``time.perf_counter()`` reading that ``time_limit`` and ``timing_s["total"]``
    count from (default: this call's); :func:`solve.solve` passes its own call's, so that a process's
    first solve counts the two seconds of importing this module, JAX and cvxpy as the caller does.
    Options: ``horizon``, ``extra_levels``, ``time_limit`` (s, from the call), ``gap``,
    ``threads``, ``verbose`` (SCIP's log), ``max_levels``, ``backend`` ("auto"/"jax"/"numpy"),
    ``polish`` (cvxpy cross-check of the continuous part), ``compress``, ``order`` ("free"/"fixed"),
    ``start`` (a valid plan of this problem, or its JSON file: its horizon and a MIP start; one that is not is refused),
    ``disc_sides`` (disc guards as inscribed polygons: fast, not certified),
    ``skeleton`` (solve a forced action sequence's model alone, :mod:`solve.skeleton`; default on),
    ``jobs`` (models solved at once in threads; default two on two cores or more), ``order_search``
    (with a free order, a local search over the order of objects gives the models their start:
    :mod:`solve.order_search`; default on), ``order_bound`` (with a free order, a bound over the
    orders of the objects with their placements apart: :mod:`solve.order_bound`; default on).
    Each option is checked first (:class:`solve.options.Options`: an ``OptionError`` names one out of
    range).  Returns a validated :class:`Plan`.  A Ctrl-C ends the solve (:mod:`solve.interrupt`): no other
    model starts, and the best plan found by then comes back with status ``time_limit`` and a message
    that says so (:attr:`Plan.stopped`); a second one outside SCIP raises ``KeyboardInterrupt``.
    """
    ir: ProblemIR = getattr(problem, "ir", problem)
    if not isinstance(ir, ProblemIR):
        raise GtpmipError(f"solve() takes a DSL Problem or a ProblemIR (dsl.load(domain, problem) for files), "
                          f"not {problem!r}")
    opts = Options(**options)
    t_start = time.perf_counter() if started is None else started
    task = ground(ir)
    with stop_on_ctrl_c(opts.stop):
        plan = _solve(ir, task, opts, t_start)
    if opts.stop.is_set():  # what ended the solve (the models after the Ctrl-C were not solved)
        plan.message = STOPPED + ": " + (
            "the best plan found by then" if plan.objective is not None else "no plan had been found by then")
    return exact_guards(ir, task, plan, opts.disc_sides) if opts.disc_sides and plan.steps else plan


def _solve(ir: ProblemIR, task: GroundTask, opts: Options, t_start: float) -> Plan:
    deadline = t_start + opts.time_limit if opts.time_limit else None
    timing: dict[str, float] = {"ground": task.seconds}
    graph = build_graph(task, max_levels=opts.max_levels, backend=backend_for(task, opts.backend))
    timing["graph"] = graph.seconds
    log.info("graph: %d levels, first goal level %s", len(graph.levels), graph.first_goal_level)
    base = dict(domain=ir.domain.name, problem=ir.name)
    if opts.horizon is None and graph.first_goal_level is None:
        return Plan(**base, status=_no_plan(graph), objective=None, bound=None, gap=None, horizon=0,
                    timing_s=timing_with_total(timing, t_start), message=f"no plan: {graph.unsolvable_reason}",
                    validation={"valid": False, "errors": []})
    if is_strips(task) and opts.horizon is None and opts.extra_levels == 0:
        return _solve_strips(task, graph, opts, deadline, timing, t_start, ir)
    main_objective = "count" if ir.objective.stage is None and not _has_costs(task) else "problem"
    comp, why = analyse(task) if opts.compress else (None, "compression turned off")
    if comp is not None:
        return _solve_runs(task, graph, comp, main_objective, opts, deadline, timing, t_start, ir)
    log.info("no compressed motion: %s", why)
    if opts.horizon is not None:
        run = scip_run.run(task, graph, opts.horizon, main_objective, opts, deadline)
        return finish(task, run, f"fixed by the caller (horizon={opts.horizon})", timing, t_start, opts, ir)
    T0 = graph.first_goal_level
    T = T0 + opts.extra_levels
    tried = f"the graph's first goal level {T0}"
    sk = _fewest(task, opts, T0, opts.max_levels)
    if sk is not None and len(sk.levels) > T0:
        T = len(sk.levels)
        tried = f"{T} actions (the fewest of any path over the task's atoms; the graph's first goal level is {T0})"
    reason = tried + (f" + {opts.extra_levels} extra" if opts.extra_levels else "")
    run = scip_run.run(task, graph, T, main_objective, opts, deadline, skeleton=sk.levels if sk else None)
    # a skeleton's model leaves out actions, so an entry it cannot change may still be changed: not permanent
    if run.status != "infeasible" or (run.enc.permanent and sk is None):
        return finish(task, run, reason, timing, t_start, opts, ir)
    spent = [run]
    grown, why = _grow(task, graph, T, opts, deadline, spent)
    if grown is None:
        status = "error" if why.startswith(AT_LIMIT) else "infeasible" if why.startswith("infeasible") else \
            "time_limit"
        return Plan(**base, status=status, objective=None, bound=None, gap=None, horizon=T,
                    timing_s=timing_with_total(add_runs(timing, spent), t_start),
                    message=f"no plan: the MICP was {why}", horizon_reason=reason)
    states, runs = grown.enc.read_runs()
    k = len(runs)
    proven = "the fewest" if grown.status == "optimal" else "at most"
    reason = f"{tried} is infeasible; feasible at {grown.enc.T}, where {proven} actions is {k}"
    if main_objective == "count" and opts.extra_levels == 0:
        return finish(task, grown, reason, add_runs(timing, spent[:-1]), t_start, opts, ir)
    order = sorted(runs, key=lambda s: s[0])
    start = (states[[0] + [t + 1 for t, *_ in order]], [(i, a, u, 1) for i, (_, a, u, _) in enumerate(order)])
    # fewer actions than k are proven none only where the count model is optimal; where the first walk of the
    # abstraction found no skeleton (too many atom sets, or the options), a second walk finds none either
    sk = _fewest(task, opts, k, k) if grown.status == "optimal" and sk is not None else None
    run = scip_run.run(task, graph, k + opts.extra_levels, main_objective, opts, deadline,
                       start, skeleton=sk.levels if sk else None)
    return finish(task, run, reason, add_runs(timing, spent), t_start, opts, ir)


def _solve_strips(task, graph, opts: Options, deadline, timing, t_start, ir) -> Plan:
    """Pure STRIPS tasks: ascending feasibility tests (:mod:`solve.strips`), the plan validated."""
    found = strips_search(task, graph, deadline, opts.max_levels, opts.verbose)
    timing["greedy"] = round(found.greedy_seconds, 4)
    timing["encode"] = sum(t.encode_seconds for t in found.tests)
    timing["solve"] = sum(t.solve_seconds for t in found.tests)
    size = found.tests[-1].size if found.tests else None
    log.info("strips: %d feasibility tests, %s", len(found.tests), found.reason)
    base = dict(domain=ir.domain.name, problem=ir.name)
    if found.actions is None:
        return Plan(**base, status=found.status, objective=None, gap=None,
                    bound=None if found.status == "infeasible" else float(found.lower),
                    horizon=found.lower, timing_s=timing_with_total(timing, t_start), model=size,
                    message=f"no plan: {found.reason}", horizon_reason=found.reason)
    T = len(found.actions)
    states = np.zeros((T + 1, 0))
    steps = [(t, a, np.zeros(0)) for t, a in enumerate(found.actions)]
    plan = build_plan(task, states, steps, status=found.status, objective=float(T), bound=float(found.lower),
                      horizon=T, model=size, horizon_reason=found.reason)
    plan.checks["feasibility_tests"] = [[t.T, t.status] for t in found.tests]
    record_check(plan, validate(ir, plan))
    plan.timing_s = timing_with_total(timing, t_start)
    return plan


def _solve_runs(task, graph, comp: Compression, objective: str, opts: Options, deadline, timing, t_start, ir) -> Plan:
    """The horizon policy for compressed motion (see :mod:`solve.compress`).

    Levels are runs.  The compressed graph (runs of up to K unit steps) gives the fewest runs S0
    that can reach the goal; S starts at the larger of S0 and a run before each landmark action and
    one at the end.  A plan built goal by goal (:mod:`solve.greedy`) is the first valid plan and the
    MIP start.  A count model at S runs (grown x1.5 while infeasible) finds the fewest unit steps T*
    over plans of at most S runs (or, in its time share, the fewest it finds); the problem's
    objective is then minimised at horizon T* (plus ``extra_levels``) with S runs, starting from that
    plan, over the compressed graph rebuilt for runs of at most T* steps (tighter bounds).
    ``horizon=T`` is the same policy at that horizon: the goal-by-goal plan, where it fits T, is the
    start and is re-timed there, as a ``start`` plan is, and the order search and proof by lengths run
    as usual; where it does not fit, the plan with the goal's order fixed (:func:`feasible_first`) is the
    start, and the count model, held to T, looks for one only where that finds none.  (With a
    lone model at T, four boxes of task 2 at horizon 50 had no plan at ``time_limit=60``, where the
    policy's own horizon 46 gives the optimum in 12 s.)  ``start=plan`` uses that plan's horizon and
    starts from it.
    """
    base = dict(domain=ir.domain.name, problem=ir.name)
    spent: list = []
    K = opts.horizon or opts.max_levels
    cgraph = compressed_graph(task, comp, K, opts, timing)
    if cgraph.first_goal_level is None:
        # its levels are runs of up to K steps: where it levels off, no plan is within max_levels unit steps
        capped = opts.horizon is None and (cgraph.at_level_limit or cgraph.leveled_off_at is not None)
        return Plan(**base, status="error" if capped else "infeasible", objective=None, bound=None, gap=None,
                    horizon=0, timing_s=timing_with_total(timing, t_start),
                    message=f"no plan: {cgraph.unsolvable_reason}" + (
                        f" (the compressed graph, runs of up to {K} steps){LARGER}" if capped else ""))
    sk = forced_skeleton(task, comp, opts.order) if opts.skeleton else None
    if sk is not None:
        return _solve_skeleton(task, comp, sk, objective, opts, deadline, timing, t_start, ir)
    # a run of motion before each landmark action and one at the end, unless the graph needs more levels
    S = max(cgraph.first_goal_level, 2 * len(action_landmarks(task)) + 1) + opts.extra_slots
    if opts.start is not None:
        start, T_start = read_start(task, comp, opts.start)
        T = opts.horizon or T_start
        reason = (f"the start plan's horizon {T_start}" if opts.horizon is None else
                  f"fixed by the caller (horizon={opts.horizon})")
        return _optimise(task, comp, objective, opts, deadline, timing, t_start, ir, T,
                         max(S, len(start[1]) + opts.extra_slots), start, reason, spent)
    fixed = opts.horizon  # the caller's horizon, or None: the fewest unit steps (+ extra_levels)
    first = starts.goal_by_goal(task, comp, objective, opts, deadline, timing)
    if first is not None:
        timing["first_plan"] = time.perf_counter() - t_start  # when a valid plan was first known
    if fixed is None:  # with a fixed horizon _optimise does this, re-timing the cheapest-next plan at it
        first, _ = better_start(task, comp, objective, opts, deadline, timing, first, opts.max_levels)
    cap = opts.max_levels if fixed is None else min(fixed, opts.max_levels)
    if first is not None and length(first[1]) > (fixed or opts.max_levels):
        log.info("feasible first: the goal-by-goal plan is longer than %s", f"the horizon {fixed}" if fixed else
                 f"max_levels={opts.max_levels}")
        first = None
        timing.pop("first_plan", None)  # not a plan of this horizon
    if fixed is not None and first is not None:
        return _optimise(task, comp, objective, opts, deadline, timing, t_start, ir, fixed,
                         max(S, len(first[1]) + opts.extra_slots), first, f"fixed by the caller (horizon={fixed})",
                         spent, retime=True)
    if first is None and deadline is not None and time.perf_counter() >= deadline:
        # no model started past the limit could help: 30 boxes of task 2 with a free order at time_limit=60
        # spent 44 s more encoding two count models of 330k rows, and ended at 132 s with no plan anyway
        return Plan(**base, status="time_limit", objective=None, bound=None, gap=None, horizon=0,
                    timing_s=timing_with_total(timing, t_start),
                    message="no plan: the time limit was reached, and the goal-by-goal plans found none (a stage "
                    "had no plan, or time ran out); give a free order its first plan with start=..., e.g. the "
                    "plan of order='fixed'")
    if first is not None:
        S = max(S, len(first[1]) + opts.extra_slots)
        K = length(first[1])  # the fewest unit steps are at most the goal-by-goal plan's
        cgraph = compressed_graph(task, comp, K, opts, timing)
    count_deadline = None
    if deadline is not None:  # with a fixed horizon and no plan that fits, finding one is all that is left
        count_deadline = deadline if fixed is not None else \
            time.perf_counter() + COUNT_SHARE * (deadline - time.perf_counter())
    while True:
        start = first if first is not None else feasible_first(task, cgraph, K, opts, count_deadline, comp, S,
                                                               spent)
        if fixed is not None and start is not None and objective != "count":
            # a plan within the caller's horizon is all the count model is for: proving its steps the
            # fewest took four boxes of task 2 at horizon 46 the whole 60 s, and the answer was 100.05
            timing["first_plan"] = time.perf_counter() - t_start
            return _optimise(task, comp, objective, opts, deadline, timing, t_start, ir, fixed,
                             max(S, len(start[1]) + opts.extra_slots), start,
                             f"fixed by the caller (horizon={fixed}); the goal-by-goal plan did not fit, the plan "
                             "with the goal's order fixed does", spent, retime=True)
        run = scip_run.run(task, cgraph, K, "count", opts, count_deadline, start, comp=comp, slots=S)
        spent.append(run)
        if run.objective is not None or run.enc.permanent or run.status != "infeasible":
            break
        if S >= cap:
            break
        S = min(max(S + 1, math.ceil(S * 1.5)), cap)
    if run.objective is not None:
        states, runs = run.enc.read_runs()
        counted = ("the fewest unit steps over plans of at most {S} runs is {T}" if run.status == "optimal" else
                   "{T} unit steps, the fewest the count model found over plans of at most {S} runs before its "
                   "time share ran out, not proven the fewest")
    elif first is not None:
        (states, runs), counted = first, ("{T} unit steps, the goal-by-goal plan's (the count model found none "
                                          "with fewer among plans of at most {S} runs)")
    else:
        if run.status != "infeasible":
            status, why = "time_limit", f"not solved within the time limit at {S} runs"
        elif run.enc.permanent:  # on values no action changes: at every horizon
            status, why = "infeasible", run.enc.infeasible_reason
        elif fixed is not None and S >= fixed:  # a plan of T unit steps has at most T runs
            status, why = "infeasible", f"none within the horizon {fixed} fixed by the caller (horizon={fixed})"
        else:  # the runs grew to max_levels (a reason the encoder gives here is about this horizon)
            status, why = "error", f"{AT_LIMIT} {opts.max_levels} runs{LARGER}"
        return Plan(**base, status=status, objective=None,
                    bound=None, gap=None, horizon=0, timing_s=timing_with_total(add_runs(timing, spent), t_start),
                    message=f"no plan: {why}")
    t_star = length(runs)
    reason = (f"fixed by the caller (horizon={fixed}); the goal-by-goal plan did not fit, the count model's does"
              if fixed is not None else
              counted.format(S=S, T=t_star) + f" (the unit graph's first goal level is {graph.first_goal_level}, "
              f"the compressed graph's {cgraph.first_goal_level} runs)")
    if objective == "count" and (fixed is not None or opts.extra_levels == 0) and run.objective is not None:
        return finish(task, run, reason, add_runs(timing, spent[:-1]), t_start, opts, ir)
    T = fixed or t_star + opts.extra_levels
    start = (states, runs)
    if first is not None and first is not start and length(first[1]) <= T \
            and start_cost(task, first) < start_cost(task, start):
        start = first  # the goal-by-goal plan fits the horizon and costs less than the count model's plan
    return _optimise(task, comp, objective, opts, deadline, timing, t_start, ir, T, S, start, reason, spent,
                     retime=fixed is not None)


COUNT_SHARE = 0.3  # of the time left, for finding the fewest unit steps before optimising the objective


def _solve_skeleton(task, comp: Compression, sk: Skeleton, objective: str, opts: Options, deadline, timing, t_start,
                    ir) -> Plan:
    """A forced sequence (:mod:`solve.skeleton`): its model alone, exact for the whole problem.

    The fewest unit steps come from its count model (a few integers: the run lengths), then the
    objective is minimised at that horizon from the count model's plan.  Before SCIP branches on the
    count model, its run lengths relaxed and rounded up give the first plan (:mod:`solve.rounding`),
    the answer where the count model finds none in time.  (As a MIP start it cost more than it saved:
    in one 30-box run the solve then went to its 300 s limit, ending at 828.58, where without it the
    count model takes about 4 s and the optimum 816.57 is proven.)  Where the relaxation gives no plan
    in its few nodes (where the sequence leaves choices free, e.g. which point of the letter a box
    goes to), the goal-by-goal plan is the first plan, and the count model is built again with it as
    its start and ``COUNT_SHARE`` of the time: without it, 30 boxes of task 2 in their listed order
    and slots free had no plan at ``time_limit=60``, the relaxation and the count model both still
    branching.  ``horizon=T`` (or a ``start`` plan's horizon) skips both; the start itself is not
    needed as a MIP start.
    """
    S, why, spent = len(sk.levels), sk.describe(task), []
    log.info("forced skeleton: %s (%d levels)", why, S)
    start = None
    if opts.horizon is not None or opts.start is not None:
        T = opts.horizon or read_start(task, comp, opts.start)[1]
        reason = f"{why}; horizon {T} " + ("fixed by the caller" if opts.horizon else "of the start plan")
    else:
        K = opts.max_levels
        rounded, greedy = [], []

        def first_plan(enc: Encoding) -> bool:
            """The rounded plan, else the goal-by-goal one on the sequence's levels; True (the count model
            is not solved here) where the time limit has passed, or where the second is held."""
            t0 = time.perf_counter()
            rounded.append(rounded_plan(task, ir, enc, deadline, opts.stop))
            timing["rounded"] = time.perf_counter() - t0
            if rounded[0] is None:
                plan = starts.goal_by_goal(task, comp, objective, opts, deadline, timing)
                placed = None if plan is None else sk.place(*plan)
                if placed is not None:
                    greedy.append(placed)
            if rounded[0] is None and not greedy:
                return False
            timing["first_plan"] = time.perf_counter() - t_start  # validated: neither the shortest nor cheap
            return bool(greedy) or (deadline is not None and time.perf_counter() >= deadline)

        cgraph = compressed_graph(task, comp, K, opts, timing)
        count = scip_run.run(task, cgraph, K, "count", opts, deadline, comp=comp, slots=S, skeleton=sk.levels,
                             before=first_plan)
        reason = f"{why}; the fewest unit steps"
        if greedy:
            count = scip_run.run(task, cgraph, K, "count", opts, deadline_share(deadline, COUNT_SHARE, False),
                                 greedy[0], comp=comp, slots=S, skeleton=sk.levels)
        if count.objective is None and rounded and rounded[0] is not None:
            return rounded_answer(rounded[0][1], count, reason, timing, t_start)
        if count.objective is None and not greedy or (
                objective == "count" and opts.extra_levels == 0 and count.objective is not None):
            return _within_cap(finish(task, count, reason, timing, t_start, opts, ir), count, opts)
        spent.append(count)
        timing.setdefault("first_plan", time.perf_counter() - t_start)  # the count model's plan
        start = count.enc.read_runs() if count.objective is not None else greedy[0]
        T = length(start[1]) + opts.extra_levels
        counted = (f"the fewest unit steps is {length(start[1])}" if count.status == "optimal" else
                   f"{length(start[1])} unit steps, the fewest the count model found before its limit, not proven "
                   f"the fewest" if count.objective is not None else
                   f"{length(start[1])} unit steps, the goal-by-goal plan's (the count model found none in time)")
        reason = f"{why}; {counted}" + (
            f", + {opts.extra_levels} extra" if opts.extra_levels else "")
        if deadline is not None and deadline - time.perf_counter() < count.encode_seconds:
            # the objective's model is as large as the count model: too little time is left to even build
            # it (30 boxes at time_limit=10: it took the solve to 18.5 s and still returned this plan)
            return plan_of_start(task, ir, start, "time_limit", None, reason, timing, t_start, spent,
                                 "time limit reached before the objective could be optimised: the "
                                 f"{'count model' if count.objective is not None else 'goal-by-goal'} plan is "
                                 "returned", count.size)
    # The graph of runs of at most T steps first (its bounds are tighter; on task 1 SCIP proves the
    # optimum in 0.4 s with it and not in 120 s with the count model's); then the count model's graph:
    # with the first, SCIP declared task 5's objective model infeasible although the count model's
    # plan, validated, lies within its bounds and its actions are all allowed (a numerical failure)
    for K in dict.fromkeys((T, opts.max_levels)):
        graph = compressed_graph(task, comp, K, opts, timing)
        run = scip_run.run(task, graph, T, objective, opts, deadline, start, comp, S, sk.levels)
        spent.append(run)
        if run.objective is not None or run.status != "infeasible" or start is None:
            break
        log.warning("SCIP declared the forced sequence's model infeasible at horizon %d, where the count model "
                    "found a plan; solving it again with the looser bounds of runs up to %d steps", T, opts.max_levels)
    add_runs(timing, spent[:-1])
    return _answer(task, ir, opts, start, run, T, reason, timing, t_start)


def _optimise(task, comp, objective, opts, deadline, timing, t_start, ir, T: int, S: int, start: tuple,
              reason: str, spent: list, retime: bool = False) -> Plan:
    """The problem's objective at horizon T with at most S runs, from a start (level states, runs);
    ``retime`` where T is not the start's own (a fixed horizon): the cheapest-next plan is re-timed there."""
    runner_up = None  # the order search's second start (:func:`solve.starts.better_start`)
    if opts.start is not None or retime:
        start, runner_up = better_start(task, comp, objective, opts, deadline, timing, start, T, retime=True)
        S = max(S, len(start[1]) + opts.extra_slots)
    record, proof, searched = None, None, None
    floor = path_floor(task, comp, objective, opts, T)
    if opts.skeleton and objective != "count":
        sks = schema_skeletons(task, comp, opts.order, T)
        # before the models: the cutoff models skip what it covers; without skeletons it still lifts the bound
        if opts.order_bound and floor is not None and floor.all_still:
            floor.orders = order_bound(task, comp, deadline_share(deadline, ORDER_BOUND_SHARE, False), T,
                                       floor.floor_with)
            if floor.orders is not None:
                timing["order_bound"] = floor.orders.seconds
        start, searched, record, models = skeletons_solved(task, comp, objective, opts, deadline, timing, T, start,
                                                           spent, sks, floor, runner_up)
        S = max(S, len(start[1]))
        start, proof = by_lengths(task, comp, objective, opts, deadline, timing, T, start, sks, record, floor,
                                  spent, models)
        proven = proof is not None and proof["bound"] >= start_cost(task, start) * (1 - OPTIMALITY_GAP)
        # SCIP stops at its own clock's limit, a little before ours: less than a second left is none
        spent_all = proof is not None and proof["exhaustive"] and deadline is not None \
            and deadline - time.perf_counter() < 1
        if proven or spent_all:
            message = (f"proven by the skeletons of each number of non-motion actions and the {floor.name}" if proven
                       else "time limit reached in the skeletons of each number of non-motion actions, which hold "
                       f"every plan with the {floor.name}")
            plan = plan_of_start(task, ir, start, "optimal" if proven else "time_limit", proof["bound"], reason,
                                 timing, t_start, spent, message, spent[-1].size if spent else None)
            if proven and opts.polish:
                plan = cross_check(task, ir, plan)
            return with_proofs(plan, record, proof, floor, searched)
    S = min(S, T)
    cgraph = compressed_graph(task, comp, T, opts, timing)
    run = scip_run.run(task, cgraph, T, objective, opts, deadline, start, comp, S)
    reason = f"{reason}; at most {S} runs"
    add_runs(timing, spent)
    plan = _answer(task, ir, opts, start, run, T, reason, timing, t_start)
    return with_proofs(plan, record, proof, floor, searched)


def _answer(task, ir, opts: Options, start: tuple | None, run: Run, T: int, reason: str, timing, t_start) -> Plan:
    """The model's plan, or the start it was given where that is a plan of the horizon and SCIP has
    none or a dearer one (:func:`solve.answer.plan_of_runs`): the answer is never dearer than its start.

    Dearer by SCIP's value past its gap (its plan is then not even read back), or by the cost of its
    plan as read back, validated and repaired, at all: four boxes of task 2 in the suite returned
    81.04106 from a start of 81.04033, SCIP's value being within its 1e-5 gap of the start.
    """
    if start is None or length(start[1]) > T:
        return finish(task, run, reason, timing, t_start, opts, ir)
    cost = start_cost(task, start)
    if run.objective is None or (run.status != "optimal" and run.objective > cost * (1 + OPTIMALITY_GAP)):
        return plan_of_runs(task, ir, start, run, reason, timing, t_start)
    plan = finish(task, run, reason, dict(timing), t_start, opts, ir)  # a copy: the start's plan counts the run too
    if plan.objective > cost * (1 + START_TOL):
        return polished(task, ir, plan_of_runs(task, ir, start, run, reason, timing, t_start,
                                               read_back=plan.objective), opts)
    return plan


START_TOL = 1e-9  # relative: a plan of the model this much dearer than its start is its start's equal


def _fewest(task: GroundTask, opts: Options, at_least: int, at_most: int) -> Skeleton | None:
    """The skeleton of a horizon that only plans of exactly its number of actions fit (the fewest any
    plan takes, :func:`solve.skeleton.fewest_actions_skeleton`), where the options allow it: none with
    extra levels (plans may then idle) or with skeletons off."""
    if not opts.skeleton or opts.extra_levels:
        return None
    return fewest_actions_skeleton(task, opts.order, at_least, at_most)


AT_LIMIT = "infeasible at every horizon up to"  # ... max_levels: not proven unsolvable, so status "error"
LARGER = " (not proven unsolvable: a larger max_levels, --max-levels, searches further)"


def _within_cap(plan: Plan, run, opts: Options) -> Plan:
    """A model at the max_levels horizon that has no plan proves none within it, not none at all
    (unless its infeasibility is permanent): status "error", not "infeasible"."""
    if plan.status == "infeasible" and not run.enc.permanent and opts.horizon is None:
        plan.status = "error"
        plan.message = f"no plan: {AT_LIMIT} {opts.max_levels} unit steps{LARGER}"
    return plan


def _no_plan(graph) -> str:
    """A graph without a goal level proves the problem unsolvable, unless it stopped at max_levels."""
    return "error" if graph.at_level_limit else "infeasible"


def _grow(task, graph, T: int, opts: Options, deadline, spent: list):
    """Geometric growth of feasibility (fewest-actions) models until one has a plan."""
    while True:
        if T >= opts.max_levels:
            return None, f"{AT_LIMIT} {opts.max_levels}{LARGER}"
        T = min(max(T + 1, math.ceil(T * 1.5)), opts.max_levels)  # the last try is max_levels itself
        run = scip_run.run(task, graph, T, "count", opts, deadline)
        spent.append(run)
        if run.objective is not None:
            return run, "feasible"
        if run.enc.permanent:
            return None, f"infeasible: {run.enc.infeasible_reason}"
        if run.status != "infeasible":
            return None, f"not solved within the time limit at horizon {T}"


def _has_costs(task: GroundTask) -> bool:
    return any(a.cost is not None for a in task.actions)
