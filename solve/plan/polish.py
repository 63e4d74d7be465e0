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
import warnings
from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from gtpmip.dsl.errors import DslError, NonConvexError
from gtpmip.dsl.expr import Lowered
from gtpmip.dsl.ir import ProblemIR
from gtpmip.hfg.ground import GroundTask, ground
from gtpmip.hfg.intervals import IntervalForm
from gtpmip.logs import logger

from .plan import Plan
from .validate import objective_value, read_steps, simulate, union_violation

log = logger(__name__)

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
        """``(t, action index, u)`` triples, as :func:`gtpmip.solve.plan.plan.build_plan` takes them."""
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
        if res.status != "optimal":
            return
        if np.isfinite(bound) and res.objective >= bound - 1e-9 * max(1.0, abs(bound)):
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


@dataclass
class _Map:
    """A linear map of ``w`` that reads a few of its entries: ``w -> M @ w[cols]``.

    Why not matrices over all of ``w``: at 30 boxes and 381 steps ``w`` has 24,600 entries and the
    program about as many rows, so dense rows made one cross-check take 34 s (3 s now); scipy's
    sparse matrices, made row by row, slowed the brute-force reference's thousands of small programs
    by 1.7x instead.  Small dense blocks over their own columns cost neither; :func:`_stack`
    assembles them into one sparse matrix per use.  ``cols`` may repeat (the entries add up).
    """

    cols: np.ndarray
    M: np.ndarray  # (rows, len(cols))

    def __neg__(self) -> "_Map":
        return _Map(self.cols, -self.M)

    def __sub__(self, other: "_Map") -> "_Map":
        return _Map(np.concatenate([self.cols, other.cols]), np.hstack([self.M, -other.M]))

    def rows(self, idx) -> "_Map":
        return _Map(self.cols, self.M[idx])

    def after(self, A: np.ndarray) -> "_Map":
        """``A`` applied to this map's value: ``w -> A @ M @ w[cols]``."""
        A = np.asarray(A, dtype=float)
        return _Map(self.cols, (A.reshape(1, -1) if A.ndim == 1 else A) @ self.M)


def _stack(maps: list[_Map], size: int) -> sp.csr_matrix:
    """The maps' rows one below the other, as one sparse matrix over the whole of ``w``."""
    heights = [m.M.shape[0] for m in maps]
    starts = np.cumsum([0] + heights[:-1])
    rows = np.concatenate([np.repeat(np.arange(h) + s, len(m.cols)) for m, h, s in zip(maps, heights, starts)]
                          or [np.zeros(0, int)])
    cols = np.concatenate([np.tile(m.cols, h) for m, h in zip(maps, heights)] or [np.zeros(0, int)])
    data = np.concatenate([m.M.ravel() for m in maps] or [np.zeros(0)])
    kept = data != 0  # a selection's identity block is mostly zeros: cvxpy would carry them (30 boxes: 3M)
    return sp.csr_matrix((data[kept], (rows[kept], cols[kept])), shape=(sum(heights), size))


@dataclass
class _Convex:
    """A convex function of the stacked variable vector ``w``:
    ``sum_squares(V @ w + m) + lin @ w + c + sum(weight * ||A @ w + b||)``, with ``V``, ``lin`` (one
    row per map) and each ``A`` as :class:`_Map` s."""

    V: list[_Map]
    m: np.ndarray
    lin: list[_Map]
    c: float
    norms: list[tuple[float, _Map, np.ndarray]]

    @property
    def is_affine(self) -> bool:
        return not len(self.m) and not self.norms

    def expr(self, w: cp.Variable) -> cp.Expression:
        size = w.shape[0]
        e = self.c + cp.sum(_stack([_sum(self.lin)], size) @ w) if self.lin else cp.Constant(self.c)
        if len(self.m):
            e = e + cp.sum_squares(_stack(self.V, size) @ w + self.m)
        for weight, A, b in self.norms:
            e = e + weight * cp.norm(_stack([A], size) @ w + b, 2)
        return e

    @staticmethod
    def total(parts: list["_Convex"]) -> "_Convex":
        """The sum of several functions, its squares stacked into one block."""
        m = np.concatenate([p.m for p in parts]) if parts else np.zeros(0)
        return _Convex([v for p in parts for v in p.V], m, [r for p in parts for r in p.lin],
                       sum(p.c for p in parts), [n for p in parts for n in p.norms])


