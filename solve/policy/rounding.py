"""Plans without branching on run lengths: the lengths relaxed to reals, then rounded.

With every action binary fixed, what is left of a compressed model is convex once its run lengths
are continuous, and SCIP solves it at the root.  Two uses:

*A first plan for a forced sequence* (:func:`rounded_plan`), its lengths rounded up.

Why: paper mode's first valid plan used to be the optimum of its count model
(:func:`gtpmip.solve.policy.horizon._solve_skeleton`), and SCIP's branch and bound on the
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
goal-by-goal plan is then the first.  So does a sequence that leaves a
disjunction free (where on the letter a box goes, with slots free): its
relaxation is a MIP still, given ``ROUNDED_NODES`` nodes.

*A start re-timed* (:func:`retimed`): a start's own actions and choices, at
its horizon, with the timing that suits them.  The cheapest-next plan of 30
boxes of task 2 (738.99) moves at full speed stage by stage, 326 unit steps
in a horizon of 381; its own sequence's model, its choices kept, spent 75 s
branching on 61 run lengths and reached 600.34 in some runs, 738.50 in
another.  Relaxed, the same model is one convex program (597.70 in 6.3 s);
rounded within the relaxation's own total, with its lengths fixed, it is a
plan of 600.34, 8.3 s in all.  Rounding up would not do here: the relaxed
lengths fill the horizon, and 61 runs each up to one step longer do not fit.
So each length is rounded down, but not below what its relaxed controls need
(the control box ``k lo <= U <= k hi``), and the steps left of the relaxed
total go one by one where they save most: ``Q(d) (1/k - 1/(k+1))`` for the
run's stage cost ``Q(d) / k`` (:mod:`gtpmip.solve.model.compress`).  The caller solves
the model with those lengths fixed, every continuous choice free again.
Where the runs at the velocity bound need more than the total holds, those
are held to the steps they need and the relaxation is solved again (task 1's
cheapest-next plan at paper mode's horizon, whose first rounding did not
fit: 401.49 -> 346.83).
"""

from __future__ import annotations

import heapq
import math
import threading
import time

import numpy as np

from gtpmip.hfg.ground import GroundTask
from gtpmip.logs import logger
from gtpmip.solve.backend.interrupt import optimize
from gtpmip.solve.backend.scip import SCIP_PARAMSETTING, Model
from gtpmip.solve.model.compress import Compression, RunStep, Start, expand, length
from gtpmip.solve.model.encode import Encoding
from gtpmip.solve.plan.plan import Plan, build_plan
from gtpmip.solve.plan.validate import objective_value, validate

log = logger(__name__)

# SCIP's own integrality tolerance: a length within it of an integer is that integer, not the next one
INTEGRAL = 1e-6
# branch-and-bound nodes of the rounded plan's relaxation at most: the forced sequences of the tests'
# random tasks need up to 10 (1 left five of ten without a plan); 30 boxes with slots free end in 2.6 s
ROUNDED_NODES = 100
# relaxed solves of a re-timing at most: after each whose rounding does not fit, the runs whose
# controls need more steps than their relaxed length are held to that many, and it is solved again
RETIME_ROUNDS = 4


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
    # Where the sequence leaves choices free (which point of the letter a box goes to) the relaxation is a
    # MIP still, and slow: 9 boxes of task 2 with slots free spent 58.7 s of a 60 s limit here and no
    # plan was left for the count model.  A few nodes without cuts settle the other cases (paper mode
    # at the root: 0.4 s at 30 boxes); past them the goal-by-goal plan comes first (:mod:`gtpmip.solve.policy.horizon`)
    m.setParam("limits/nodes", ROUNDED_NODES)
    m.setSeparating(SCIP_PARAMSETTING.OFF)
    if not _solved(m, deadline, stop, "rounded run lengths"):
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
    return Start(states, runs), plan


