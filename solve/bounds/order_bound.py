"""A lower bound over the order of the pivot's landmarks, with the objects they place kept apart.

The path bound (:mod:`gtpmip.solve.bounds.path_bound`) lets each landmark's next visit to the adders' set ``Q``
use the point of ``Q`` nearest to it.  In the warehouse that is one corner of the letter for every
box, which ignores what costs most: the boxes must end ``d`` apart (:class:`gtpmip.dsl.ir.Separation`), so
every further box is set down further along the letter.  Six boxes of task 2: path bound 95.5,
best plan known 111.66.  This bound keeps the order and the separation, in a relaxation that a
branch and bound over orders solves exactly (six boxes: 107.3, and 111.1 over the plans that
handle each box once; about 2 s, most of it the transitions' small convex programs):

- *Cells.*  Cut the space of the separated columns into half-open cubes of side ``d``.  Two points
  in one cube are closer than ``d`` in every coordinate, so each cube holds at most one object's
  final value: separation relaxes to an assignment of objects to distinct cells.  The grid starts
  just below the placements' least coordinates (:func:`_pieces`).
- *Transitions.*  With the landmarks first taken in the order ``a_1, ..., a_n``, the path runs
  ``y_0, P(a_1), Q(c_1), P(a_2), ..., P(a_n), Q(c_n), G``: after each ``a_k`` the next non-motion
  action is an adder ``h`` (it writes ``a_k``'s object, at a point of cell ``c_k``), and ``Q(c)``
  is ``h``'s set with that point in the closed cell.  Splitting the path at each ``P(a)`` gives
  ``D >= d(y_0, P(a_1)) + sum_k W[a_k, a_{k+1}, c_k]``, ``W[a, s, c] = d(P(a) -> Q(c) -> P(s))``
  (``s`` the goal for the last), each a small convex program solved once.
- *Order and cells.*  For a prefix of the order, every transition not yet known takes its
  cheapest successor among the objects left; an assignment (the Hungarian method) of all
  transitions to distinct cells is then a bound on every completion, never below its parent's.
  Best first, the first complete order taken is the least over all orders.
- *Re-handling.*  A plan with ``L = 2n + e`` non-motion actions re-handles at most ``e // 2``
  objects (:func:`_structure` checks the argument on the task's symbols, with what may follow what
  from :mod:`gtpmip.hfg.mutex`); a re-handled object's first placement need not be its last, so up to
  ``r = e // 2`` transitions may share cells.
- *Legs apart* (:func:`_apart`).  Without the order: the leg into each landmark's first time and
  the leg out of it, each kind assigned to distinct cells, the start taken by one landmark, and
  the legs of each re-handle, priced per re-handle (a Lagrangian bound).  Weaker
  than the search where the search ends, but two assignments for any number of objects: past
  ``MAX_OBJECTS`` (nineteen boxes: 230.8 against the path bound's 184.9) it is the bound alone, and
  below it every length is at least its own where a search does not end (where all end, the legs
  are not priced).

So a plan with L non-motion actions has a path of at least ``lengths[r]`` over at most ``T - L``
moving steps and costs at least ``lengths[r]^2 / (T - L)`` (Cauchy-Schwarz, as for the path
bound); :meth:`gtpmip.solve.bounds.path_bound.PathBound.floor_with` takes the larger of the two bounds.  Nothing
here knows boxes or letters: where the symbols do not support the argument, there is no bound.
"""

from __future__ import annotations

import dataclasses
import functools
import heapq
import itertools
import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.optimize import linear_sum_assignment

from gtpmip.hfg.ground import GroundTask
from gtpmip.hfg.landmarks import action_landmarks
from gtpmip.hfg.mutex import follows
from gtpmip.logs import logger
from gtpmip.solve.model.compress import Compression
from gtpmip.solve.model.skeleton import keeps_atoms

from .chains import Chains, ConvexSet, action_sets, first_sets, goal_sets, least_cost, pivot_of

log = logger(__name__)

MAX_OBJECTS = 10  # landmarks the search orders: its nodes grow as n! (nine boxes: each search ends within 440,000)
MAX_CELLS = 400  # pieces of the adders' sets, cell by cell
MAX_NODES = 500_000  # per search; past it the queue's least bound is the answer
# prefixes :meth:`OrderBound.first_orders` may look at (8 objects have 109,600): past it, every order is left
MAX_PREFIXES = 110_000
# orders a model may be restricted to (:meth:`OrderBound.first_orders`); past it the model takes every order
MAX_FIRST_ORDERS = 100
_INF = 1e9  # an impossible transition in the assignment (every real cost is far below)
HOP_PRICES = (0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)  # of one re-handle, in cell sides (:func:`_apart`)


