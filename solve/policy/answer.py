"""From a solution to the returned :class:`gtpmip.solve.plan.plan.Plan`: its cost, validation, repair and cvxpy cross-check.

Every plan the solver returns is built here and checked by the validator first (:func:`record_check`:
one that fails is a bug, raised loudly); a start returned as the answer is re-validated the same way.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from gtpmip.dsl.errors import GtpmipError
from gtpmip.dsl.ir import ProblemIR
from gtpmip.hfg.ground import GroundTask
from gtpmip.logs import logger
from gtpmip.solve.model.compress import expand, length, start_cost, steps_cost
from gtpmip.solve.options import OPTIMALITY_GAP
from gtpmip.solve.plan.plan import Plan, build_plan, gap_of
from gtpmip.solve.plan.validate import read_steps, validate
from gtpmip.solve.status import Status

from .context import SolveContext

if TYPE_CHECKING:
    from .models import Run

log = logger(__name__)


POLISH_TOL = 1e-5  # relative agreement of the MICP and the cvxpy re-optimisation


class SolverError(GtpmipError):
    """The solver returned a plan that does not validate: a bug, reported loudly."""


def _trim(states: np.ndarray, steps: list, idle_free: bool) -> tuple[np.ndarray, int]:
    """Drop trailing idle steps (when idling is free) so the horizon is the number of steps used."""
    if not idle_free:
        return states, len(states) - 1
    T = (max(t for t, _, _ in steps) + 1) if steps else 0
    return states[:T + 1], T


def record_check(plan: Plan, check, what: str = "the solver's plan") -> None:
    """Keep the validator's verdict on the plan; a plan that fails it is a bug, raised loudly."""
    plan.validation = {"valid": check.valid, "errors": list(check.errors)}
    if not check.valid:
        raise SolverError(f"{what} does not validate:\n  " + "\n  ".join(check.errors))


def no_plan(ctx: SolveContext, status: Status, why: str, horizon: int = 0, **more) -> Plan:
    """The answer without a plan, with ``why`` there is none (its message reads "no plan: ..."); ``more``:
    the other fields of the :class:`Plan` (``bound``, ``model``, ``horizon_reason``, ``validation``)."""
    return Plan(**ctx.names, status=status, objective=None, bound=more.pop("bound", None), gap=None,
                horizon=horizon, timing_s=ctx.timing_s(), message=f"no plan: {why}", **more)


def finish(ctx: SolveContext, run: Run, reason: str) -> Plan:
    """The model's own plan (validated, repaired, cross-checked), or its lack of one, as the answer."""
    task, ir = ctx.task, ctx.ir
    T = run.enc.T
    size = run.size
    if run.objective is None:
        msg = run.enc.infeasible_reason or f"the MICP at horizon {T} is {run.status}"
        return no_plan(ctx, run.status, msg, T, bound=run.bound, model=size, horizon_reason=reason)
    states, steps = run.enc.read()
    states, horizon = _trim(states, steps, run.enc._idle_is_free())
    # the reported cost is that of the returned trajectory (SCIP's value can differ in the 7th digit)
    objective = steps_cost(task, states, steps)
    plan = build_plan(task, states, steps, status=run.status, objective=objective, bound=run.bound,
                      horizon=horizon, model=size, horizon_reason=reason)
    check = validate(ir, plan)
    if not check.valid:
        plan, check = _repair(task, ir, plan, check)
    record_check(plan, check)
    plan.checks.update(root_bound=run.root_bound, first_incumbent_s=run.first_incumbent_s)
    plan = polished(ctx, plan)
    plan.timing_s = ctx.timing_s()
    return plan


def polished(ctx: SolveContext, plan: Plan) -> Plan:
    """An optimal plan with cvxpy's cross-check (:func:`cross_check`), where it has a continuous part
    to re-solve exactly (with ``disc_sides`` its guards are polygons: :func:`exact_guards` does it)."""
    opts = ctx.opts
    if opts.polish and plan.status == Status.OPTIMAL and plan.steps and ctx.task.n_state and not opts.disc_sides:
        return cross_check(ctx.task, ctx.ir, plan)
    return plan


def _repair(task: GroundTask, ir, plan: Plan, check):
    """Re-solve the continuous part of a plan that misses a guard by a hair, for the same discrete choices.

    A switched guard ``g <= M (1 - q)`` leaks ``M`` times SCIP's integrality tolerance when ``q`` is
    1 - 1e-8 rather than 1: with the graph's bounds ten units wide that is about 1e-4.  cvxpy, given the
    plan's action sequence and region choices, returns the exact continuous optimum for them.
    """
    got = _reoptimised(task, ir, plan, status=plan.status, bound=plan.bound)
    if got is None or not got[1].valid:
        return plan, check
    fixed, fixed_check = got
    log.info("the MICP's plan missed %d check(s) by solver tolerance; its continuous part was re-solved "
             "with cvxpy (objective %.6g -> %.6g)", len(check.errors), plan.objective, fixed.objective)
    fixed.checks["repaired"] = list(check.errors)
    return fixed, fixed_check


