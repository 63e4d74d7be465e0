"""First plans: goal by goal (:mod:`gtpmip.solve.policy.greedy`), re-timed, with the goal's order fixed, or read from a plan.

Every solve of compressed motion starts from a valid plan, so it returns one quickly and SCIP
spends its time improving it; with a free order the cheapest-next plan replaces paper mode's where
it is cheaper, and the order search goes on from the other where time is left (:func:`better_start`).
"""

from __future__ import annotations

import time

from gtpmip.dsl.errors import GtpmipError
from gtpmip.hfg.graph import build_graph
from gtpmip.logs import logger, quiet
from gtpmip.solve.model.compress import Compression, compressed_task, expand, length, runs_of, start_cost, steps_cost
from gtpmip.solve.model.skeleton import skeleton_along
from gtpmip.solve.plan.plan import Plan
from gtpmip.solve.plan.validate import read_steps, validate_read

from . import models  # models.run: called through its module, one name to wrap for every model
from .context import Budget, SolveContext
from .greedy import greedy_plan
from .models import Guide, ModelSpec, complete_start
from .order_search import sequence_of

log = logger(__name__)


def goal_by_goal(ctx: SolveContext, deadline: float | None, cheapest: bool = False, finish: bool = True):
    """The goal-by-goal plan (:mod:`gtpmip.solve.policy.greedy`) as level states and runs, or None (``finish`` False:
    also when its time share, ``Budget.GREEDY`` of the time left before ``deadline``, ends first)."""
    task, comp = ctx.task, ctx.comp
    t0 = time.perf_counter()
    g_deadline = Budget.part(deadline, Budget.GREEDY)
    with quiet():
        result = greedy_plan(task, comp, lambda sub, sc, S, dl: solve_stage(ctx, sub, sc, S, dl),
                             g_deadline, cheapest, finish)
    key = "greedy_cheapest" if cheapest else "greedy"
    ctx.timing[key] = time.perf_counter() - t0
    if result is None:
        return None
    log.info("feasible first: a plan of %d unit steps built goal by goal (%s) in %.2f s, cost %.6g",
             len(result[1]), "cheapest next" if cheapest else "listed order", ctx.timing[key],
             steps_cost(task, *result))
    return runs_of(task, comp, result[0][0], result[1])


def better_start(ctx: SolveContext, start: tuple | None, T: int,
                 retime: bool = False) -> tuple[tuple | None, tuple | None]:
    """With a free order, the start and the runner-up: the cheapest-next goal-by-goal plan replaces
    ``start`` when it fits T and costs less.  With ``retime`` (T is the horizon, not a cap) it is
    otherwise first re-timed in its own sequence's model at horizon T (:func:`_retimed`), whether it
    fits or not (it runs each stage in its fewest steps, so its cost says little of its order's at
    T).  The runner-up is the other of the two, where both fit: the order search goes on from it
    where it reaches a local optimum with time left (:func:`gtpmip.solve.policy.order_search.search_from_each`).
    With a start, the cheapest-next plan is given up once it would end well past its time share
    (:func:`gtpmip.solve.policy.greedy.greedy_plan`; the start is then kept).

    Both, since neither start is the better one everywhere: task 1's cheapest-next plan (407.20 in
    178 steps, paper mode's 399.11 in 201) re-timed is 338.42, and at ``time_limit=60`` the search
    from it reaches 336.98, from paper mode's plan 395.37; six boxes of task 2's (133.27 in 65)
    re-timed is 114.85, paper mode's 128.14 in 70, and the search from the first ends at 114.04,
    from the second at 111.66."""
    task, opts = ctx.task, ctx.opts
    if opts.order != "free" or not opts.greedy_free:
        return start, None
    alt = goal_by_goal(ctx, ctx.deadline, cheapest=True, finish=start is None)
    if alt is None:
        return start, None

    def below_start(plan: tuple) -> bool:
        return start is None or start_cost(task, plan) < start_cost(task, start) - 1e-9

    fits = length(alt.runs) <= T
    cheaper = fits and below_start(alt)
    # where it fits and is cheaper already it is the start either way, and the order search's first
    # model re-times it (30 boxes of task 2: re-timed here too, 8.7 s more for the same plan)
    if retime and start is not None and ctx.objective == "problem" and not cheaper:
        timed = _retimed(ctx, T, alt)
        if timed is not None:
            log.info("feasible first: the cheapest-next plan re-timed: %.6g in %d steps -> %.6g in %d, the start's "
                     "cost %.6g", start_cost(task, alt), length(alt.runs), start_cost(task, timed), length(timed.runs),
                     start_cost(task, start))
            alt, fits, cheaper = timed, True, below_start(timed)
    if cheaper:
        log.info("feasible first: the cheapest-next plan is the start")
        return alt, start
    return start, alt if fits else None