@dataclass
class OrderBound:
    """Least path lengths over orders, ``lengths[r]`` with up to r objects re-handled, and the search's size."""

    lengths: list[float]
    objects: int
    cells: int
    nodes: int
    complete: bool  # every search reached a complete order (else its queue's least bound counts)
    seconds: float
    costs: Transitions = dataclasses.field(repr=False)  # what the searches ran on: each order's own bound

    def floor_at(self, actions: int, horizon: int) -> float:
        """The bound on plans of ``actions`` non-motion actions at this horizon (inf: there is none)."""
        if actions < 2 * self.objects:
            return math.inf
        return least_cost(self.lengths[self._rehandled(actions)], horizon - actions)

    def first_orders(self, actions: int, horizon: int, cost: float) -> list[tuple[int, ...]] | None:
        """The orders of the landmarks' first times (ground actions) in which a plan of ``actions``
        non-motion actions may cost less than ``cost``: every other order's own bound is at least
        ``cost``, so a model that looks for a cheaper plan (a cutoff model, or one whose start costs
        ``cost``) need only take these (:attr:`gtpmip.solve.model.encode.Encoding.first_orders`).  Four boxes of
        task 2 at 81.04: 4 of the 24 orders with each box handled once, 2 with one handled twice.
        None where every order is left, or more than ``MAX_FIRST_ORDERS``, or where the search looks at
        ``MAX_PREFIXES`` prefixes without an end, or past ``MAX_OBJECTS`` (the model then takes every order).

        A depth-first search over prefixes: a prefix's bound is below each of its completions'
        (:func:`_node_bound`), so one at ``cost`` or above is not extended."""
        n, moving = self.objects, horizon - actions
        if actions < 2 * n or moving <= 0:
            return []  # no plan takes so few
        if self.costs.W is None:
            return None
        free = self._rehandled(actions)
        found: list[tuple[int, ...]] = []
        pruned = False
        tails: dict = {}

        def children(prefix: tuple) -> list[tuple[float, tuple]]:
            bounds = _child_bounds(self.costs.first, self.costs.W, prefix, free, tails=tails)
            return [(b, prefix + (j,)) for j, b in reversed(bounds)]
        stack = children(())
        for _ in range(MAX_PREFIXES):
            if not stack:
                return found if pruned else None
            bound, prefix = stack.pop()
            if least_cost(bound, moving) >= cost:
                pruned = True
                continue
            if len(prefix) == n:
                found.append(tuple(self.costs.group[i] for i in prefix))
                if len(found) > MAX_FIRST_ORDERS:
                    return None
                continue
            stack.extend(children(prefix))
        return None  # (nine boxes near their least bound: 45 s to look at every prefix)

    def floor_of(self, actions: list[int], horizon: int) -> float:
        """The bound on the plans whose non-motion actions are ``actions``: their landmarks' order of
        first times, over the moving steps they leave (0 where some landmark is missing)."""
        firsts = {a: i for i, a in reversed(list(enumerate(actions)))}
        if not all(a in firsts for a in self.costs.group) or len(actions) >= horizon:
            return 0.0
        order = sorted(range(self.objects), key=lambda i: firsts[self.costs.group[i]])
        return least_cost(self.costs.least_over(order, self._rehandled(len(actions))), horizon - len(actions))

    def _rehandled(self, actions: int) -> int:
        """The most objects a plan of ``actions`` non-motion actions re-handles (:func:`_structure`)."""
        return min(self.objects, max(0, actions - 2 * self.objects) // 2)

    def as_dict(self) -> dict:
        return {"lengths": self.lengths, "objects": self.objects, "cells": self.cells, "nodes": self.nodes,
                "complete": self.complete, "seconds": self.seconds}


def order_bound(task: GroundTask, comp: Compression, deadline: float | None = None, horizon: int | None = None,
                beside: Callable[[int], float] | None = None) -> OrderBound | None:
    """The bound, or None where the task lacks the structure (a pivot, its adders writing separated
    objects, the re-handling argument) or has too many cells, or the deadline passes while the
    transitions are priced (six boxes: about 2 s, nine: 3 s); past ``MAX_OBJECTS`` landmarks it is
    :func:`_apart`'s alone, or None where that one's argument does not hold.

    One search per number r of re-handled objects; they take turns (:func:`_searched`), and at the
    deadline each one's least open bound is its length: valid and weaker (``complete`` False).  Where
    they do not all end, each length is at least :func:`_apart`'s with r shared cells."""
    t0 = time.perf_counter()
    found = transitions(task, comp, deadline)
    if found is None:
        return None
    n = len(found.group)
    searches = [] if found.W is None else _searched(found, deadline, horizon, beside)
    lengths = [max(found.apart(r), searches[r].bound if searches else 0.0) for r in range(n + 1)]
    cells = (found.out if found.W is None else found.W).shape[-1]
    out = OrderBound(lengths, n, cells, sum(s.nodes for s in searches),
                     bool(searches) and all(s.complete for s in searches), time.perf_counter() - t0, found)
    log.info("order bound: lengths %s over %d cells, %d nodes, %.2f s%s%s", ", ".join(f"{v:.5g}" for v in lengths),
             out.cells, out.nodes, out.seconds, "" if out.complete else " (stopped)" if searches else " (no search)",
             "" if found.out is None else ", legs apart priced")
    return out


SEARCH_BATCH = 100  # nodes a search expands in its turn
# nodes the searches take before the legs apart are priced (2-3 s; six boxes of task 2 end within 6,500
# nodes, seven within 53,000 in 4.7 s, eight take 500,000): where every search ends they are not needed
TRIAL_NODES = 60_000
TRIAL_SHARE = 0.25  # of the time to the deadline, at most, for those nodes: the legs must fit after them


def _searched(found: Transitions, deadline: float | None, horizon: int | None,
              beside: Callable[[int], float] | None) -> list[_Search]:
    """The searches for r = 0 .. n re-handled objects, expanded in turns until each ends or the deadline.

    The turn goes to the search that holds the bound down: the one whose term at its ``L = 2n + 2r``
    non-motion actions, the larger of ``beside(L)`` (the path bound's) and its own cost over the
    ``horizon - L`` moving steps left (:func:`least_cost`; its length at least ``found.apart(r)``),
    is least.  Nine boxes of task 2: each search alone takes 45-60 s to end (about 430,000 nodes),
    so under a deadline the searches whose terms lie far above the least (few moving steps, or a
    path bound already above them) wait.  Without a horizon they take turns by their bounds (every
    search ends where there is no deadline).

    Where the searches have not all ended after ``TRIAL_NODES`` nodes, or ``TRIAL_SHARE`` of the
    time to the deadline, the legs apart are priced (:meth:`Transitions.price_legs`) and the turns go
    on with them: where every search ends, each is the least over its orders, and the legs were below
    it on every task measured (six boxes of task 2: 76.6 against 80.3 at r = 0), so their 2-3 s would
    buy nothing.  Where the searches stop, the legs hold most of the bound (nine boxes of the I at a
    60 s limit, about 5 s for the order bound: 181.7 with them, 156.8 without)."""
    n = len(found.group)
    tails: dict = {}
    searches = [_Search(found.first, found.W, r, tails) for r in range(n + 1)]

    def term(r: int) -> float:
        if horizon is None:
            return searches[r].bound
        L = 2 * n + 2 * r
        own = max(searches[r].bound, found.apart(r))
        return max(-math.inf if beside is None else beside(L), least_cost(own, horizon - L))

    def turns(nodes: float, until: float | None) -> None:
        while (until is None or time.perf_counter() <= until) and sum(s.nodes for s in searches) < nodes:
            terms = {r: term(r) for r, s in enumerate(searches) if s.open}
            live = {r: t for r, t in terms.items() if t < math.inf}  # (inf: no steps left to move)
            if not live:
                break
            searches[min(live, key=live.__getitem__)].expand(SEARCH_BATCH)
    now = time.perf_counter()
    turns(TRIAL_NODES, None if deadline is None else now + TRIAL_SHARE * (deadline - now))
    if not all(s.complete for s in searches):
        found.price_legs(deadline)
        turns(math.inf, deadline)
    return searches


class _Search:
    """Best first over the prefixes of the order, with ``free`` of the transitions sharing cells: the
    first complete order taken is the least over all orders (:func:`_node_bound` never drops below its
    parent's); before that, the least open bound is below every order's."""

    def __init__(self, first: np.ndarray, W: np.ndarray, free: int, tails: dict | None = None):
        self.first, self.W, self.free = first, W, free
        self.tails = {} if tails is None else tails  # :func:`_child_bounds`'s, shared by the searches
        n = len(first)
        self.heap = [(b, (a,)) for a, b in _child_bounds(first, W, (), free, tails=self.tails)]
        heapq.heapify(self.heap)
        self.nodes = n

    @property
    def bound(self) -> float:
        return self.heap[0][0] if self.heap else math.inf

    @property
    def complete(self) -> bool:
        """Whether the bound is the least: a complete order comes first, or no order is possible."""
        return not self.heap or len(self.heap[0][1]) == len(self.first) or not math.isfinite(self.heap[0][0])

    @property
    def open(self) -> bool:
        """Whether :meth:`expand` can still raise the bound: neither ended nor past ``MAX_NODES``."""
        return not self.complete and self.nodes <= MAX_NODES

    def expand(self, pops: int) -> None:
        for _ in range(pops):
            if not self.open:
                break
            _, prefix = heapq.heappop(self.heap)
            for j, bound in _child_bounds(self.first, self.W, prefix, self.free, tails=self.tails):
                self.nodes += 1
                heapq.heappush(self.heap, (bound, prefix + (j,)))
        if not self.open:
            del self.heap[1:]  # the least stays first: the bound, without the memory (nine boxes: 90 MB)


@dataclass
class Transitions:
    """The landmarks ``group`` (ground actions, each placing one object), ``first[i]``: the least path
    from the start to ``group[i]``'s set, ``W[i, j, c]``: from ``group[i]``'s set through its adders'
    set with the object in cell c to ``group[j]``'s set (``j = n``: the goal's), inf where impossible
    (None past ``MAX_OBJECTS``: no search).  The legs of :func:`_apart` (None where its argument does
    not hold): ``out[i, c]`` from ``group[i]``'s set to its adders' with the object in cell c,
    ``into[i, c]`` from an adder's set with another object in cell c to ``group[i]``'s, ``home`` from
    any adder's set to the goal's, ``moved`` the legs out through re-handles (:func:`_moved`); with a
    search they are priced only when :meth:`price_legs` is called (``unpriced`` until then)."""

    group: list[int]
    first: np.ndarray
    W: np.ndarray | None
    out: np.ndarray | None = None
    into: np.ndarray | None = None
    home: float = 0.0
    moved: tuple = ()  # (price, M) of :func:`_moved`, one per re-handle price
    unpriced: Callable[[float | None], tuple | None] | None = dataclasses.field(default=None, repr=False)
    known_apart: dict = dataclasses.field(default_factory=dict, repr=False)

    def price_legs(self, deadline: float | None) -> None:
        """Prices the legs apart (:func:`_legs`) where they are not yet, and nothing past the deadline."""
        if self.unpriced is not None:
            legs, self.unpriced = self.unpriced(deadline), None
            if legs is not None:
                self.out, self.into, self.home, self.moved = legs
                self.known_apart.clear()

    def least_over(self, order: list[int], free: int = 0) -> float:
        """The bound on the paths that first take the landmarks in this order (indices into ``group``)."""
        apart = self.apart(free)
        return apart if self.W is None else max(apart, _node_bound(self.first, self.W, tuple(order), free))

    def apart(self, free: int) -> float:
        """:func:`_apart` with ``free`` shared cells, computed once (the order search asks per move); 0
        while the legs are not priced."""
        if free not in self.known_apart:
            self.known_apart[free] = _apart(self, free)
        return self.known_apart[free]


def transitions(task: GroundTask, comp: Compression, deadline: float | None = None) -> Transitions | None:
    """The costs the bound works on (None where the argument does not hold, or when the deadline
    passes first): the search's only up to ``MAX_OBJECTS`` landmarks, :func:`_apart`'s legs for any
    number where its own argument holds."""
    S = comp.stage_rows
    reads = sorted(int(c) for c in np.flatnonzero(np.any(S != 0, axis=0)))
    pivot, group, adders = pivot_of(task, action_landmarks(task))
    if pivot is None or len(group) < 2:
        return None
    found = _structure(task, comp, pivot, group, adders)
    if found is None:
        return None
    follow, objects, d = found
    chains = Chains(S[:, reads], reads)
    cells, pieces = _pieces(task, group, follow, objects, d, reads, chains)
    if cells is None:
        return None
    start = ConvexSet(task.n_state, (), tuple((c, float(task.init_state[c])) for c in range(task.n_state)
                                         if not np.isnan(task.init_state[c])), ())
    firsts = {a: first_sets(task, a) for a in group}
    goal = goal_sets(task)
    first = np.array([min(chains.length((start, p)) for p in firsts[a]) for a in group])
    deleters = _deleters(task, pivot)
    legs = (functools.partial(_legs, task, group, objects, _Places(firsts, goal, cells, pieces), reads, chains, d)
            if deleters <= set(group) and set(adders) <= set().union(*follow.values()) else None)
    if len(group) > MAX_OBJECTS:
        priced = None if legs is None else legs(deadline)
        return None if priced is None else Transitions(group, first, None, *priced)
    ends = [firsts[s] for s in group] + [goal]
    n = len(group)
    W = np.full((n, n + 1, len(cells)), math.inf)
    for i, a in enumerate(group):
        if deadline is not None and time.perf_counter() > deadline:
            return None
        for j, end in enumerate(ends):
            for part in (pieces[a] if j != i else []):  # the cells of one adder's set: one shape, one solve
                where = [c for c, _ in part]
                for p, e in itertools.product(firsts[a], end):
                    found = chains.lengths([(p, q, e) for _, q in part])
                    W[i, j, where] = np.minimum(W[i, j, where], found)
    return Transitions(group, first, W, unpriced=legs)


@dataclass(frozen=True)
class _Places:
    """The sets the legs apart run between (:func:`_legs`), as :func:`transitions` finds them, passed
    as one: ``firsts[a]`` the sets of landmark ``a``'s first time, ``goal`` the goal's, and from
    :func:`_pieces` the ``cells`` (each one's closed box) and ``pieces[a]`` (one list per set of
    ``a``'s adders of ``(cell, the set with its placement in that cell)``)."""

    firsts: dict
    goal: list
    cells: list
    pieces: dict


def _legs(task: GroundTask, group: list[int], objects: dict, places: _Places, reads: list[int], chains: Chains,
          d: float, deadline: float | None):
    """``(out, into, home, moved)`` of :class:`Transitions` (None when the deadline passes first).

    An adder's set with a cell has the same distances for every object whose columns it renames
    alike (:meth:`ConvexSet.key`), and so has a landmark's set with its object in a cell: ``into`` solves
    each such set once per landmark, and the legs of a re-handle once per kind of landmark (thirty
    boxes: the whole bound in 3.7 s; six: 2-3 s, as long as the rest of the transitions, which is
    why they wait for the searches, :func:`_searched`)."""
    firsts, goal, cells, pieces = places.firsts, places.goal, places.cells, places.pieces
    n, m = len(group), len(cells)
    out, into = np.full((n, m), math.inf), np.full((n, m), math.inf)
    shared: dict[tuple, tuple[list, set]] = {}  # a part's key -> (the part, the landmarks whose part it is)
    for i, a in enumerate(group):
        for part in pieces[a]:
            shared.setdefault(_part_key(part, reads), (part, set()))[1].add(i)
    for i, a in enumerate(group):
        if deadline is not None and time.perf_counter() > deadline:
            return None
        for part in pieces[a]:
            where = [c for c, _ in part]
            for p in firsts[a]:
                out[i, where] = np.minimum(out[i, where], chains.lengths([(p, q) for _, q in part]))
        for part, owners in shared.values():
            if owners - {i}:  # the object set down before a's first time is another one
                where = [c for c, _ in part]
                for p in firsts[a]:
                    into[i, where] = np.minimum(into[i, where], chains.lengths([(q, p) for _, q in part]))
    home = min(float(chains.lengths([(q, g) for _, q in part]).min()) for part, _ in shared.values() for g in goal)
    kinds: dict[tuple, list[int]] = {}  # landmarks whose re-handles have the same legs
    taken = {a: [[_within(s, [c for c, _ in objects[a]], box) for box in cells] for s in action_sets(task, a, {})]
             for a in group}
    for i, a in enumerate(group):
        key = (tuple(p.key(set(reads)) for sets in taken[a] for p in sets),
               tuple(_part_key(part, reads) for part in pieces[a]))
        kinds.setdefault(key, []).append(i)
    moved = []
    for rows in kinds.values():
        if deadline is not None and time.perf_counter() > deadline:
            return None
        a = group[rows[0]]
        hop = np.full((m, m), math.inf)  # from the object taken again in cell c to its adders' set in cell c'
        for sets in taken[a]:
            for c, p in enumerate(sets):
                for part in pieces[a]:
                    where = [cc for cc, _ in part]
                    hop[c, where] = np.minimum(hop[c, where], chains.lengths([(p, q) for _, q in part]))
        moved.append((rows, hop))
    return out, into, home, tuple(_moved(out, moved, lam * d) for lam in HOP_PRICES)


def _within(s: ConvexSet, columns: list[int], box: list) -> ConvexSet:
    """``s`` with ``columns`` in a cell's box (a range per column): a placement in that cell (the
    copied entries), or the object there when it is taken again (its state columns)."""
    return dataclasses.replace(s, bounds=s.bounds + tuple((c, lo, hi) for c, (lo, hi) in zip(columns, box)))


def _part_key(part: list, reads: list[int]) -> tuple:
    return tuple(q.key(set(reads)) for _, q in part)


def _moved(out: np.ndarray, kinds: list, price: float) -> tuple[float, np.ndarray]:
    """``(price, M)``: ``M[i, f]`` the least over the object's first cell c and its re-handles of the leg
    out to c and each re-handle's leg, each one priced ``price`` more (shortest paths over cells)."""
    M = out.copy()
    for rows, hop in kinds:
        H = hop + price
        np.fill_diagonal(H, 0.0)
        for k in range(len(H)):  # Floyd-Warshall
            H = np.minimum(H, H[:, [k]] + H[[k], :])
        M[rows] = (out[rows][:, :, None] + H[None, :, :]).min(axis=1)
    return price, M


def _apart(t: Transitions, free: int) -> float:
    """A bound over every order: each landmark's first time is reached from the adder's set before it
    (or, for the first one, from the start) and left for the adder's set right after it; with the
    cells of both kinds of leg distinct, less ``free`` of each, and a last leg to the goal.

    The legs are distinct stretches of the path, in order: into ``a_k``'s first time from the last
    object set down before it, out of it to the object's first placement, and after the last
    placement to the goal.  Where every deleter of the pivot is a landmark (re-handling is taking a
    landmark again) and every adder follows one, nothing is set down before the first landmark, the
    placements a landmark is reached from are distinct, and all but at most ``r`` of them are final
    (each one that is not is followed by another handler of its object: an extra pair), as all but
    ``r`` of the first placements are; final values lie in distinct cells.  Relaxed: the legs into
    and out of the landmarks are assigned apart (two Hungarian assignments, the start taken by one
    landmark), not joined into one path.

    A re-handled object is also carried from each placement to the next: a stretch from its
    landmark's set with the object in the old cell to the adder's set in the new one, again apart
    from the others.  Priced ``p`` more per re-handle, the legs out then run from the landmark to the
    final cell over any number of them (:func:`_moved`), assigned to distinct cells; at most ``free``
    re-handles take away at most ``p * free`` (Lagrange), and each price in ``HOP_PRICES`` gives a
    bound.  A robot that sets a box down within reach and takes it again moves it a reach's length
    for nothing, so only the price makes a re-handle cost.  Six boxes of task 2: 76.6 against the
    path bound's 74.5 (the search over orders: 80.3); nineteen: 230.8 against 184.9, and the least
    over every number of non-motion actions 214.3 against 169.9.  0 where :class:`Transitions` has
    no legs."""
    if t.out is None:
        return 0.0
    n = len(t.first)
    reach = min(t.first[k] + _assigned([t.into[j] for j in range(n) if j != k], free) for k in range(n))
    return float(_leaving(t, free) + reach + t.home)


def _leaving(t: Transitions, free: int) -> float:
    """The legs out of the landmarks, with at most ``free`` re-handles: the larger of two bounds, one
    with ``free`` objects out to any cell, one per price of the re-handles (:func:`_apart`)."""
    plain = _assigned(list(t.out), free)
    return max([plain] + [_assigned(list(M), 0) - price * free for price, M in t.moved]) if free else plain


def _structure(task: GroundTask, comp: Compression, pivot: int, group: list[int], adders: list[int]):
    """``(follow, objects, d)`` where the argument holds, else None.

    ``follow[a]``: the adders that can come right after landmark ``a`` (:func:`gtpmip.hfg.mutex.follows`
    over the non-motion actions: compressible actions keep the atoms, so the next non-motion action
    is one applicable after ``a``; a superset of the exact answer, so every check below is sound);
    ``objects[a]``: the columns of ``a``'s object, each ``(state column, source column)`` with the
    source the entry of ``z = [x, u]`` every following adder copies into it.

    Checked, with ``H_i`` the *handlers* of object i (the non-motion actions that write its columns,
    or add an atom that each compressible writer of them needs and that every adder after ``a_i``
    leaves false): every action after a deleter of the pivot (it requires and deletes it) is an adder,
    every adder comes right after a deleter (never first), each action handles at most one object,
    handlers are deleters or adders, a landmark handles only its own object, and a deleter and the
    adder after it never handle two different objects.  Then an object whose final value is not the
    one written right after its landmark's first time has a handler later, which is an extra action
    paired with the adder after it or the deleter before it, distinct pairs for distinct objects:
    at most ``e // 2`` objects of a plan with ``e`` extra non-motion actions, and every plan takes
    at least ``2n`` (each landmark's first time, then its adder).
    """
    if not task.separations or not all(keeps_atoms(task, int(a)) for a in np.flatnonzero(comp.compressible)):
        return None  # (a motion that changes atoms could come between two non-motion actions)
    rel = follows(task, np.flatnonzero(~comp.compressible))
    after, before = rel.after, rel.before()
    deleters = _deleters(task, pivot)
    adds = set(adders)
    if not all(after.get(x, set()) <= adds for x in deleters) or any(h in adds for h in rel.first) \
            or not all(before.get(h, set()) <= deleters for h in adds):
        return None
    cols, d = task.separations[0]
    owner = {int(c): i for i, row in enumerate(cols) for c in row}
    objects: dict[int, list] = {}
    mine: dict[int, int] = {}  # landmark -> object index
    for a in group:
        nexts = after.get(a, set())
        writes = [_copies(task, h, owner) for h in nexts]
        if not nexts or any(w is None or len(w) != 1 for w in writes) or len({i for w in writes for i in w}) != 1:
            return None
        i = next(iter(writes[0]))
        sources = {tuple(sorted(w[i].items())) for w in writes}
        if len(sources) != 1 or set(writes[0][i]) != {int(c) for c in cols[i]}:
            return None  # the adders after a must copy the same entries into all of i's columns
        copied = dict(sources.pop())
        objects[a], mine[a] = [(int(c), copied[int(c)]) for c in cols[i]], i  # in the separation's dimension order
    if len(set(mine.values())) != len(group):
        return None
    handlers = _handlers(task, comp, owner, {mine[a]: after[a] for a in group}, rel.maybe)
    if handlers is None:
        return None
    handled = {}
    for i, acts in handlers.items():
        for x in acts:
            if handled.setdefault(x, i) != i or x not in deleters | adds:
                return None
    if any(handled.get(a, mine[a]) != mine[a] for a in group):
        return None
    if any(x in handled and h in handled and handled[x] != handled[h] for x in deleters for h in after.get(x, ())):
        return None
    return {a: after[a] for a in group}, objects, float(d)


def _deleters(task: GroundTask, pivot: int) -> set[int]:
    """The actions that require and delete the pivot."""
    return {int(x) for x in np.flatnonzero(task.pre_pos_mask[:, pivot] & task.del_mask[:, pivot])}


def _copies(task: GroundTask, h: int, owner: dict[int, int]) -> dict[int, dict[int, int]] | None:
    """The separated objects ``h`` writes, each ``{state column: copied entry of z}``; None where a
    write is not a plain copy."""
    out: dict[int, dict[int, int]] = {}
    for c, low in task.actions[h].effects:
        if c not in owner:
            continue
        if not (low.is_affine and len(low.cols) == 1 and low.const == 0.0 and float(low.lin[0]) == 1.0):
            return None
        out.setdefault(owner[c], {})[int(c)] = int(low.cols[0])
    return out


def _handlers(task: GroundTask, comp: Compression, owner: dict[int, int], after: dict[int, set],
              maybe: dict[int, np.ndarray]) -> dict[int, set] | None:
    """``H_i`` for each object i with a landmark (``after[i]``: the adders that can follow it): its
    non-motion writers and the adders of a gate atom of each compressible writer; None where a
    compressible writer has no gate."""
    out: dict[int, set] = {}
    for i, nexts in after.items():
        acts: set = set()
        for act in task.actions:
            if not any(owner.get(c) == i for c, _ in act.effects):
                continue
            if not comp.compressible[act.index]:
                acts.add(act.index)
                continue
            gates = [int(p) for p in act.pre_pos if not any(maybe[h][p] for h in nexts if h in maybe)]
            if not gates:
                return None
            acts |= {int(b) for b in np.flatnonzero(task.add_mask[:, gates[0]]) if not comp.compressible[b]}
        out[i] = acts
    return out


def _pieces(task: GroundTask, group: list[int], follow: dict, objects: dict, d: float, reads: list[int],
            chains: Chains):
    """The cells (each one's closed box, a range per separated entry) and, for each landmark, one list
    per set of its adders of ``(cell, the set with its placement in that closed cell)``; ``(None,
    None)`` where a placement is unbounded or past ``MAX_CELLS``.

    Any grid gives a bound; this one starts just below the least value each coordinate can take
    (``d / 1000`` below), so that its first cells begin where the placements do: two objects at the
    end of a line then need two cells, as they need ``d`` between them.  A grid through that end
    would let a closed cell on each side hold one (task 2's six boxes: 108.0 against 111.1 for the
    bound at 12 non-motion actions).
    """
    sets: dict[tuple, tuple] = {}  # one entry per distinct set and copied entries
    keys: dict[int, list[tuple]] = {}  # each landmark's sets, by their entries' keys
    for a in group:
        sources = tuple(src for _, src in objects[a])
        keys[a] = []
        for h in follow[a]:
            for s in action_sets(task, h, {}):
                key = (s.key(set(reads) | set(sources)), sources)
                keys[a].append(key)
                if key not in sets:
                    spans = [chains.extent(s, c) for c in sources]
                    if not all(math.isfinite(lo) and math.isfinite(hi) for lo, hi in spans):
                        return None, None  # an unbounded placement: no finite grid
                    sets[key] = (s, spans)
    origin = list(np.min([[lo for lo, _ in spans] for _, spans in sets.values()], axis=0) - d / 1000)
    cut = {key: _cells_of(s, key[1], spans, origin, d, chains) for key, (s, spans) in sets.items()}
    if any(c is None for c in cut.values()):
        return None, None
    grid: dict[tuple, int] = {}
    pieces = {a: [[(grid.setdefault(cell, len(grid)), piece) for cell, piece in cut[key]] for key in keys[a]]
              for a in group}
    if len(grid) > MAX_CELLS:
        return None, None
    return [_box(cell, origin, d) for cell in grid], pieces


def _cells_of(s: ConvexSet, sources: tuple, spans: list, origin: list, d: float, chains: Chains) -> list | None:
    """``s`` cut into its nonempty closed cells ``origin + d [k, k + 1]`` over the entries ``sources``."""
    ranges = [range(math.floor((lo - o) / d), math.floor((hi - o) / d) + 1) for (lo, hi), o in zip(spans, origin)]
    if math.prod(len(r) for r in ranges) > MAX_CELLS:
        return None
    cells = list(itertools.product(*ranges))
    boxes = [_box(cell, origin, d) for cell in cells]
    misses = chains.misses(s, sources, boxes)
    return [(cell, _within(s, list(sources), box))
            for cell, box, miss in zip(cells, boxes, misses) if miss <= MISS]


def _box(cell: tuple, origin: list, d: float) -> list[tuple[float, float]]:
    """The closed cell ``origin + d [k, k + 1]``, a range per coordinate."""
    return [(o + k * d, o + (k + 1) * d) for k, o in zip(cell, origin)]


MISS = 1e-6  # a cell an adder's set misses by less than this (above the solver's tolerance) is kept: a relaxation


def _node_bound(first: np.ndarray, W: np.ndarray, prefix: tuple, free: int) -> float:
    """The bound on every order that starts with ``prefix`` (see the module's docstring): the larger of
    two assignments, the unknown transitions taken by where they start or by where they end."""
    return _child_bounds(first, W, prefix[:-1], free, [prefix[-1]])[0][1]


def _child_bounds(first: np.ndarray, W: np.ndarray, prefix: tuple, free: int, children: list[int] | None = None,
                  tails: dict | None = None) -> list[tuple[int, float]]:
    """``(j, bound)``: :func:`_node_bound` of ``prefix + (j,)`` for each j of ``children`` (default:
    each one not in ``prefix``, in order), built together: a search expands a node into all of them
    at once.  The rows that depend only on the landmarks left (:func:`_tails`) are kept in ``tails``,
    shared by the searches: nine boxes have 512 sets of them, where each search expands about
    130,000 nodes.  Built one child at a time, a nine-box search took 37.7 s to its end, against
    24.0 s (the same 422,548 nodes)."""
    n, cells = len(first), W.shape[2]
    rest = tuple(j for j in range(n) if j not in prefix)
    kids = list(rest) if children is None else list(children)
    k, p = len(kids), len(prefix)
    base = first[prefix[0]] if prefix else first[kids]
    if len(rest) == 1:  # complete orders: the last transition goes to the goal
        rows = np.empty((k, n, cells))
        rows[:, -1] = W[kids, n]
    else:
        tails = {} if tails is None else tails
        if rest not in tails:
            tails[rest] = _tails(W, rest)
        out, into = tails[rest]
        at = [rest.index(j) for j in kids]
        rows = np.empty((2 * k, n, cells))  # by where the unknown transitions start, then by where they end
        rows[:k, p:], rows[k:, p:] = out[at], into[at]
    if prefix:  # the known transitions
        rows[:, :p - 1] = W[list(prefix[:-1]), list(prefix[1:])]
        rows[:, p - 1] = np.tile(W[prefix[-1], kids], (len(rows) // k, 1))
    bounds = _assigned_each(rows, free)
    bounds = base + (bounds if len(rest) == 1 else np.maximum(bounds[:k], bounds[k:]))
    return list(zip(kids, bounds.tolist()))


def _tails(W: np.ndarray, rest: tuple) -> tuple[np.ndarray, np.ndarray]:
    """The rows of the unknown transitions of each child ``j`` of a node whose landmarks left are
    ``rest`` (``R``), per child ``(out, into)``.  The child leaves ``R' = R - {j}``: by where they
    start, from ``j`` to the cheapest of ``R'``, and from each ``a`` of ``R'`` to the cheapest of
    ``R' + {goal}`` less ``a``; by where they end, into each ``b`` of ``R'`` from the cheapest of ``R``
    less ``b``, and into the goal from the cheapest of ``R'``.  Per cell, each is a least over ``R``'s
    entries with at most ``j`` left out (:func:`_least_without`)."""
    m, n = len(rest), W.shape[0]
    A = W[np.ix_(rest, rest)].copy()
    A[np.arange(m), np.arange(m)] = np.inf  # (never a transition from a landmark to itself)
    to_goal = W[list(rest), n]
    every = np.arange(m)
    by_start = _least_without(np.concatenate([A, to_goal[:, None]], axis=1), every, axis=1)  # [child, a]
    others = np.array([[i for i in every if i != a] for a in every])
    out = np.concatenate([A.min(axis=1)[:, None], by_start[every[:, None], others]], axis=1)
    into = np.concatenate([A.min(axis=0)[others], _least_without(to_goal, every, axis=0)[:, None]], axis=1)
    return out, into


def _least_without(X: np.ndarray, leave: np.ndarray, axis: int) -> np.ndarray:
    """For each index i of ``leave``, the least of ``X`` along ``axis`` with its entry i left out
    (stacked on a new first axis): the least, or the second least where entry i is the least."""
    X = np.moveaxis(X, axis, 0)
    where = X.argmin(axis=0)
    least = np.take_along_axis(X, where[None], axis=0)[0]
    index = np.arange(len(X)).reshape((-1,) + (1,) * where.ndim)
    second = np.where(index == where, np.inf, X).min(axis=0)
    return np.where(np.asarray(leave).reshape((-1,) + (1,) * where.ndim) == where, second, least)


def _assigned(rows: list[np.ndarray], free: int) -> float:
    """The least sum of one cell per row, distinct cells except for ``free`` rows (inf: impossible)."""
    return float(_assigned_each(np.array(rows)[None], free)[0])


def _assigned_each(rows: np.ndarray, free: int) -> np.ndarray:
    """:func:`_assigned` of each matrix ``rows[i]`` (rows by cells)."""
    if free:
        rows = np.concatenate([rows, np.repeat(rows.min(axis=2, keepdims=True), free, axis=2)], axis=2)
    if rows.shape[2] < rows.shape[1]:
        return np.full(len(rows), math.inf)
    rows = np.where(np.isfinite(rows), rows, _INF)
    cols = np.array([linear_sum_assignment(M)[1] for M in rows])  # (its rows are all assigned, in order)
    totals = rows[np.arange(len(rows))[:, None], np.arange(rows.shape[1]), cols].sum(axis=1)
    return np.where(totals >= _INF, math.inf, totals)