def _reoptimised(task: GroundTask, ir, plan: Plan, status: str, bound: float | None, pol=None):
    """The plan's own action sequence with cvxpy's exact continuous optimum (``pol``, where it is
    already known), and the validator's check of it; None when cvxpy finds no optimum.  The bound
    is kept, but never above the new cost (the same actions: SCIP's bound can only be numerically off)."""
    from gtpmip.solve.plan.polish import polish_plan

    pol = polish_plan(task, plan) if pol is None else pol
    if pol.status != Status.OPTIMAL:
        return None
    read, _ = read_steps(task, plan)
    sequence = [(s.t, s.action.index) for s in read.steps]
    bound = None if bound is None else min(bound, pol.objective)
    new = build_plan(task, pol.states, pol.steps(sequence), status=status, objective=pol.objective, bound=bound,
                     horizon=plan.horizon, model=plan.model, horizon_reason=plan.horizon_reason, message=plan.message)
    return new, validate(ir, new)


def cross_check(task: GroundTask, ir, plan: Plan) -> Plan:
    """Re-optimise the continuous part of the plan's action sequence with cvxpy and compare.

    A polish slightly *above* is expected where guards are tangent (the MICP meets them to SCIP's
    feasibility tolerance, and the optimum moves like its square root).  A polish *below* by more
    than ``POLISH_TOL`` means SCIP stopped short of the sequence's continuous optimum (paper mode on
    19 and 30 boxes: 2.6e-5 and 1.5e-5 dearer, where its gap limit and its 1e-6 feasibility tolerance
    meet): the polished plan (the same actions, validated) is returned instead, its bound no higher
    than its cost, and ``checks["polished_from"]`` keeps the MICP's objective.  Below SCIP's own bound
    by more than the tolerance, the MICP's continuous part would be wrong: that is warned about.
    """
    from gtpmip.solve.plan.polish import polish_plan

    pol = polish_plan(task, plan)
    if pol.status != Status.OPTIMAL:
        plan.checks["polish_status"] = pol.status
        return plan
    diff = (pol.objective - plan.objective) / max(1.0, abs(plan.objective))
    plan.checks["polish_objective"] = pol.objective
    plan.checks["polish_relative_difference"] = diff
    if diff >= -POLISH_TOL:
        return plan
    if plan.bound is not None and pol.objective < plan.bound - POLISH_TOL * max(1.0, abs(plan.bound)):
        log.warning("SCIP's bound %.8g lies %.3g (relative) above a plan of its own actions (cvxpy's, %.8g): "
                    "numerically off; the bound becomes that plan's cost", plan.bound,
                    (plan.bound - pol.objective) / max(1.0, abs(plan.bound)), pol.objective)
    got = _reoptimised(task, ir, plan, plan.status, plan.bound, pol)
    if not got[1].valid:
        return plan
    better = got[0]
    log.info("cvxpy re-solved the plan's continuous part %.3g (relative) cheaper: %.8g -> %.8g", -diff,
             plan.objective, better.objective)
    record_check(better, got[1])
    better.timing_s, better.message = plan.timing_s, plan.message
    better.checks = dict(plan.checks, polished_from=plan.objective)
    return better


def exact_guards(ir: ProblemIR, task: GroundTask, plan: Plan, sides: int) -> Plan:
    """A plan solved with inscribed polygons: re-optimise its sequence with the exact discs (cvxpy).

    SCIP's status and bound are those of the polygon problem, whose optimum is at or above the exact
    one, so they certify nothing about the exact problem: the plan is ``feasible`` with no bound, and
    ``checks["polygon"]`` keeps what SCIP proved.  The sequence's exact continuous optimum replaces the
    plan's when it validates (never dearer: the polygon plan is feasible for the exact problem).
    """
    inner = dict(sides=sides, status=plan.status, objective=plan.objective, bound=plan.bound)
    got = _reoptimised(task, ir, plan, status=Status.FEASIBLE, bound=None)
    if got is not None and got[1].valid and got[0].objective < plan.objective:
        better = got[0]
        better.validation = {"valid": True, "errors": []}
        better.timing_s, better.checks = plan.timing_s, dict(plan.checks)
        plan = better
    plan.status = Status.FEASIBLE if plan.status == Status.OPTIMAL else plan.status
    plan.bound = plan.gap = None
    plan.checks["polygon"] = inner
    return plan


