"""The continuous part of a plan with a fixed action sequence, as one convex program (cvxpy, CLARABEL).

Why: once the discrete choices are fixed (which action at which step, and
which region of every disjunction holds), what is left of the MICP is
convex, so its optimum is certain.  That gives an independent cross-check
of the MICP's continuous part (:func:`polish_plan` must agree with an
optimal MICP plan's objective), a way to re-optimise a plan found under a
time limit, and the inner solve of the brute-force reference in the tests.

The disjunctions of a fixed sequence, each identified by a key of
``choices``:

- ``("conditioned", t, k)``: which region of the k-th conditioned union of
  the action taken in step ``t`` holds (region index);
- ``("always", t, k)``: which region of the k-th ``always`` union holds at
  level ``t``;  ``("final", k)``: the same for the k-th ``final`` union;
- ``("separation", s, i, j)``: for objects ``i < j`` of the s-th separation,
  ``(dim, sign)``: ``sign * (p_i[dim] - p_j[dim]) >= d``.

Unions of a single region are imposed directly and have no key.  Keys not
given in ``choices`` are enumerated by a small branch and bound: a node
solves the program with the disjunctions chosen so far and the others
dropped (a relaxation, so a lower bound), and is cut when infeasible or no
better than the best complete choice found.
"""

from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import numpy as np

from dsl.errors import DslError, NonConvexError
from dsl.expr import Lowered
from dsl.ir import ProblemIR
from hfg.ground import GroundConstraint, GroundTask, ground
from hfg.intervals import IntervalForm

from .plan import Plan
from .validate import objective_value, read_steps, simulate, union_violation

log = logging.getLogger(__name__)

Choices = dict[tuple, Any]


class PolishError(DslError):
    """The convex program could not be solved: unbounded below, or a solver failure."""


@dataclass
class PolishResult:
    """``status`` is ``'optimal'`` or ``'infeasible'`` (``'cutoff'`` when a cutoff was given and no
    choice beats it).  ``states`` is (T+1, n), re-simulated from the controls so that the dynamics
    hold exactly; ``objective`` is evaluated on that trajectory; ``controls`` maps a step to its ``u``."""

    status: str
    objective: float | None = None
    states: np.ndarray | None = None
    controls: dict[int, np.ndarray] = field(default_factory=dict)
    choices: Choices = field(default_factory=dict)

    def steps(self, sequence: list[tuple[int, int]]) -> list[tuple[int, int, np.ndarray]]:
        """``(t, action index, u)`` triples, as :func:`solve.plan.build_plan` takes them."""
        return [(t, a, self.controls[t]) for t, a in sequence]


def disjunctions(task: GroundTask, horizon: int, sequence: list[tuple[int, int]]) -> dict[tuple, list]:
    """Every disjunction of the fixed sequence: key -> its options (see the module docstring)."""
    out: dict[tuple, list] = {}
    for t, a in sequence:
        for k, union in enumerate(task.actions[a].conditioned):
            if len(union) > 1:
                out[("conditioned", t, k)] = list(range(len(union)))
    for k, union in enumerate(task.always):
        if len(union) > 1:
            for t in range(horizon + 1):
                out[("always", t, k)] = list(range(len(union)))
    for k, union in enumerate(task.final):
        if len(union) > 1:
            out[("final", k)] = list(range(len(union)))
    for s, (cols, _) in enumerate(task.separations):
        options = [(dim, sign) for dim in range(cols.shape[1]) for sign in (1, -1)]
        for i, j in itertools.combinations(range(len(cols)), 2):
            out[("separation", s, i, j)] = options
    return out


def polish(task: GroundTask, horizon: int, sequence: list[tuple[int, int]], choices: Choices | None = None,
           cutoff: float | None = None) -> PolishResult:
    """Optimise states and controls for ``sequence`` ((t, ground action index); other steps idle).

    ``choices`` fixes disjunctions (the rest are enumerated, all of them when None); with
    ``cutoff``, only solutions with an objective below it are sought (status ``'cutoff'`` otherwise).
    """
    _check_sequence(task, horizon, sequence)
    program = _Program(task, horizon, sequence)
    options = disjunctions(task, horizon, sequence)
    fixed = dict(choices or {})
    unknown = [k for k in fixed if k not in options]
    if unknown:
        raise DslError(f"polish: no disjunction {unknown[0]} in this sequence (known: {sorted(options)[:5]}...)")
    free = [k for k in options if k not in fixed]
    best: list[PolishResult] = []
    bound = np.inf if cutoff is None else cutoff

    def branch(depth: int, chosen: Choices) -> None:
        nonlocal bound
        res = program.solve(chosen)
        if res.status != "optimal" or res.objective >= bound - 1e-9 * max(1.0, abs(bound)):
            return
        if depth == len(free):
            best[:] = [res]
            bound = res.objective
            return
        for option in options[free[depth]]:
            branch(depth + 1, {**chosen, free[depth]: option})

    branch(0, fixed)
    if best:
        log.debug("polish: objective %.6g after %d solves", best[0].objective, program.solves)
        return best[0]
    return PolishResult("infeasible" if cutoff is None else "cutoff")