def _retimed(ctx: SolveContext, T: int, plan: tuple) -> tuple | None:
    """``plan`` re-timed at horizon T in its own sequence's model, its choices kept
    (:func:`gtpmip.solve.policy.models.complete_start`), or None.  The cheapest-next plan runs each stage in its fewest
    steps, so its length says little of the horizon its order needs: four boxes of task 3 take 55
    steps goal by goal, and 54 re-timed (103.33, paper mode 112.81 at 54)."""
    task, comp = ctx.task, ctx.comp
    sk = skeleton_along(task, comp, sequence_of(comp, plan))
    placed = None if sk is None else sk.place(*plan)
    if placed is None:
        return None
    spec = ModelSpec(task, ctx.compressed_graph(T), T, ctx.objective, comp, len(sk.levels), sk.levels)
    got, _ = complete_start(ctx, spec, None, placed, placed, ctx.deadline)
    if got is None:
        return None
    x, steps = expand(task, got[0][0], got[1])
    return runs_of(task, comp, x[0], steps)


def solve_stage(ctx: SolveContext, sub, sub_comp, S: int, deadline: float | None):
    """One stage of the goal-by-goal plan (``sub``, a task of ``ctx.task``'s): fewest unit steps, then the
    objective; unit (states, steps, cost)."""
    opts = ctx.opts
    cg = build_graph(compressed_task(sub, sub_comp, opts.max_levels), max_levels=opts.max_levels, backend="numpy")
    if cg.first_goal_level is None:
        return None
    S = max(S, cg.first_goal_level)
    run = models.run(ctx, ModelSpec(sub, cg, opts.max_levels, "count", sub_comp, S), deadline, Guide(small=True))
    if run.objective is None:
        return None
    T = length(run.enc.read_runs().runs)
    if T == 0 or ctx.objective == "count":
        return (*run.enc.read(), run.objective)
    # No start: completing the count model's plan took most of the objective model's time, in a twin
    # (:func:`gtpmip.solve.policy.models.complete_start`) or in SCIP's completesol (0.45 of 0.61 s on a stage of 30 boxes of task
    # 2), and SCIP finds the optimum of so small a model without one (30 boxes: the stages' SCIP time
    # 4.9 s -> 3.1 s, the same plan)
    cg = build_graph(compressed_task(sub, sub_comp, T), max_levels=opts.max_levels, backend="numpy")
    best = models.run(ctx, ModelSpec(sub, cg, T, ctx.objective, sub_comp, min(S, T)), deadline, Guide(small=True))
    best = best if best.objective is not None else run
    return (*best.enc.read(), best.objective)


def feasible_first(ctx: SolveContext, cgraph, K: int, deadline: float | None, S: int):
    """A quick plan for the free-order count model: the same model with the goal's order fixed.

    Fixing the order in which goal atoms become true (paper mode) removes most of the search (which
    object next), so SCIP finds and proves it fast; its plan is feasible for the free model and is
    given to it as a MIP start, so the free model always has an incumbent.  It has ``Budget.FIXED_ORDER``
    of the time left before ``deadline``.
    """
    if ctx.opts.order != "free":
        return None
    spec = ModelSpec(ctx.task, cgraph, K, "count", ctx.comp, S, order="fixed")
    run = models.run(ctx, spec, Budget.part(deadline, Budget.FIXED_ORDER))
    if run.objective is None:
        return None
    log.info("feasible first: %d unit steps with the goal's order fixed", round(run.objective))
    return run.enc.read_runs()


START_ERRORS = 5  # of an invalid start plan's errors, those shown


def read_start(task, comp: Compression, plan) -> tuple[tuple, int]:
    """A start plan (Plan or dict) as level states and runs, and its horizon.  It must be a valid plan of
    this problem: a plan of another one was read from its own initial state, and its horizon taken."""
    d = plan.to_dict() if isinstance(plan, Plan) else plan
    read, errors = read_steps(task, d)
    if read is None:
        raise GtpmipError("the start plan cannot be read:\n  " + "\n  ".join(errors))
    check = validate_read(task, read)
    if not check.valid:
        shown = check.errors[:START_ERRORS] + ([f"... {len(check.errors) - START_ERRORS} more"]
                                               if len(check.errors) > START_ERRORS else [])
        raise GtpmipError(f"the start plan is not a valid plan of problem '{task.problem.name}':\n  "
                          + "\n  ".join(shown))
    return runs_of(task, comp, read.initial, [(s.t, s.action.index, s.u) for s in read.steps]), read.horizon