@dataclass
class _Block:
    """Constraints on ``w``: affine rows ``A @ w == b`` and ``A @ w <= b`` (maps ``A`` of one or more
    rows, each with its vector ``b``), and convex ``f(w) <= 0``."""

    eq: list[tuple[_Map, np.ndarray]] = field(default_factory=list)
    le: list[tuple[_Map, np.ndarray]] = field(default_factory=list)
    cones: list[_Convex] = field(default_factory=list)

    def add(self, sense: str, f: _Convex) -> None:
        if f.is_affine:
            (self.eq if sense == "==" else self.le).append((_sum(f.lin), np.array([-f.c])))
        elif sense == "<=":
            self.cones.append(f)
        else:
            raise NonConvexError("polish: an equality constraint that is not affine")

    def constraints(self, w: cp.Variable) -> list[cp.Constraint]:
        out: list[cp.Constraint] = []
        for rows, make in ((self.eq, lambda A, b: A @ w == b), (self.le, lambda A, b: A @ w <= b)):
            rows = [(A, b) for A, b in rows if len(b)]
            if rows:
                out.append(make(_stack([A for A, _ in rows], w.shape[0]), np.concatenate([b for _, b in rows])))
        out.extend(f.expr(w) <= 0 for f in self.cones)
        return out


def _sum(rows: list[_Map]) -> _Map:
    """One row: the sum of single-row maps."""
    return _Map(np.concatenate([r.cols for r in rows]), np.hstack([r.M for r in rows]))


def _select(idx) -> _Map:
    """The entries ``idx`` of ``w``, one per row (a dense identity: for a level's few entries)."""
    idx = np.asarray(idx, dtype=np.int64)
    return _Map(idx, np.eye(len(idx)))


