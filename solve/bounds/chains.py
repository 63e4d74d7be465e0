"""What the path and order bounds share: convex sets of states a path must pass through (an action's
guards and regions, the goal), the least lengths of paths through chains of them (cvxpy, many
chains in one solve), and the least squared-step cost of a path of a given length."""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from gtpmip.hfg.ground import GroundAction, GroundTask
from gtpmip.hfg.intervals import IntervalForm
from gtpmip.hfg.landmarks import untouched_before

SLACK = 1e-3  # relative: below the bound by more than SCIP's tolerances can move a tangent optimum


def least_cost(length: float, moving: int) -> float:
    """``(1 - SLACK) length^2 / moving``: below the cost of every path of that length over that many
    moving steps (inf where there are none)."""
    return math.inf if moving <= 0 else (1.0 - SLACK) * length ** 2 / moving


@dataclass(frozen=True)
class ConvexSet:
    """A convex set of vectors ``z`` (``size`` entries, the state first): constraints and fixed entries."""

    size: int
    rows: tuple  # (Lowered, sense)
    fixed: tuple  # (column, value)
    bounds: tuple  # (column, lower, upper), finite ends only

    def key(self, reads: set[int]) -> tuple:
        """Equal keys, equal projections onto the columns ``reads`` (the motion's entries): the other
        columns are renamed in order of first use."""
        names: dict[int, object] = {c: ("s", c) for c in reads}
        names.update({c: ("f", v) for c, v in self.fixed})

        def name(c: int):
            return names.setdefault(int(c), ("o", len(names)))
        rows = tuple((sense, low.const, tuple(name(c) for c in low.cols), low.lin.tobytes(), low.quad.tobytes(),
                      tuple((w, A.tobytes(), b.tobytes()) for w, A, b in low.norms)) for low, sense in self.rows)
        bounds = tuple(sorted((name(c), lo, hi) for c, lo, hi in self.bounds if c in names))
        pinned = tuple((c, v) for c, v in self.fixed if c in reads)  # the motion's own fixed entries
        return rows, bounds, pinned


def still(act: GroundAction, reads: set[int]) -> int:
    """1 when ``act`` writes no entry of the motion (its step leaves ``y`` where it is)."""
    return int(not any(c in reads for c, _ in act.effects))


def pivot_of(task: GroundTask, marks: list[int]) -> tuple[int | None, list[int], list[int]]:
    """The goal atom that the most landmarks require and delete, those landmarks, and its adders."""
    best: tuple[int | None, list[int], list[int]] = (None, [], [])
    for f in (int(f) for f in task.goal_pos):
        group = [a for a in marks if task.pre_pos_mask[a, f] and task.del_mask[a, f]]
        adders = [int(b) for b in np.flatnonzero(task.add_mask[:, f] & ~task.pre_pos_mask[:, f])]
        if len(group) > len(best[1]) and adders:
            best = (f, group, adders)
    return best


def first_sets(task: GroundTask, a: int) -> list[ConvexSet]:
    """Where ``a`` may be taken the first time: its guards and conditioned regions, untouched entries fixed."""
    fixed = {c: float(task.init_state[c]) for c in untouched_before(task, a) if not np.isnan(task.init_state[c])}
    return action_sets(task, a, fixed)


def action_sets(task: GroundTask, a: int, fixed: dict[int, float]) -> list[ConvexSet]:
    """``a``'s sets over ``z = [x, u]``, one per choice of a region in each conditioned union."""
    act, n = task.actions[a], task.n_state
    bounds = [(c, _fin(task.state_lower[c]), _fin(task.state_upper[c])) for c in range(n) if c not in fixed]
    bounds += [(n + k, _fin(lo), _fin(hi)) for k, (lo, hi) in enumerate(zip(act.control_lower, act.control_upper))]
    bounds = tuple(b for b in bounds if b[1] is not None or b[2] is not None)
    guards = [(g.lowered, g.sense) for g in act.guards]
    return [ConvexSet(n + act.n_controls, tuple(guards + [(g.lowered, g.sense) for region in choice for g in region]),
                 tuple(sorted(fixed.items())), bounds)
            for choice in itertools.product(*act.conditioned)]