def plan_of_start(ctx: SolveContext, start: tuple, status: Status, bound: float | None, reason: str, message: str,
                  size: dict | None = None) -> Plan:
    """A plan (level states, runs) as the answer, re-validated, with a bound where one is known.

    A start read back from a model meets its rows only to SCIP's tolerance, as the model's own plan
    does, and is repaired as that one is (:func:`_repair`): 19 boxes of task 1 at ``time_limit=10``
    from paper mode's plan ended in an error, its search's plan missing a separation by 1e-6."""
    task, ir = ctx.task, ctx.ir
    states, runs = start
    x, steps = expand(task, states[0], runs)
    objective = steps_cost(task, x, steps)
    if bound is not None and not -1e19 < bound < 1e19:
        bound = None
    elif bound is not None and bound > objective + 1e-9:  # a proof reaches past the plan's own cost
        bound = objective if status == Status.OPTIMAL else None  # within tolerances; else it is not this plan's
    plan = build_plan(task, x, steps, status=status, objective=objective, bound=bound, model=size or {},
                      horizon_reason=reason, message=message)
    check = validate(ir, plan)
    if not check.valid:
        plan, check = _repair(task, ir, plan, check)
    record_check(plan, check, "the start plan")
    plan.timing_s = ctx.timing_s()
    return plan


def plan_of_runs(ctx: SolveContext, start: tuple, run: Run, reason: str, read_back: float | None = None) -> Plan:
    """The start itself, when SCIP stopped before it had a solution of its own, or with a dearer one
    (by its value, or ``read_back``: the cost of its plan as read back and validated).

    On large models presolving can use the whole limit before the MIP start is even completed; the
    start is a valid plan of this problem (re-validated here), so it is the answer, with SCIP's
    bound where it has one and SCIP's status where SCIP found a plan ('optimal': the start is within
    the gap of the optimum too).  Nine boxes of task 2 at 300 s: the full model ended at 146.86 from
    a start of at most 141.38 (the schema model's plan), and that was the answer.  A model SCIP
    declares infeasible although it holds the start is numerically off (task 5's forced sequence
    once was): the start is a plan, with no bound.
    """
    if run.objective is not None:
        found = f"{run.objective:.6g}" if read_back is None else f"{read_back:.6g}, as read back and validated"
        why = f"SCIP's best plan ({found}) is dearer than its start"
        status = run.status if run.status in (Status.OPTIMAL, Status.FEASIBLE) else Status.TIME_LIMIT
    elif run.status == Status.INFEASIBLE:
        why = "SCIP declared the model infeasible, numerically off: its start is a plan of it"
        status = Status.FEASIBLE
    else:
        why, status = "SCIP found no plan of its own within the time limit", Status.TIME_LIMIT
    plan = plan_of_start(ctx, start, status, None if run.status == Status.INFEASIBLE else run.bound,
                         reason, f"{why}: the start plan is returned", run.size)
    plan.checks["root_bound"] = run.root_bound
    return plan


def rounded_answer(ctx: SolveContext, plan: Plan, count: Run, reason: str) -> Plan:
    """The rounded plan (validated), where the count model found none in the time left (or was
    stopped): status 'time_limit', no bound."""
    plan.status = Status.TIME_LIMIT
    plan.horizon_reason = f"{reason}: not found in time; {plan.horizon_reason}"
    plan.message = ("time limit reached before the count model found a plan: the plan of the run lengths "
                    "relaxed and rounded up is returned")
    plan.model = count.size
    plan.timing_s = ctx.timing_s()
    return plan


def lift_bound(plan: Plan, bound: float) -> None:
    """A second valid lower bound (the skeletons by length) where it is above SCIP's: the plan's bound,
    gap and status follow it."""
    if plan.objective is None or (plan.bound is not None and plan.bound >= bound):
        return
    plan.bound = min(bound, plan.objective)
    plan.gap = gap_of(plan.objective, plan.bound)
    if plan.gap <= OPTIMALITY_GAP:
        plan.status = Status.OPTIMAL


def model_or_start(ctx: SolveContext, start: tuple | None, run: Run, T: int, reason: str) -> Plan:
    """The model's plan, or the start it was given where that is a plan of the horizon and SCIP has
    none or a dearer one (:func:`plan_of_runs`): the answer is never dearer than its start.

    Dearer by SCIP's value past its gap (its plan is then not even read back), or by the cost of its
    plan as read back, validated and repaired, at all: four boxes of task 2 in the suite returned
    81.04106 from a start of 81.04033, SCIP's value being within its 1e-5 gap of the start.
    """
    if start is None or length(start.runs) > T:
        return finish(ctx, run, reason)
    cost = start_cost(ctx.task, start)
    if run.objective is None or (run.status != Status.OPTIMAL and run.objective > cost * (1 + OPTIMALITY_GAP)):
        return plan_of_runs(ctx, start, run, reason)
    plan = finish(ctx, run, reason)
    if plan.objective > cost * (1 + START_TOL):
        return polished(ctx, plan_of_runs(ctx, start, run, reason, read_back=plan.objective))
    return plan


START_TOL = 1e-9  # relative: a plan of the model this much dearer than its start is its start's equal
