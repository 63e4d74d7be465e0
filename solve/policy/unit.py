"""The horizon policy of unit steps, where no motion compresses into runs.

Every model allows idle steps, so the model at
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
"""

from __future__ import annotations

import math

from gtpmip.hfg.ground import GroundTask
from gtpmip.solve.model.compress import RunStep, Start
from gtpmip.solve.model.skeleton import Skeleton, fewest_actions_skeleton
from gtpmip.solve.options import Options
from gtpmip.solve.plan.plan import Plan
from gtpmip.solve.status import AT_LIMIT, LARGER, Status

from . import models  # models.run: called through its module, one name to wrap
from .answer import finish, model_or_start, no_plan
from .context import SolveContext
from .models import Guide, ModelSpec, Run


def solve_unit(ctx: SolveContext, graph) -> Plan:
    """No compressed motion: the fewest actions, then the objective there (``horizon=T``: one model at T).

    The first model is at the graph's first goal level (or the fewest actions of any path over the
    task's atoms, where that is more); where it is infeasible, count models grow the horizon until
    one has a plan (:func:`_grow`), and the objective is minimised at its number of actions."""
    task, opts = ctx.task, ctx.opts
    if opts.horizon is not None:
        run = models.run(ctx, ModelSpec(task, graph, opts.horizon, ctx.objective), ctx.deadline)
        return finish(ctx, run, f"fixed by the caller (horizon={opts.horizon})")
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
        return no_plan(ctx, status, f"the MICP was {why}", T, horizon_reason=reason)
    states, runs = grown.enc.read_runs()
    k = len(runs)
    proven = "the fewest" if grown.status == Status.OPTIMAL else "at most"
    reason = f"{tried} is infeasible; feasible at {grown.enc.T}, where {proven} actions is {k}"
    if ctx.objective == "count" and opts.extra_levels == 0:
        return finish(ctx, grown, reason)
    order = sorted(runs, key=lambda s: s[0])
    start = Start(states[[0] + [t + 1 for t, *_ in order]],
                  [RunStep(i, a, u, 1) for i, (_, a, u, _) in enumerate(order)])
    # fewer actions than k are proven none only where the count model is optimal; where the first walk of the
    # abstraction found no skeleton (too many atom sets, or the options), a second walk finds none either
    sk = _fewest(task, opts, k, k) if grown.status == Status.OPTIMAL and sk is not None else None
    spec = ModelSpec(task, graph, k + opts.extra_levels, ctx.objective, skeleton=sk.levels if sk else None)
    # the count model's plan is a plan of the problem: where this model has none (or a dearer one) in its
    # time, that plan is the answer (two robots sharing four tasks returned no plan at all here)
    return model_or_start(ctx, start, models.run(ctx, spec, ctx.deadline, Guide(start=start)), spec.T, reason)


def _fewest(task: GroundTask, opts: Options, at_least: int, at_most: int) -> Skeleton | None:
    """The skeleton of a horizon that only plans of exactly its number of actions fit (the fewest any
    plan takes, :func:`gtpmip.solve.model.skeleton.fewest_actions_skeleton`), where the options allow it: none with
    extra levels (plans may then idle) or with skeletons off."""
    if not opts.skeleton or opts.extra_levels:
        return None
    return fewest_actions_skeleton(task, opts.order, at_least, at_most)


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
