"""Compressed motion: a run of k repetitions of one motion funnel as one MICP level with a duration.

A ground action is *compressible* when repeating it k times is exactly one
step with k times its control box:

- its continuous effects ``x' = A x + B u`` compose (``A A = A``, ``A B = B``,
  see :func:`_composes`): a moving robot, or a robot with the box it carries;
  its controls have finite bounds;
- repeating it stays symbolically applicable (it deletes none of its
  positive preconditions unless it adds them back, adds none of its
  negative ones);
- its guards and action-conditioned constraints do not read the entries it
  changes, so they hold all along the run; those on its controls are affine
  or convex quadratic and are applied to the mean control ``U / k``
  (perspective form, exact for equal sub-steps);
- it has no action cost.

The problem must also be *compatible*: its ``always`` constraints on
entries such actions change are convex (one region each), so they hold on
the straight segment the equal sub-steps follow; its stage cost is a
homogeneous convex quadratic ``Q(delta)`` of the increments, whose least sum
over k sub-steps with total ``d`` is ``Q(d) / k`` (Jensen), the rotated cone
``c * k >= Q(d)``.

:func:`expand` turns a compressed solution back into unit steps (equal
sub-steps), so a plan reads and validates exactly as an uncompressed one.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from gtpmip.dsl.expr import Lowered
from gtpmip.hfg.ground import GroundAction, GroundConstraint, GroundTask
from gtpmip.hfg.intervals import IntervalForm
from gtpmip.solve.plan.validate import objective_value


@dataclass
class Compression:
    """Which actions may run for several unit steps in one level, and the stage cost's square rows."""

    compressible: np.ndarray  # bool per ground action
    stage_rows: np.ndarray  # (r, n): Q(delta) = sum_k (rows[k] @ delta)^2, no rows when there is no stage cost

    @property
    def any(self) -> bool:
        return bool(self.compressible.any())


def analyse(task: GroundTask) -> tuple[Compression | None, str]:
    """The compression of ``task``, or None with the reason it does not apply."""
    n = task.n_state
    rows, why = _stage_rows(task)
    if rows is None:
        return None, why
    stage_cols = {int(c) for c in np.flatnonzero(np.any(rows != 0, axis=0))}
    always_cols: set = set()
    union_cols: set = set()
    for union in task.always:
        reads = {int(c) for region in union for gc in region for c in gc.lowered.cols}
        (union_cols if len(union) > 1 else always_cols).update(reads)
    flags = np.array([_compressible(a, n, stage_cols, always_cols, union_cols) for a in task.actions], dtype=bool)
    if not flags.any():
        return None, "no action is a motion x' = A x + B u that composes over repeated steps"
    return Compression(flags, rows), ""


def _stage_rows(task: GroundTask) -> tuple[np.ndarray | None, str]:
    n = task.n_state
    st = task.stage_cost
    if st is None:
        return np.zeros((0, n)), ""
    form = IntervalForm.of(st)
    if (form.concave or form.norms or np.any(st.cols < n) or abs(form.c) > 1e-12 or np.any(np.abs(form.m) > 1e-12)
            or np.any(form.n)):
        return None, "the stage cost is not a convex quadratic form of the increments alone"
    rows = np.zeros((len(form.V), n))
    rows[:, st.cols - n] = form.V
    return rows, ""


def _compressible(a: GroundAction, n: int, stage_cols: set, always_cols: set, union_cols: set) -> bool:
    if a.cost is not None or not a.effects or a.n_controls == 0:
        return False
    if not (np.all(np.isfinite(a.control_lower)) and np.all(np.isfinite(a.control_upper))):
        return False
    pure = _composes(a, n)
    if pure is None:
        return False
    changed = {int(c) for c, _ in a.effects}
    # increments the stage cost reads, and entries an 'always' constraint reads, must move on a straight
    # segment from the run's start (pure entries); a union of regions is not convex along it
    if (stage_cols | always_cols) & changed - pure or union_cols & changed:
        return False
    if set(a.pre_pos) & (set(a.delete) - set(a.add)) or set(a.pre_neg) & set(a.add):
        return False
    for gc in a.guards:
        if not _guard_ok(gc.lowered, changed, n):
            return False
    for union in a.conditioned:
        for region in union:
            if any(c >= n or c in changed for gc in region for c in gc.lowered.cols):
                return False
    return True


