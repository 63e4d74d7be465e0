"""A lower bound on the objective from where the moving part must go (issue 5's "real bounds").

The full model's relaxation proves almost nothing on a free order (bound 0 at six boxes): a
fractional pick of every box can be taken from wherever the robot stands.  This bound comes from
the task's structure instead; the solver lifts a plan's bound to it (as a constraint of the MICP
it slowed SCIP down where it is close to the optimum, see :func:`gtpmip.solve.policy.free_order.with_floor`).

When the stage cost is ``||S delta||^2`` (the rows of :class:`~gtpmip.solve.model.compress.Compression`) and
nothing else costs, a plan of horizon T whose path ``y_t = S x_t`` has length ``D`` and changes in
at most ``T_m`` steps costs at least ``D^2 / T_m`` (Cauchy-Schwarz: equal steps along the path).
``D`` is bounded below by legs between sets the path meets in order:

- it starts at ``S x_0`` and ends in the goal's set ``G``;
- every action landmark ``a`` (:func:`gtpmip.hfg.landmarks.action_landmarks`) is taken, and when it is
  first taken the entries of :func:`~gtpmip.hfg.landmarks.untouched_before` still hold their initial
  values, so ``y`` lies in ``P(a)``, the projection of ``a``'s guards with those values (the reach
  disc around a box's initial position);
- a *pivot* atom ``f`` that a group A of those landmarks all require and delete, that the goal
  needs, and that only the actions B make true (they add it without requiring it): after the
  first time of each landmark of A, some action of B is taken before the next one of A and before
  the end, so ``y`` lies in ``Q``, the union of B's sets (guards and conditioned regions: within
  reach of the letter).

With A ordered by first times ``a_1, ..., a_n``, the path runs through
``y_0, P(a_1), Q, P(a_2), Q, ..., P(a_n), Q, G`` in that order.  Its length is at least
``d(y_0 -> P(a_1) -> Q) + sum_{1<k<n} 2 d(P(a_k), Q) + d(Q, P(a_n)) + d(P(a_n) -> Q -> G)``, where
``d(A -> B -> C)`` is the shortest path through one point of each set in turn; the least over the
first and the last landmark (two distinct ones) is a bound for every order.  Those 2n steps do
not move ``y`` when A and B write no entry that S reads, so ``T_m = T - 2n``.  Without a pivot,
``D >= max_a d(y_0 -> P(a) -> G)``; with no landmark, ``D >= d(y_0, G)``.  Each chain is a small
convex program (cvxpy); chains through the same sets (every box's place onto one segment of the
letter has the same projection) are solved once.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gtpmip.hfg.ground import GroundTask
from gtpmip.hfg.landmarks import action_landmarks
from gtpmip.logs import logger
from gtpmip.solve.model.compress import Compression

from .chains import ConvexSet, Distances, action_sets, first_sets, goal_sets, least_cost, pivot_of, still

if TYPE_CHECKING:
    from .order_bound import OrderBound

log = logger(__name__)



@dataclass
class PathBound:
    """A path of at least ``length`` over at most ``moving_steps`` steps, and how it was found."""

    length: float
    moving_steps: int
    pivot: str | None  # the pivot atom's name, if one was used
    landmarks: int  # visited landmarks (the pivot's group, or all of them)
    seconds: float
    horizon: int
    all_still: bool  # no non-motion action moves y: a plan with L of them moves in at most T - L steps
    orders: OrderBound | None = None  # the bound over orders with the objects apart, when it was found

    @property
    def floor(self) -> float:
        """The bound on every plan: ``(1 - SLACK) * length^2 / moving_steps``, or the order bound's
        least over every number of non-motion actions where that is larger."""
        return max(self._over(self.moving_steps), self.floor_with(0) if self._ordered else -math.inf)

    def floor_with(self, still: int) -> float:
        """The bound over plans with at least ``still`` non-motion actions, each a step that leaves
        ``y`` where it is: the path's over ``T - still`` steps; with the order bound, the least over
        each number ``L >= still`` of the larger of the two at L (neither grows with L alone)."""
        if not self._ordered:
            return self._over(self.horizon - still)
        return min((max(self._over(self.horizon - L), self.orders.floor_at(L, self.horizon))
                    for L in range(max(still, 0), self.horizon + 1)), default=math.inf)

    @property
    def name(self) -> str:
        """What :meth:`floor_with` takes: ``path bound``, or ``path and order bounds``."""
        return "path and order bounds" if self._ordered else "path bound"

    @property
    def _ordered(self) -> bool:
        return self.orders is not None and self.all_still

    def _over(self, moving: int) -> float:
        return least_cost(self.length, moving)

    def as_dict(self) -> dict:
        orders = None if self.orders is None else {
            **self.orders.as_dict(), "floor": min(self.orders.floor_at(L, self.horizon) for L in range(self.horizon + 1))}
        return {"floor": self.floor, "path_floor": self._over(self.moving_steps), "length": self.length,
                "moving_steps": self.moving_steps, "pivot": self.pivot, "landmarks": self.landmarks,
                "seconds": self.seconds, "orders": orders}


def path_bound(task: GroundTask, comp: Compression | None, T: int) -> PathBound | None:
    """The bound at unit horizon ``T``, or None where the objective is not a motion's squared steps."""
    if comp is None or not len(comp.stage_rows) or task.count_actions or any(a.cost is not None for a in task.actions):
        return None
    t0 = time.perf_counter()
    S = comp.stage_rows
    reads = {int(c) for c in np.flatnonzero(np.any(S != 0, axis=0))}
    n = task.n_state
    dist = Distances(S, reads)
    start = ConvexSet(n, (), tuple((c, float(task.init_state[c])) for c in range(n) if not np.isnan(task.init_state[c])),
                 ())
    goal = goal_sets(task)
    marks = action_landmarks(task)
    firsts = {a: first_sets(task, a) for a in marks}
    pivot, group, adders = pivot_of(task, marks)
    if group:
        places = [s for b in adders for s in action_sets(task, b, {})]
        if len(group) == 1:
            length = dist.between([start], firsts[group[0]], places, goal)
        else:
            mid = {a: 2 * dist.between(firsts[a], places) for a in group}  # Q, P(a), Q
            first = {a: dist.between([start], firsts[a], places) - mid[a] for a in group}  # y_0, P(a), Q
            last = {a: dist.between(firsts[a], places, goal) - mid[a] / 2 for a in group}  # Q, P(a), Q, G
            length = sum(mid.values()) + min(first[a] + last[b] for a in group for b in group if a != b)
        moving = T - len(group) * (all(still(task.actions[a], reads) for a in group)
                                   + all(still(task.actions[b], reads) for b in adders))
    elif marks:
        length = max(dist.between([start], firsts[a], goal) for a in marks)
        moving = T - sum(still(task.actions[a], reads) for a in marks)
    else:
        length, moving = dist.between([start], goal), T
    if moving <= 0 or length <= 0:
        return None
    all_still = all(still(a, reads) for a in task.actions if not comp.compressible[a.index])
    found = PathBound(length, moving, task.atom_name(pivot) if group else None, len(group) or len(marks),
                      time.perf_counter() - t0, T, all_still)
    log.info("path bound: length %.6g over %d moving steps, floor %.6g (%d distances)", length, moving,
             found.floor, len(dist.known))
    return found