def goal_sets(task: GroundTask) -> list[ConvexSet]:
    """The final state's sets: goal constraints and one region of each ``final`` union."""
    n = task.n_state
    goal = [(g.lowered, g.sense) for g in task.goal_constraints]
    return [ConvexSet(n, tuple(goal + [(g.lowered, g.sense) for region in choice for g in region]), (), ())
            for choice in itertools.product(*task.final)]


def _fin(v) -> float | None:
    return float(v) if np.isfinite(v) else None


class Distances:
    """Least lengths ``sum ||S x_i - S x_{i+1}||`` of paths through a chain of sets, each chain solved once."""

    def __init__(self, S: np.ndarray, reads: set[int]):
        self.reads = reads
        self.chains = Chains(S[:, sorted(reads)], sorted(reads))
        self.known: dict[tuple, float] = {}

    def between(self, *choices: list[ConvexSet]) -> float:
        """The least length through one set of each list in turn (0 when a chain is empty)."""
        return min((self.chain(c) for c in itertools.product(*choices)), default=0.0)

    def chain(self, sets: tuple[ConvexSet, ...]) -> float:
        key = tuple(s.key(self.reads) for s in sets)
        if key not in self.known:
            # an empty set (a guard that cannot hold there) proves nothing here: the MICP decides
            v = self.chains.length(sets)
            self.known[key] = 0.0 if v == math.inf else v
        return self.known[key]


