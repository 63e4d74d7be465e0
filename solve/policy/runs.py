"""The horizon policy for compressed motion: runs of a repeated motion action as one level each.

:func:`solve_runs` is the entry (from :func:`gtpmip.solve.policy.horizon.solve` where the task
compresses, :mod:`gtpmip.solve.model.compress`); a sequence the symbols force is solved on its own
model (:func:`_solve_skeleton`), a free order through the portfolio of
:mod:`gtpmip.solve.policy.free_order` (:func:`_optimise`).
"""

from __future__ import annotations

import math
import time

from gtpmip.hfg.landmarks import action_landmarks
from gtpmip.logs import logger
from gtpmip.solve.backend import scip_run  # scip_run.run: called through its module, one name to wrap
from gtpmip.solve.backend.scip_run import Run
from gtpmip.solve.bounds.order_bound import order_bound
from gtpmip.solve.model.compress import Compression, length, start_cost
from gtpmip.solve.model.encode import Encoding
from gtpmip.solve.model.graphs import compressed_graph
from gtpmip.solve.model.skeleton import Skeleton, forced_skeleton, schema_skeletons
from gtpmip.solve.options import OPTIMALITY_GAP, Options
from gtpmip.solve.plan.plan import Plan
from gtpmip.solve.status import AT_LIMIT, LARGER

from . import starts  # starts.goal_by_goal: called through its module, one name to wrap
from .answer import (
    add_runs,
    cross_check,
    finish,
    plan_of_runs,
    plan_of_start,
    polished,
    rounded_answer,
    timing_with_total,
)
from .free_order import ORDER_BOUND_SHARE, by_lengths, deadline_share, path_floor, skeletons_solved, with_proofs
from .rounding import rounded_plan
from .starts import better_start, feasible_first, read_start

log = logger(__name__)


def solve_runs(task, graph, comp: Compression, objective: str, opts: Options, deadline, timing, t_start, ir) -> Plan:
    """The horizon policy for compressed motion (see :mod:`gtpmip.solve.model.compress`).

    Levels are runs.  The compressed graph (runs of up to K unit steps) gives the fewest runs S0
    that can reach the goal; S starts at the larger of S0 and a run before each landmark action and
    one at the end.  A plan built goal by goal (:mod:`gtpmip.solve.policy.greedy`) is the first valid plan and the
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
    """A forced sequence (:mod:`gtpmip.solve.model.skeleton`): its model alone, exact for the whole problem.

    The fewest unit steps come from its count model (a few integers: the run lengths), then the
    objective is minimised at that horizon from the count model's plan.  Before SCIP branches on the
    count model, its run lengths relaxed and rounded up give the first plan (:mod:`gtpmip.solve.policy.rounding`),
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
    runner_up = None  # the order search's second start (:func:`gtpmip.solve.policy.starts.better_start`)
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
    none or a dearer one (:func:`gtpmip.solve.policy.answer.plan_of_runs`): the answer is never dearer than its start.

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


def _within_cap(plan: Plan, run, opts: Options) -> Plan:
    """A model at the max_levels horizon that has no plan proves none within it, not none at all
    (unless its infeasibility is permanent): status "error", not "infeasible"."""
    if plan.status == "infeasible" and not run.enc.permanent and opts.horizon is None:
        plan.status = "error"
        plan.message = f"no plan: {AT_LIMIT} {opts.max_levels} unit steps{LARGER}"
    return plan