def retimed(task: GroundTask, comp: Compression, twin, start: tuple, deadline: float | None,
            stop: threading.Event) -> tuple[tuple, float] | None:
    """``start`` (level states, runs of the twin's shape) with its actions and atoms, its run lengths
    relaxed and rounded (see the module docstring), and the relaxation's optimum: a bound on every
    timing of these actions in the twin.  ``twin()`` builds a model not yet solved, its choices
    fixed as the caller wants them (None: out of time), one for each relaxed solve.  Where the
    rounding does not fit the relaxed total, the runs whose controls need more steps than their
    relaxed length are held to that many and it is solved again, up to ``RETIME_ROUNDS`` times
    (task 1's cheapest-next plan: the first rounding did not fit, a later one did).  None where
    no relaxation finds a plan in time or none of the roundings fits."""
    held: dict[tuple[int, int], int] = {}
    for _ in range(RETIME_ROUNDS):
        relaxed = twin()
        if relaxed is None:
            return None
        relaxed.fix_discrete(*start, lengths=False)
        relaxed.relax_lengths()
        m = relaxed.model
        for (t, a), n in held.items():
            m.chgVarLb(relaxed.k[t][a], n)
        if not _solved(m, deadline, stop, "re-timing the start"):
            return None
        states, runs = relaxed.read_runs(up=INTEGRAL)
        real = relaxed.run_lengths()
        lengths, least = _lengths_within(task, comp, states, runs, real)
        if lengths is not None:
            return Start(states, [RunStep(t, a, U, lengths.get((t, a), k)) for t, a, U, k in runs]), m.getObjVal()
        held.update({r: n for r, n in least.items() if n > real[r] + INTEGRAL})
    log.info("re-timing the start: the rounded lengths do not fit the relaxed total")
    return None


def _solved(m: Model, deadline: float | None, stop: threading.Event, what: str) -> bool:
    """Solve a relaxed model by ``deadline``: whether it found a plan (else it says so in the log, for ``what``)."""
    if deadline is not None:
        m.setParam("limits/time", max(1.0, deadline - time.perf_counter()))
    if not optimize(m, stop):
        log.info("%s: stopped before it started", what)
        return False
    if m.getNSols() == 0:
        log.info("%s: the relaxed model has no plan (%s)", what, m.getStatus())
        return False
    return True


def _lengths_within(task: GroundTask, comp: Compression, states: np.ndarray, runs: list,
                    real: dict[tuple[int, int], float]) -> tuple[dict[tuple[int, int], int] | None,
                                                                 dict[tuple[int, int], int]]:
    """Whole run lengths within the relaxed lengths' total: each rounded down, but not below what its
    relaxed controls need, the steps left where the stage cost falls most (:func:`allocate_lengths`); None
    where those least lengths exceed the total.  Also the least lengths themselves, so that
    :func:`retimed` can hold the runs that need more than their relaxed length."""
    least, cost = {}, {}
    for t, a, U, _ in runs:
        if (t, a) not in real:
            continue
        act = task.actions[a]
        ratios = [u / hi if u > 0 else u / lo for u, lo, hi in zip(U, act.control_lower, act.control_upper)
                  if (u > 0 < hi) or (u < 0 > lo)]
        least[t, a] = max(1, math.floor(real[t, a] + INTEGRAL), *(math.ceil(r - INTEGRAL) for r in ratios))
        delta = states[t + 1] - states[t]
        cost[t, a] = float(np.sum((comp.stage_rows @ delta) ** 2)) if len(comp.stage_rows) else 0.0
    return allocate_lengths(least, cost, math.floor(sum(real[r] for r in least) + INTEGRAL)), least


def allocate_lengths(least: dict, cost: dict, total: int) -> dict | None:
    """The whole lengths ``k >= least`` summing to at most ``total`` with the least ``sum cost / k``;
    None where ``least`` alone exceeds the total.  Each cost falls less with each step more (convex),
    so giving the steps one by one where the next saves most is optimal."""
    k = dict(least)
    left = total - sum(k.values())
    if left < 0:
        return None
    heap = [(-cost[r] / (n * (n + 1)), r) for r, n in k.items() if cost[r] > 0]
    heapq.heapify(heap)
    for _ in range(left if heap else 0):
        _, r = heapq.heappop(heap)
        k[r] += 1
        heapq.heappush(heap, (-cost[r] / (k[r] * (k[r] + 1)), r))
    return k