class Chains:
    """Least lengths ``sum ||S x_i - S x_{i+1}||`` through chains of sets, many chains in one solve.

    A chain's sets are renamed onto the motion's entries first, then the others in order of use, so
    chains through the reach discs of different boxes, or through one adder's set in different
    cells, have one shape: one compiled cvxpy problem solves a batch of them side by side (column k
    of each variable is chain k; the chains share nothing, so the least sum is each one's least),
    their fixed entries and bounds its parameters.  Unlike the path bound's distances, an empty
    chain (a set that cannot hold) is infinitely long: it is a transition no plan takes.
    """

    def __init__(self, S: np.ndarray, reads: list[int]):
        self.S, self.reads = S, reads
        self.compiled: dict[tuple, tuple] = {}

    def lengths(self, chains: list[tuple]) -> np.ndarray:
        """Each chain's least length (the chains of one shape): inf where it is empty, 0 where the
        solver gives no verdict (the weakest value: still a bound)."""
        return self._solve(chains, "length")

    def length(self, sets: tuple) -> float:
        return float(self.lengths([sets])[0])

    def misses(self, s: ConvexSet, sources: tuple, boxes: list[list[tuple[float, float]]]) -> np.ndarray:
        """For each box (a range per entry of ``sources``), the least total amount by which a point of
        ``s`` falls outside it: 0 where ``s`` meets the box (up to the solver's tolerance)."""
        extra = [tuple((c, lo, hi) for c, (lo, hi) in zip(sources, box)) for box in boxes]
        return self._solve([(dataclasses.replace(s, bounds=s.bounds + e),) for e in extra], "miss",
                           len(sources))

    def extent(self, s: ConvexSet, col: int) -> tuple[float, float]:
        """The least and the largest value of ``z[col]`` over ``s``."""
        return float(self._solve([(s,)], ("extent", col, 1.0))[0]), -float(self._solve([(s,)], ("extent", col, -1.0))[0])

    def _solve(self, chains: list[tuple], goal, elastic: int = 0) -> np.ndarray:
        col = goal[1] if isinstance(goal, tuple) else None
        canon = [[self._canonical(s, col) for s in sets] for sets in chains]
        shapes = tuple(shape for shape, _ in canon[0])
        key = (shapes, len(chains), goal if col is None else goal[0], elastic)
        if key not in self.compiled:
            self.compiled[key] = self._compile(shapes, chains[0], len(chains), goal, elastic)
        problem, params, zs = self.compiled[key]
        values = np.array([[v for _, vals in c for v in vals] for c in canon])  # chains x parameters
        for k, p in enumerate(params[:values.shape[1]]):
            p.value = values[:, k]
        if col is not None:
            params[-1].value = np.array([goal[2]])  # the extent's direction
        try:
            problem.solve(solver=cp.CLARABEL)
            status = problem.status
        except cp.error.SolverError:
            status = None
        if status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE) and len(chains) > 1:
            return np.concatenate([self._solve([c], goal, elastic) for c in chains])  # find the empty ones
        if status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
            return np.array([math.inf])
        if status != cp.OPTIMAL:  # an inaccurate optimum is no verdict either
            return np.full(len(chains), 0.0 if goal == "length" else -math.inf)  # no verdict
        if goal == "length":
            r = len(self.reads)
            legs = [np.linalg.norm(self.S @ (a.value[:r] - b.value[:r]), axis=0) for a, b in zip(zs, zs[1:])]
            return np.maximum(0.0, np.sum(legs, axis=0)) if legs else np.zeros(len(chains))
        if goal == "miss":
            return np.maximum(0.0, zs[-1].value.sum(axis=0))
        return np.array([float(problem.value)])

    def _canonical(self, s: ConvexSet, extra: int | None) -> tuple[tuple, list[float]]:
        """``s``'s shape (rows, fixed and bounded entries, renamed) and the numbers its parameters take."""
        names = {c: i for i, c in enumerate(self.reads)}

        def name(c) -> int:
            return names.setdefault(int(c), len(names))
        rows = tuple((sense, tuple(name(c) for c in low.cols), low.const, low.lin.tobytes(), low.quad.tobytes(),
                      tuple((w, A.tobytes(), b.tobytes()) for w, A, b in low.norms)) for low, sense in s.rows)
        fixed = tuple(name(c) for c, _ in s.fixed)
        if extra is not None:
            name(extra)
        bounds = [(names[c], lo, hi) for c, lo, hi in s.bounds if c in names]
        shape = (rows, fixed, tuple((c, lo is None, hi is None) for c, lo, hi in bounds), len(names),
                 None if extra is None else names[extra])
        values = [v for _, v in s.fixed] + [v for _, lo, hi in bounds for v in (lo, hi) if v is not None]
        return shape, values

    def _compile(self, shapes: tuple, sets: tuple, m: int, goal, elastic: int):
        """The batched problem; with ``elastic`` > 0 the last that many bounds of the one set may be
        missed by a slack per bound and column, whose sum is minimised (:meth:`misses`)."""
        r = len(self.reads)
        zs, cons, params = [], [], []
        for (rows, fixed, bounds, size, _), s in zip(shapes, sets):
            z = cp.Variable((size, m))
            zs.append(z)
            for c in fixed:
                params.append(cp.Parameter(m))
                cons.append(z[c] == params[-1])
            slack = cp.Variable((elastic, m), nonneg=True) if elastic else None
            for k, (c, no_lo, no_hi) in enumerate(bounds):
                give = slack[k - len(bounds) + elastic] if slack is not None and k >= len(bounds) - elastic else 0.0
                for missing, sign in ((no_lo, 1.0), (no_hi, -1.0)):
                    if not missing:
                        params.append(cp.Parameter(m))
                        cons.append(sign * (z[c] - params[-1]) + give >= 0)
            for (sense, cols, *_), (low, _) in zip(rows, s.rows):
                e = _batched(dataclasses.replace(low, cols=np.array(cols, dtype=np.int64)), z)
                if e is not None:
                    cons.append(e == 0 if sense == "==" else e <= 0)
        if goal == "length":
            legs = [cp.sum(cp.norm(self.S @ (a[:r] - b[:r]), 2, axis=0)) for a, b in zip(zs, zs[1:])]
            objective = cp.sum(legs) if legs else cp.Constant(0.0)
        elif goal == "miss":
            objective = cp.sum(slack)
            zs.append(slack)
        else:  # an extent: its direction is the last parameter (one compiled problem for both ends)
            params.append(cp.Parameter(1))
            objective = params[-1][0] * zs[0][shapes[0][4], 0]
        return cp.Problem(cp.Minimize(objective), cons), params, zs


def _batched(low, z):
    """``low`` over each column of ``z`` (a vector of values, one per chain of the batch), or None where
    it is not convex (left out: a relaxation)."""
    form = IntervalForm.of(low)
    if form.concave:
        return None
    v = z[low.cols]
    e = form.c + (form.n @ v if np.any(form.n) else 0.0)
    if len(form.m):
        e = e + cp.sum(cp.square(form.V @ v + form.m[:, None]), axis=0)
    for w, A, b in low.norms:
        e = e + w * cp.norm(A @ v + b[:, None], 2, axis=0)
    return e
