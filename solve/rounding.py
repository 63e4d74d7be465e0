"""A first plan for a forced sequence without branching: its run lengths relaxed, then rounded up.

Why: paper mode's first valid plan used to be the optimum of its count model
(:func:`solve.solver._solve_skeleton`), and SCIP's branch and bound on the
run lengths took 3 to 10 s of a 30-box solve before any plan was known.  A
forced sequence fixes every action binary, so with the run lengths
continuous what is left is convex and SCIP solves it at the root (0.3 s at
30 boxes).  Rounding each length up keeps that solution a plan wherever a
longer run can do what a shorter one did:

- the level states do not depend on the lengths (a run's controls ``U`` are
  its total motion), so the same states and controls are kept;
- the run's control box ``k lo <= U <= k hi`` only widens with ``k`` when
  ``lo <= 0 <= hi``, and so does a guard on the mean control ``U / k`` that
  zero meets (its perspective is non-increasing in ``k``);
- the horizon grows by less than one unit step per run.

The plan is validated before it is used, so a task where rounding breaks a
constraint (a control box that excludes zero) only loses this plan: the
count model is then the first, as before.
"""

from __future__ import annotations

import logging
import threading
import time

from pyscipopt import SCIP_PARAMSETTING, Model

from hfg.ground import GroundTask

from .compress import expand, length
from .encode import Encoding
from .interrupt import optimize
from .plan import Plan, build_plan
from .validate import objective_value, validate

log = logging.getLogger("gtpmip")

# SCIP's own integrality tolerance: a length within it of an integer is that integer, not the next one
INTEGRAL = 1e-6


def rounded_plan(task: GroundTask, ir, enc: Encoding, deadline: float | None,
                 stop: threading.Event) -> tuple[tuple, Plan] | None:
    """A forced sequence's count model (``enc``, not yet solved) with continuous run lengths, each
    rounded up: its plan as level states and runs ``(level, action, U, k)`` and as a validated Plan.
    None where SCIP finds no relaxed plan in time or the rounded one does not validate.  A Ctrl-C
    sets ``stop``, as in the solver's own models.

    The relaxation is solved on a copy of the model (0.13 s at 30 boxes, against 1.3-2.2 s to encode
    it again), so the count model itself is left as it was built, for SCIP to solve next."""
    t0 = time.perf_counter()
    src = enc.model
    m = Model(sourceModel=src)
    m.hideOutput()
    pairs = list(zip(src.getVars(), m.getVars()))  # in the same order, until a type changes (SCIP sorts by type)
    for _, v in pairs:
        if v.vtype() == "INTEGER":  # the run lengths: the only general integers of a count model
            m.chgVarType(v, "CONTINUOUS")
    # SCIP's default tolerances, the validator's 1e-6 having the last word: at the 1e-8 of the solver's
    # models its LP failed on 30 boxes while the graph's bounds were not yet capped (big-M near 5e9)
    m.setHeuristics(SCIP_PARAMSETTING.FAST)
    if deadline is not None:
        m.setParam("limits/time", max(1.0, deadline - time.perf_counter()))
    optimize(m, stop)
    if m.getNSols() == 0:
        log.info("rounded run lengths: the relaxed model has no plan (%s)", m.getStatus())
        return None
    best = m.getBestSol()
    sol = src.createSol()
    for v, w in pairs:
        src.setSolVal(sol, v, m.getSolVal(best, w))
    states, runs = enc.read_runs(sol, up=INTEGRAL)
    src.freeSol(sol)
    relaxed = m.getObjVal()
    x, steps = expand(task, states[0], runs)
    objective = objective_value(task, x, [(t, task.actions[a], u) for t, a, u in steps])
    plan = build_plan(task, x, steps, status="feasible", objective=objective, bound=None, model={},
                      horizon_reason=f"the forced sequence's least unit steps with continuous run lengths "
                      f"({relaxed:.6g}), each rounded up", message="the run lengths rounded up")
    check = validate(ir, plan)
    if not check.valid:
        log.info("rounded run lengths: the plan does not validate (%s)", "; ".join(check.errors[:3]))
        return None
    plan.validation = {"valid": True, "errors": []}
    log.info("feasible first: %d unit steps with the run lengths rounded up (relaxed %.6g) in %.2f s, cost %.6g",
             length(runs), relaxed, time.perf_counter() - t0, objective)
    return (states, runs), plan