def _composes(a: GroundAction, n: int) -> set | None:
    """The entries the action moves by a pure increment, if k repetitions compose to one with ``U = k u``.

    With the effects written ``x' = A x + B u`` (identity rows for entries the action leaves alone),
    k steps with controls ``u_j`` give ``A^k x + sum_j A^(k-j) B u_j``, which is one step with
    ``U = sum_j u_j`` exactly when ``A A = A`` and ``A B = B`` (e.g. a carried box: ``pose' = robot + v``
    beside ``robot' = robot + v``).  Pure entries (``x_i' = x_i + (B u)_i``) are the only ones whose
    increments the stage cost may read, since a carried box jumps to the robot on the first sub-step.
    """
    if any(not eff.is_affine or abs(eff.const) > 1e-12 for _, eff in a.effects):
        return None
    changed = [int(c) for c, _ in a.effects]
    idx = sorted(set(changed) | {int(c) for _, eff in a.effects for c in eff.cols if c < n})
    pos = {c: i for i, c in enumerate(idx)}
    A = np.eye(len(idx))
    B = np.zeros((len(idx), a.n_controls))
    for col, eff in a.effects:
        r = pos[int(col)]
        A[r] = 0.0
        for c, w in zip(eff.cols, eff.lin):
            if c < n:
                A[r, pos[int(c)]] += w
            else:
                B[r, int(c) - n] += w
    if not (np.allclose(A @ A, A, atol=1e-12) and np.allclose(A @ B, B, atol=1e-12)):
        return None
    return {c for c in changed if np.allclose(A[pos[c]], np.eye(len(idx))[pos[c]], atol=1e-12)}


def _guard_ok(low: Lowered, changed: set, n: int) -> bool:
    """A guard reads no moving entry, and one on controls reads controls only and has no cone term."""
    cols = set(int(c) for c in low.cols)
    if cols & changed:
        return False
    if any(c >= n for c in cols):
        return all(c >= n for c in cols) and not low.norms and not IntervalForm.of(low).concave
    return True


def is_control_guard(gc: GroundConstraint, n: int) -> bool:
    return bool(len(gc.lowered.cols)) and bool(np.all(gc.lowered.cols >= n))


def compressed_task(task: GroundTask, comp: Compression, K: int) -> GroundTask:
    """``task`` with every compressible action's control box scaled by ``K`` (runs of up to K steps).

    Its graph over-approximates what a plan of runs can reach: level s bounds the state after s
    runs of at most K unit steps each.  Guards on controls are dropped there (a relaxation, so sound):
    they bound the mean control, which the encoder enforces.  Every model over this graph has at
    most K unit steps in all, so the state bounds also get :func:`budget_bounds`.
    """
    n = task.n_state
    actions = []
    for a, flag in zip(task.actions, comp.compressible):
        if flag:
            a = dataclasses.replace(a, control_lower=a.control_lower * K, control_upper=a.control_upper * K,
                                    guards=[g for g in a.guards if not is_control_guard(g, n)])
        actions.append(a)
    lower, upper = budget_bounds(task, comp, K)
    return dataclasses.replace(task, actions=actions, state_lower=lower, state_upper=upper)