def polish_plan(problem_or_task: ProblemIR | GroundTask, plan: Plan | dict) -> PolishResult:
    """Re-optimise a plan's continuous part with its own action sequence and region choices.

    The choice of each disjunction is the one the plan's re-executed values satisfy best, so at an
    optimal MICP plan the result's objective equals the plan's (within solver tolerances).
    """
    task = problem_or_task if isinstance(problem_or_task, GroundTask) else ground(problem_or_task)
    read, errors = read_steps(task, plan)
    if read is None:
        raise DslError("polish_plan: the plan cannot be read: " + "; ".join(errors))
    known = ~np.isnan(task.init_state)
    steps = [(s.t, s.action, s.u) for s in read.steps]
    states = simulate(np.where(known, task.init_state, read.initial), read.horizon, steps)
    sequence = [(s.t, s.action.index) for s in read.steps]
    return polish(task, read.horizon, sequence, infer_choices(task, states, steps))


def infer_choices(task: GroundTask, states: np.ndarray, steps) -> Choices:
    """The disjunct each disjunction's values satisfy best, for a trajectory and its (t, action, u) steps."""
    choices: Choices = {}
    for t, a, u in steps:
        z = np.concatenate([states[t], u])
        for k, union in enumerate(a.conditioned):
            if len(union) > 1:
                choices[("conditioned", t, k)] = union_violation(union, z)[1]
    for k, union in enumerate(task.always):
        if len(union) > 1:
            for t, x in enumerate(states):
                choices[("always", t, k)] = union_violation(union, x)[1]
    x = states[-1]
    for k, union in enumerate(task.final):
        if len(union) > 1:
            choices[("final", k)] = union_violation(union, x)[1]
    for s, (cols, _) in enumerate(task.separations):
        for i, j in itertools.combinations(range(len(cols)), 2):
            diff = x[cols[i]] - x[cols[j]]
            dim = int(np.argmax(np.abs(diff)))
            choices[("separation", s, i, j)] = (dim, 1 if diff[dim] >= 0 else -1)
    return choices


def _check_sequence(task: GroundTask, horizon: int, sequence: list[tuple[int, int]]) -> None:
    ts = [t for t, _ in sequence]
    if ts != sorted(set(ts)) or any(not 0 <= t < horizon for t in ts):
        raise DslError(f"polish: the steps {ts} must be distinct, sorted and within [0, {horizon})")
    bad = [a for _, a in sequence if not 0 <= a < len(task.actions)]
    if bad:
        raise DslError(f"polish: no ground action with index {bad[0]}")


# --------------------------------------------------------------------------- the convex program


def _cvx(low: Lowered, z: cp.Expression) -> cp.Expression:
    """A lowered expression over the cvxpy vector ``z``: quadratics as sums of squares, norms as cones."""
    if len(low.cols) == 0:
        return cp.Constant(low.const)
    x = z[low.cols]
    form = IntervalForm.of(low)
    if form.concave:
        raise NonConvexError("polish: an expression's quadratic part is not positive semidefinite")
    e = form.c + form.n @ x
    if len(form.m):
        e = e + cp.sum_squares(form.V @ x + form.m)
    for w, A, c in low.norms:
        e = e + w * cp.norm(A @ x + c, 2)
    return e


def _con(c: GroundConstraint, z: cp.Expression) -> cp.Constraint:
    e = _cvx(c.lowered, z)
    return e <= 0 if c.sense == "<=" else e == 0


