"""The horizon policy for compressed motion: runs of a repeated motion action as one level each.

:func:`solve_runs` is the entry (from :func:`gtpmip.solve.policy.horizon.solve` where the task
compresses, :mod:`gtpmip.solve.model.compress`); a sequence the symbols force is solved on its own
model (:func:`solve_skeleton`), a free order through the portfolio of
:mod:`gtpmip.solve.policy.free_order` (:func:`optimise`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from gtpmip.hfg.landmarks import action_landmarks
from gtpmip.logs import logger
from gtpmip.solve.bounds.order_bound import order_bound
from gtpmip.solve.model.compress import Start, length, start_cost
from gtpmip.solve.model.encode import Encoding
from gtpmip.solve.model.skeleton import Skeleton, forced_skeleton, schema_skeletons
from gtpmip.solve.options import OPTIMALITY_GAP
from gtpmip.solve.plan.plan import Plan
from gtpmip.solve.status import AT_LIMIT, LARGER, Status

from . import models, starts  # models.run, starts.goal_by_goal: called through their modules, one name to wrap
from .answer import cross_check, finish, model_or_start, no_plan, plan_of_start, rounded_answer
from .context import SolveContext
from .free_order import Proofs, by_lengths, path_floor, skeletons_solved
from .models import Guide, ModelSpec, Run
from .rounding import rounded_plan
from .starts import better_start, feasible_first, read_start

log = logger(__name__)


@dataclass
class Horizon:
    """Where the objective is optimised: unit horizon ``T``, at most ``S`` runs, from ``start`` (level
    states, runs); ``reason`` says why that horizon, ``retime`` where T is not the start's own (a fixed
    horizon: the cheapest-next plan is re-timed there)."""

    T: int
    S: int
    start: tuple
    reason: str
    retime: bool = False


def solve_runs(ctx: SolveContext, graph) -> Plan:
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
    opts, task, comp = ctx.opts, ctx.task, ctx.comp
    K = opts.horizon or opts.max_levels
    cgraph = ctx.compressed_graph(K)
    if cgraph.first_goal_level is None:
        # its levels are runs of up to K steps: where it levels off, no plan is within max_levels unit steps
        capped = opts.horizon is None and (cgraph.at_level_limit or cgraph.leveled_off_at is not None)
        return no_plan(ctx, Status.ERROR if capped else Status.INFEASIBLE, cgraph.unsolvable_reason + (
            f" (the compressed graph, runs of up to {K} steps){LARGER}" if capped else ""))
    sk = forced_skeleton(task, comp, opts.order) if opts.skeleton else None
    if sk is not None:
        return solve_skeleton(ctx, sk)
    # a run of motion before each landmark action and one at the end, unless the graph needs more levels
    S = max(cgraph.first_goal_level, 2 * len(action_landmarks(task)) + 1) + opts.extra_slots
    if opts.start is not None:
        start, T_start = read_start(task, comp, opts.start)
        reason = (f"the start plan's horizon {T_start}" if opts.horizon is None else
                  f"fixed by the caller (horizon={opts.horizon})")
        return optimise(ctx, Horizon(opts.horizon or T_start, max(S, len(start.runs) + opts.extra_slots), start,
                                     reason))
    fixed = opts.horizon  # the caller's horizon, or None: the fewest unit steps (+ extra_levels)
    first = starts.goal_by_goal(ctx, ctx.deadline)
    if first is not None:
        ctx.timing["first_plan"] = time.perf_counter() - ctx.t_start  # when a valid plan was first known
    if fixed is None:  # with a fixed horizon optimise does this, re-timing the cheapest-next plan at it
        first, _ = better_start(ctx, first, opts.max_levels)
    if first is not None and length(first.runs) > (fixed or opts.max_levels):
        log.info("feasible first: the goal-by-goal plan is longer than %s", f"the horizon {fixed}" if fixed else
                 f"max_levels={opts.max_levels}")
        first = None
        ctx.timing.pop("first_plan", None)  # not a plan of this horizon
    if fixed is not None and first is not None:
        return optimise(ctx, Horizon(fixed, max(S, len(first.runs) + opts.extra_slots), first,
                                     f"fixed by the caller (horizon={fixed})", retime=True))
    if first is None and ctx.budget.passed():
        # no model started past the limit could help: 30 boxes of task 2 with a free order at time_limit=60
        # spent 44 s more encoding two count models of 330k rows, and ended at 132 s with no plan anyway
        return no_plan(ctx, Status.TIME_LIMIT, "the time limit was reached, and the goal-by-goal plans found none "
                       "(a stage had no plan, or time ran out); give a free order its first plan with start=..., "
                       "e.g. the plan of order='fixed'")
    return _counted(ctx, graph, first, S)


def _counted(ctx: SolveContext, graph, first: tuple | None, S: int) -> Plan:
    """The fewest unit steps by the count model (from ``first``, the goal-by-goal plan, where there is
    one), then the objective at that horizon (:func:`optimise`); with a fixed horizon, the count model
    only looks for a plan that fits it."""
    opts, task = ctx.opts, ctx.task
    fixed = opts.horizon
    K = opts.horizon or opts.max_levels
    if first is not None:
        S = max(S, len(first.runs) + opts.extra_slots)
        K = length(first.runs)  # the fewest unit steps are at most the goal-by-goal plan's
    cgraph = ctx.compressed_graph(K)
    cap = opts.max_levels if fixed is None else min(fixed, opts.max_levels)
    # with a fixed horizon and no plan that fits, finding one is all that is left
    count_deadline = ctx.deadline if fixed is not None else ctx.budget.share(ctx.budget.COUNT)
    while True:
        start = first if first is not None else feasible_first(ctx, cgraph, K, count_deadline, S)
        if fixed is not None and start is not None and ctx.objective != "count":
            # a plan within the caller's horizon is all the count model is for: proving its steps the
            # fewest took four boxes of task 2 at horizon 46 the whole 60 s, and the answer was 100.05
            ctx.timing["first_plan"] = time.perf_counter() - ctx.t_start
            return optimise(ctx, Horizon(fixed, max(S, len(start.runs) + opts.extra_slots), start,
                                         f"fixed by the caller (horizon={fixed}); the goal-by-goal plan did not "
                                         "fit, the plan with the goal's order fixed does", retime=True))
        spec = ModelSpec(task, cgraph, K, "count", ctx.comp, S)
        run = models.run(ctx, spec, count_deadline, Guide(start=start))
        if run.objective is not None or run.enc.permanent or run.status != Status.INFEASIBLE or S >= cap:
            break
        S = min(max(S + 1, math.ceil(S * 1.5)), cap)
    if run.objective is None and first is None:
        return no_plan(ctx, *_no_plan_status(ctx, run, S))  # neither a goal-by-goal plan nor a count model's
    if run.objective is not None:
        states, runs = run.enc.read_runs()
        counted = ("the fewest unit steps over plans of at most {S} runs is {T}" if run.status == Status.OPTIMAL
                   else "{T} unit steps, the fewest the count model found over plans of at most {S} runs before "
                   "its time share ran out, not proven the fewest")
    else:
        (states, runs), counted = first, ("{T} unit steps, the goal-by-goal plan's (the count model found none "
                                          "with fewer among plans of at most {S} runs)")
    t_star = length(runs)
    reason = (f"fixed by the caller (horizon={fixed}); the goal-by-goal plan did not fit, the count model's does"
              if fixed is not None else
              counted.format(S=S, T=t_star) + f" (the unit graph's first goal level is {graph.first_goal_level}, "
              f"the compressed graph's {cgraph.first_goal_level} runs)")
    if ctx.objective == "count" and (fixed is not None or opts.extra_levels == 0) and run.objective is not None:
        return finish(ctx, run, reason)
    T = fixed or t_star + opts.extra_levels
    start = Start(states, runs)
    if first is not None and first is not start and length(first.runs) <= T \
            and start_cost(task, first) < start_cost(task, start):
        start = first  # the goal-by-goal plan fits the horizon and costs less than the count model's plan
    return optimise(ctx, Horizon(T, S, start, reason, retime=fixed is not None))


def _no_plan_status(ctx: SolveContext, run: Run, S: int) -> tuple[Status, str]:
    """Why the count models found no plan, and the status that says so."""
    fixed = ctx.opts.horizon
    if run.status != Status.INFEASIBLE:
        return Status.TIME_LIMIT, f"not solved within the time limit at {S} runs"
    if run.enc.permanent:  # on values no action changes: at every horizon
        return Status.INFEASIBLE, run.enc.infeasible_reason
    if fixed is not None and S >= fixed:  # a plan of T unit steps has at most T runs
        return Status.INFEASIBLE, f"none within the horizon {fixed} fixed by the caller (horizon={fixed})"
    # the runs grew to max_levels (a reason the encoder gives here is about this horizon)
    return Status.ERROR, f"{AT_LIMIT} {ctx.opts.max_levels} runs{LARGER}"


def solve_skeleton(ctx: SolveContext, sk: Skeleton) -> Plan:
    """A forced sequence (:mod:`gtpmip.solve.model.skeleton`): its model alone, exact for the whole problem.

    The fewest unit steps come from its count model (a few integers: the run lengths), then the
    objective is minimised at that horizon from the count model's plan (:func:`_skeleton_counted`).
    ``horizon=T`` (or a ``start`` plan's horizon) skips the count model; the start itself is not
    needed as a MIP start.  The objective's model is solved on the graph of runs of at most T steps
    first (its bounds are tighter; on task 1 SCIP proves the optimum in 0.4 s with it and not in 120 s
    with the count model's); then on the count model's graph: with the first, SCIP declared task 5's
    objective model infeasible although the count model's plan, validated, lies within its bounds and
    its actions are all allowed (a numerical failure).
    """
    opts, task = ctx.opts, ctx.task
    S, why = len(sk.levels), sk.describe(task)
    log.info("forced skeleton: %s (%d levels)", why, S)
    start = None
    if opts.horizon is not None or opts.start is not None:
        T = opts.horizon or read_start(task, ctx.comp, opts.start)[1]
        reason = f"{why}; horizon {T} " + ("fixed by the caller" if opts.horizon else "of the start plan")
    else:
        counted = _skeleton_counted(ctx, sk)
        if isinstance(counted, Plan):
            return counted
        T, start, reason = counted
    for K in dict.fromkeys((T, opts.max_levels)):
        spec = ModelSpec(task, ctx.compressed_graph(K), T, ctx.objective, ctx.comp, S, sk.levels)
        run = models.run(ctx, spec, ctx.deadline, Guide(start=start))
        if run.objective is not None or run.status != Status.INFEASIBLE or start is None:
            break
        log.warning("SCIP declared the forced sequence's model infeasible at horizon %d, where the count model "
                    "found a plan; solving it again with the looser bounds of runs up to %d steps", T, opts.max_levels)
    return model_or_start(ctx, start, run, T, reason)


def _skeleton_counted(ctx: SolveContext, sk: Skeleton) -> Plan | tuple[int, tuple, str]:
    """A forced sequence's fewest unit steps: the horizon, its start and the reason, or the answer itself.

    Before SCIP branches on the count model, its run lengths relaxed and rounded up give the first plan
    (:mod:`gtpmip.solve.policy.rounding`), the answer where the count model finds none in time.  (As a
    MIP start it cost more than it saved: in one 30-box run the solve then went to its 300 s limit,
    ending at 828.58, where without it the count model takes about 4 s and the optimum 816.57 is
    proven.)  Where the relaxation gives no plan in its few nodes (where the sequence leaves choices
    free, e.g. which point of the letter a box goes to), the goal-by-goal plan is the first plan, and
    the count model is built again with it as its start and ``Budget.COUNT`` of the time: without it,
    30 boxes of task 2 in their listed order and slots free had no plan at ``time_limit=60``, the
    relaxation and the count model both still branching.
    """
    opts, task = ctx.opts, ctx.task
    why = sk.describe(task)
    rounded, greedy = [], []

    def first_plan(enc: Encoding) -> bool:
        """The rounded plan, else the goal-by-goal one on the sequence's levels; True (the count model
        is not solved here) where the time limit has passed, or where the second is held."""
        t0 = time.perf_counter()
        rounded.append(rounded_plan(task, ctx.ir, enc, ctx.deadline, ctx.stop))
        ctx.timing["rounded"] = time.perf_counter() - t0
        if rounded[0] is None:
            plan = starts.goal_by_goal(ctx, ctx.deadline)
            placed = None if plan is None else sk.place(*plan)
            if placed is not None:
                greedy.append(placed)
        if rounded[0] is None and not greedy:
            return False
        ctx.timing["first_plan"] = time.perf_counter() - ctx.t_start  # validated: neither the shortest nor cheap
        return bool(greedy) or ctx.budget.passed()

    spec = ModelSpec(task, ctx.compressed_graph(opts.max_levels), opts.max_levels, "count", ctx.comp,
                     len(sk.levels), sk.levels)
    count = models.run(ctx, spec, ctx.deadline, Guide(before=first_plan))
    reason = f"{why}; the fewest unit steps"
    if greedy:
        count = models.run(ctx, spec, ctx.budget.share(ctx.budget.COUNT), Guide(start=greedy[0]))
    if count.objective is None and rounded and rounded[0] is not None:
        return rounded_answer(ctx, rounded[0][1], count, reason)
    if count.objective is None and not greedy or (
            ctx.objective == "count" and opts.extra_levels == 0 and count.objective is not None):
        return _within_cap(ctx, finish(ctx, count, reason), count)
    ctx.timing.setdefault("first_plan", time.perf_counter() - ctx.t_start)  # the count model's plan
    start = count.enc.read_runs() if count.objective is not None else greedy[0]
    T = length(start.runs) + opts.extra_levels
    counted = (f"the fewest unit steps is {length(start.runs)}" if count.status == Status.OPTIMAL else
               f"{length(start.runs)} unit steps, the fewest the count model found before its limit, not proven "
               f"the fewest" if count.objective is not None else
               f"{length(start.runs)} unit steps, the goal-by-goal plan's (the count model found none in time)")
    reason = f"{why}; {counted}" + (f", + {opts.extra_levels} extra" if opts.extra_levels else "")
    if ctx.budget.left() < count.encode_seconds:
        # the objective's model is as large as the count model: too little time is left to even build
        # it (30 boxes at time_limit=10: it took the solve to 18.5 s and still returned this plan)
        return plan_of_start(ctx, start, Status.TIME_LIMIT, None, reason,
                             "time limit reached before the objective could be optimised: the "
                             f"{'count model' if count.objective is not None else 'goal-by-goal'} plan is "
                             "returned", count.size)
    return T, start, reason


def optimise(ctx: SolveContext, at: Horizon) -> Plan:
    """The problem's objective at horizon ``at.T`` with at most ``at.S`` runs, from ``at.start``.

    With a free order's skeletons, the portfolio of :mod:`gtpmip.solve.policy.free_order` first
    (:func:`_by_skeletons`); where its proof closes the gap, or its skeletons hold every plan and the
    time is spent, its plan is the answer, else the full model solves from its plan."""
    opts, task = ctx.opts, ctx.task
    T, S, start = at.T, at.S, at.start
    runner_up = None  # the order search's second start (:func:`gtpmip.solve.policy.starts.better_start`)
    if opts.start is not None or at.retime:
        start, runner_up = better_start(ctx, start, T, retime=True)
        S = max(S, len(start.runs) + opts.extra_slots)
    proofs = Proofs(floor=path_floor(ctx, T))
    if opts.skeleton and ctx.objective != "count":
        start, answer = _by_skeletons(ctx, T, start, runner_up, proofs, at.reason)
        if answer is not None:
            return answer
        S = max(S, len(start.runs))
    S = min(S, T)
    spec = ModelSpec(task, ctx.compressed_graph(T), T, ctx.objective, ctx.comp, S)
    run = models.run(ctx, spec, ctx.deadline, Guide(start=start))
    return proofs.applied(model_or_start(ctx, start, run, T, f"{at.reason}; at most {S} runs"))


def _by_skeletons(ctx: SolveContext, T: int, start: tuple, runner_up: tuple | None, proofs: Proofs,
                  reason: str) -> tuple[tuple, Plan | None]:
    """The free order's skeleton models (:func:`gtpmip.solve.policy.free_order.skeletons_solved`) and
    the proof by lengths (:func:`gtpmip.solve.policy.free_order.by_lengths`): the better start, and
    the answer where the proof needs no full model (None: the full model is still to be solved)."""
    task, floor = ctx.task, proofs.floor
    sks = schema_skeletons(task, ctx.comp, ctx.opts.order, T)
    # before the models: the cutoff models skip what it covers; without skeletons it still lifts the bound
    if ctx.opts.order_bound and floor is not None and floor.all_still:
        floor.orders = order_bound(task, ctx.comp, ctx.budget.share(ctx.budget.ORDER_BOUND), T, floor.floor_with)
        if floor.orders is not None:
            ctx.timing["order_bound"] = floor.orders.seconds
    start, models_beside = skeletons_solved(ctx, T, start, sks, proofs, runner_up)
    start = by_lengths(ctx, T, start, sks, proofs, models_beside)
    proof = proofs.proof
    proven = proof is not None and proof["bound"] >= start_cost(task, start) * (1 - OPTIMALITY_GAP)
    # SCIP stops at its own clock's limit, a little before ours: less than a second left is none
    spent_all = proof is not None and proof["exhaustive"] and ctx.budget.left() < 1
    if not (proven or spent_all):
        return start, None
    message = (f"proven by the skeletons of each number of non-motion actions and the {floor.name}" if proven
               else "time limit reached in the skeletons of each number of non-motion actions, which hold "
               f"every plan with the {floor.name}")
    plan = plan_of_start(ctx, start, Status.OPTIMAL if proven else Status.TIME_LIMIT, proof["bound"], reason,
                         message, ctx.ledger[-1].size if ctx.ledger else None)
    if proven and ctx.opts.polish:
        plan = cross_check(task, ctx.ir, plan)
    return start, proofs.applied(plan)


def _within_cap(ctx: SolveContext, plan: Plan, run: Run) -> Plan:
    """A model at the max_levels horizon that has no plan proves none within it, not none at all
    (unless its infeasibility is permanent): status "error", not "infeasible"."""
    opts = ctx.opts
    if plan.status == Status.INFEASIBLE and not run.enc.permanent and opts.horizon is None:
        plan.status = Status.ERROR
        plan.message = f"no plan: {AT_LIMIT} {opts.max_levels} unit steps{LARGER}"
    return plan