def budget_bounds(task: GroundTask, comp: Compression, K: int) -> tuple[np.ndarray, np.ndarray]:
    """The state bounds, tightened where K unit steps in all reach less far.

    Why: level s of the compressed graph allows s runs of K steps each, so a moving robot's bounds
    grow by K steps of motion per level: on 30 boxes of task 2, 121 levels took them to about
    +-90,000, and the encoder's big-M constants of the reach discs to 5e9 (its LP failed at 1e-8).
    An entry that only compressible actions change, each by a pure increment ``x_i' = x_i + (B u)_i``,
    moves by at most one increment per unit step, so within K steps it stays in
    ``x0_i + K [min(0, least increment), max(0, largest increment)]``, over the unit control boxes.
    Other entries (a box set down where the robot stands) keep their bounds, and the graph
    propagates them from the capped ones.
    """
    n = task.n_state
    lower, upper = task.state_lower.astype(float).copy(), task.state_upper.astype(float).copy()
    steps: dict[int, list[tuple[float, float]]] = {}
    capped = np.isfinite(task.init_state)
    for a, flag in zip(task.actions, comp.compressible):
        pure = _composes(a, n) if flag else None
        for col, eff in a.effects:
            col = int(col)
            if pure is None or col not in pure:
                capped[col] = False
                continue
            lo = hi = 0.0
            for c, w in zip(eff.cols, eff.lin):
                if c >= n:
                    ends = (w * a.control_lower[int(c) - n], w * a.control_upper[int(c) - n])
                    lo, hi = lo + min(ends), hi + max(ends)
            steps.setdefault(col, []).append((lo, hi))
    for col, incs in steps.items():
        if capped[col]:
            x0 = float(task.init_state[col])
            lower[col] = max(lower[col], x0 + K * min(0.0, min(lo for lo, _ in incs)))
            upper[col] = min(upper[col], x0 + K * max(0.0, max(hi for _, hi in incs)))
    return lower, upper


def expand(task: GroundTask, x0: np.ndarray, runs: list[tuple[int, int, np.ndarray, int]]):
    """Unit-step states and steps ``(t, a, u)`` from runs ``(level, a, U, k)`` (equal sub-steps U/k)."""
    states = [np.asarray(x0, dtype=float)]
    steps = []
    for _, a, U, k in sorted(runs, key=lambda r: r[0]):
        act = task.actions[a]
        u = np.asarray(U, dtype=float) / k
        for _ in range(k):
            x = states[-1]
            z = np.concatenate([x, u])
            nxt = x.copy()
            for col, eff in act.effects:
                nxt[col] = eff.value(z)
            steps.append((len(states) - 1, a, u))
            states.append(nxt)
    return np.array(states), steps


class RunStep(NamedTuple):
    """One level of a compressed plan: ``action`` at ``level``, its total control ``U`` over ``k`` unit steps
    (``k`` 1 for an action that does not compress)."""

    level: int
    action: int
    U: np.ndarray
    k: int


class Start(NamedTuple):
    """A plan of a compressed model, as the policy hands it from model to model (a MIP start): the state
    after each level (``states[0]`` the initial state) and the levels' runs."""

    states: np.ndarray
    runs: list[RunStep]


def runs_of(task: GroundTask, comp: Compression, x0: np.ndarray, steps: list[tuple[int, int, np.ndarray]]) -> Start:
    """A unit-step plan ``(t, a, u)`` as level states and runs ``(level, a, U, k)`` of a compressed model.

    Consecutive steps of one compressible action become one run (``U`` the sum of their controls);
    idle steps are dropped (they cost nothing where a compressed model is used).  The level states
    are re-simulated, so they follow the model's dynamics exactly.
    """
    merged: list[list] = []
    last_t = None
    for t, a, u in sorted(steps, key=lambda s: s[0]):
        u = np.asarray(u, dtype=float)
        if merged and comp.compressible[a] and merged[-1][0] == a and last_t == t - 1:
            merged[-1][1] = merged[-1][1] + u
            merged[-1][2] += 1
        else:
            merged.append([a, u.copy(), 1])
        last_t = t
    states = [np.asarray(x0, dtype=float)]
    for a, U, k in merged:
        x = states[-1]
        nxt = x.copy()
        z = np.concatenate([x, U])
        for col, eff in task.actions[a].effects:
            nxt[col] = eff.value(z)
        states.append(nxt)
    return Start(np.array(states), [RunStep(i, a, U, k) for i, (a, U, k) in enumerate(merged)])


def length(runs: list[tuple[int, int, np.ndarray, int]]) -> int:
    """The unit steps of a list of runs ``(level, a, U, k)``."""
    return sum(k for *_, k in runs)


def start_cost(task, start: Start) -> float:
    """The objective of a start (level states, runs) once expanded into unit steps."""
    states, runs = start
    return steps_cost(task, *expand(task, states[0], runs))


def steps_cost(task, states: np.ndarray, steps: list[tuple[int, int, np.ndarray]]) -> float:
    """The plan objective of unit-step states and steps ``(t, action index, u)``."""
    return objective_value(task, states, [(t, task.actions[a], u) for t, a, u in steps])