class _Program:
    """The fixed part of the convex program of one sequence; :meth:`solve` adds the chosen disjuncts."""

    def __init__(self, task: GroundTask, horizon: int, sequence: list[tuple[int, int]]):
        self.task, self.horizon, self.sequence = task, horizon, sequence
        self.solves = 0
        n, T = task.n_state, horizon
        X = cp.Variable((T + 1, n)) if n else None
        self.X = X
        self.U: dict[int, cp.Variable] = {}
        self.z: dict[int, cp.Expression] = {}
        cons: list[cp.Constraint] = []
        known = np.flatnonzero(~np.isnan(task.init_state))
        if n and len(known):
            cons.append(X[0, known] == task.init_state[known])
        for bound, sense in ((task.state_lower, 1), (task.state_upper, -1)):
            cols = np.flatnonzero(np.isfinite(bound))
            if n and len(cols):
                cons.append(sense * (X[:, cols] - bound[cols]) >= 0)
        objective: cp.Expression = cp.Constant(0.0)
        acts = dict(sequence)
        for t in range(T):
            if t not in acts:
                if n:
                    cons.append(X[t + 1] == X[t])
                continue
            a = task.actions[acts[t]]
            if a.n_controls:
                U = cp.Variable(a.n_controls)
                self.U[t] = U
                z = cp.hstack([X[t], U]) if n else U
                for bound, sense in ((a.control_lower, 1), (a.control_upper, -1)):
                    cols = np.flatnonzero(np.isfinite(bound))
                    if len(cols):
                        cons.append(sense * (U[cols] - bound[cols]) >= 0)
            else:
                z = self.x(t)
            self.z[t] = z
            cons.extend(_con(g, z) for g in a.guards)
            for union in a.conditioned:
                if len(union) == 1:
                    cons.extend(_con(c, z) for c in union[0])
            set_cols = [col for col, _ in a.effects]
            for col, eff in a.effects:
                cons.append(X[t + 1, col] == _cvx(eff, z))
            frame = np.setdiff1d(np.arange(n), set_cols)
            if len(frame):
                cons.append(X[t + 1, frame] == X[t, frame])
            if a.cost is not None:
                objective = objective + _cvx(a.cost, z)
            if task.count_actions:
                objective = objective + 1.0
        for union in task.always:
            if len(union) == 1:
                cons.extend(_con(c, self.x(t)) for t in range(T + 1) for c in union[0])
        for union in task.final:
            if len(union) == 1:
                cons.extend(_con(c, self.x(T)) for c in union[0])
        cons.extend(_con(c, self.x(T)) for c in task.goal_constraints)
        if task.stage_cost is not None and n:
            for t in range(T):
                objective = objective + _cvx(task.stage_cost, cp.hstack([X[t], X[t + 1] - X[t]]))
        self.base = cons
        self.objective = cp.Minimize(objective)

    def x(self, t: int) -> cp.Expression | None:
        """The state at level ``t`` (None for a problem without continuous state)."""
        return self.X[t] if self.X is not None else None

    def disjunct(self, key: tuple, option: Any) -> list[cp.Constraint]:
        """The constraints that make ``option`` of the disjunction ``key`` hold."""
        task, X = self.task, self.X
        kind = key[0]
        if kind == "conditioned":
            _, t, k = key
            return [_con(c, self.z[t]) for c in task.actions[dict(self.sequence)[t]].conditioned[k][option]]
        if kind == "always":
            _, t, k = key
            return [_con(c, self.x(t)) for c in task.always[k][option]]
        if kind == "final":
            return [_con(c, self.x(self.horizon)) for c in task.final[key[1]][option]]
        _, s, i, j = key
        cols, dist = task.separations[s]
        dim, sign = option
        return [sign * (X[self.horizon, cols[i][dim]] - X[self.horizon, cols[j][dim]]) >= dist]

    def solve(self, chosen: Choices) -> PolishResult:
        """Solve with the disjuncts ``chosen`` imposed and every other disjunction dropped."""
        task, T = self.task, self.horizon
        extra = [c for key, option in chosen.items() for c in self.disjunct(key, option)]
        problem = cp.Problem(self.objective, self.base + extra)
        self.solves += 1
        try:
            problem.solve(solver=cp.CLARABEL)
        except cp.error.SolverError as err:
            raise PolishError(f"polish: CLARABEL failed on {task.problem.name}: {err}") from err
        if problem.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
            return PolishResult("infeasible", choices=dict(chosen))
        if problem.status in (cp.UNBOUNDED, cp.UNBOUNDED_INACCURATE):
            raise PolishError(f"polish: the objective of {task.problem.name} is unbounded below "
                              f"for the sequence {self.sequence}")
        if problem.status == cp.OPTIMAL_INACCURATE:
            log.warning("polish: CLARABEL reports an inaccurate optimum for %s", task.problem.name)
        elif problem.status != cp.OPTIMAL:
            raise PolishError(f"polish: CLARABEL ended with status '{problem.status}' on {task.problem.name}")
        controls = {t: np.zeros(0) for t, _ in self.sequence}
        controls.update({t: np.asarray(U.value, dtype=float).ravel() for t, U in self.U.items()})
        known = ~np.isnan(task.init_state)
        x0 = np.where(known, task.init_state, self.X.value[0]) if self.X is not None else np.zeros(0)
        steps = [(t, task.actions[a], controls[t]) for t, a in self.sequence]
        states = simulate(x0, T, steps)
        return PolishResult("optimal", objective_value(task, states, steps), states, controls, dict(chosen))