class _Program:
    """The convex program of one sequence over the stacked vector ``w = [x_0, ..., x_T, u of each step]``.

    Every lowered expression becomes a linear map of ``w`` (through a *frame*: the matrix giving
    the vector the expression is written over, ``z_t = [x_t, u_t]``, ``x_t``, or ``[x_t, delta_t]``),
    so cvxpy sees a few big matrix atoms instead of hundreds of small ones: compiling is then
    fast enough for the brute-force reference, which polishes thousands of sequences.
    :meth:`solve` adds the chosen disjuncts to the fixed part.
    """

    def __init__(self, task: GroundTask, horizon: int, sequence: list[tuple[int, int]]):
        self.task, self.horizon, self.sequence = task, horizon, sequence
        self.acts = dict(sequence)
        self.solves = 0
        n, T = task.n_state, horizon
        offset = (T + 1) * n
        self.u_at: dict[int, np.ndarray] = {}
        for t, a in sequence:
            k = task.actions[a].n_controls
            self.u_at[t] = np.arange(offset, offset + k)
            offset += k
        self.size = max(offset, 1)  # one unused entry keeps w non-empty for a purely symbolic task
        self._forms: dict[int, IntervalForm] = {}
        base = _Block()
        known = np.flatnonzero(~np.isnan(task.init_state))
        base.eq.append((_select(known), task.init_state[known]))
        low, up = np.flatnonzero(np.isfinite(task.state_lower)), np.flatnonzero(np.isfinite(task.state_upper))
        for t in range(T + 1):
            base.le.append((-_select(t * n + low), -task.state_lower[low]))
            base.le.append((_select(t * n + up), task.state_upper[up]))
        parts: list[_Convex] = []
        for t in range(T):
            a = task.actions[self.acts[t]] if t in self.acts else None
            set_cols = {col for col, _ in a.effects} if a is not None else set()
            kept = np.array([i for i in range(n) if i not in set_cols], dtype=np.int64)
            base.eq.append((_select((t + 1) * n + kept) - _select(t * n + kept), np.zeros(len(kept))))
            if a is None:
                continue
            z = self.frame_z(t)
            lo, hi = np.asarray(a.control_lower, float), np.asarray(a.control_upper, float)
            base.le.append((-_select(self.u_at[t][np.isfinite(lo)]), -lo[np.isfinite(lo)]))
            base.le.append((_select(self.u_at[t][np.isfinite(hi)]), hi[np.isfinite(hi)]))
            for g in a.guards:
                base.add(g.sense, self.form(g.lowered, z))
            for union in a.conditioned:
                if len(union) == 1:
                    for c in union[0]:
                        base.add(c.sense, self.form(c.lowered, z))
            for col, eff in a.effects:
                f = self.form(eff, z)
                base.eq.append((_select([(t + 1) * n + col]) - _sum(f.lin), np.array([f.c])))
            if a.cost is not None:
                parts.append(self.form(a.cost, z))
        for union in task.always:
            if len(union) == 1:
                for t in range(T + 1):
                    for c in union[0]:
                        base.add(c.sense, self.form(c.lowered, self.frame_x(t)))
        for union in task.final:
            if len(union) == 1:
                for c in union[0]:
                    base.add(c.sense, self.form(c.lowered, self.frame_x(T)))
        for c in task.goal_constraints:
            base.add(c.sense, self.form(c.lowered, self.frame_x(T)))
        if task.stage_cost is not None:
            for t in range(T):
                x, dx = self.frame_x(t), self.frame_x(t + 1) - self.frame_x(t)
                stage = _Map(dx.cols, np.vstack([np.hstack([np.zeros_like(x.M), x.M]), dx.M]))
                parts.append(self.form(task.stage_cost, stage))  # over [x_t, x_t+1 - x_t]
        objective = _Convex.total(parts)
        if task.count_actions:
            objective.c += len(sequence)
        self.w = cp.Variable(self.size)
        self.base = base.constraints(self.w)
        self.objective = cp.Minimize(objective.expr(self.w))

    # ---- frames: maps of w onto the vector an expression is written over
    def frame_x(self, t: int) -> _Map:
        n = self.task.n_state
        return _select(t * n + np.arange(n))

    def frame_z(self, t: int) -> _Map:
        n = self.task.n_state
        return _select(np.concatenate([t * n + np.arange(n), self.u_at[t]]))

    def form(self, low: Lowered, frame: _Map) -> _Convex:
        """``low`` (over the frame's vector) as a function of ``w``, quadratics split into squares."""
        f = self._forms.get(id(low))
        if f is None:
            f = self._forms[id(low)] = IntervalForm.of(low)
        if f.concave:
            raise NonConvexError("polish: an expression's quadratic part is not positive semidefinite")
        Fc = frame.rows(low.cols)
        return _Convex([Fc.after(f.V)], f.m, [Fc.after(f.n)], float(f.c), [(w, Fc.after(A), c) for w, A, c in low.norms])

    # ---- disjuncts and solving
    def disjunct(self, key: tuple, option: Any) -> _Block:
        """The constraints that make ``option`` of the disjunction ``key`` hold."""
        task, T, block = self.task, self.horizon, _Block()
        kind = key[0]
        if kind == "separation":
            _, s, i, j = key
            cols, dist = task.separations[s]
            dim, sign = option
            n = task.n_state
            pair = np.array([T * n + cols[i][dim], T * n + cols[j][dim]])
            block.le.append((_Map(pair, np.array([[-sign, sign]], dtype=float)), np.array([-float(dist)])))
            return block
        if kind == "conditioned":
            _, t, k = key
            region, frame = task.actions[self.acts[t]].conditioned[k][option], self.frame_z(t)
        elif kind == "always":
            _, t, k = key
            region, frame = task.always[k][option], self.frame_x(t)
        else:
            region, frame = task.final[key[1]][option], self.frame_x(T)
        for c in region:
            block.add(c.sense, self.form(c.lowered, frame))
        return block

    def solve(self, chosen: Choices) -> PolishResult:
        """Solve with the disjuncts ``chosen`` imposed and every other disjunction dropped."""
        task, T, n = self.task, self.horizon, self.task.n_state
        extra = _Block()
        for key, option in chosen.items():
            d = self.disjunct(key, option)
            extra.eq += d.eq
            extra.le += d.le
            extra.cones += d.cones
        problem = cp.Problem(self.objective, self.base + extra.constraints(self.w))
        self.solves += 1
        try:
            with warnings.catch_warnings():  # cvxpy's advice to try another solver: the status is handled below
                warnings.filterwarnings("ignore", "Solution may be inaccurate", UserWarning)
                problem.solve(solver=cp.CLARABEL)
        except cp.error.SolverError as err:
            raise PolishError(f"polish: CLARABEL failed on {task.problem.name}: {err}") from err
        if problem.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
            return PolishResult("infeasible", choices=dict(chosen))
        if problem.status in (cp.UNBOUNDED, cp.UNBOUNDED_INACCURATE):
            raise PolishError(f"polish: the objective of {task.problem.name} is unbounded below "
                              f"for the sequence {self.sequence}")
        if problem.status == cp.OPTIMAL_INACCURATE:
            log.warning("polish: CLARABEL's optimum for %s is inaccurate (%.8g; the program has little or no "
                        "interior, e.g. runs at full speed); a plan made from it is validated before use",
                        task.problem.name, problem.value)
        elif problem.status != cp.OPTIMAL:
            raise PolishError(f"polish: CLARABEL ended with status '{problem.status}' on {task.problem.name}")
        # no value where no term reads w (a purely symbolic task): any value is then optimal
        w = np.zeros(self.size) if self.w.value is None else np.asarray(self.w.value, dtype=float)
        controls = {t: w[idx] for t, idx in self.u_at.items()}
        known = ~np.isnan(task.init_state)
        x0 = np.where(known, task.init_state, w[:n])
        steps = [(t, task.actions[a], controls[t]) for t, a in self.sequence]
        states = simulate(x0, T, steps)
        return PolishResult("optimal", objective_value(task, states, steps), states, controls, dict(chosen))
