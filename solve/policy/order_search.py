"""A local search over the order of interchangeable objects: a far better start for a free order.

With a free order the models that prove (the schema skeleton's, the cutoff models) are slow to find
good plans.  Six boxes of task 2 at the paper's horizon: after 300 s the best plan was 119.63, where
the order b1, b4, b6, b5, b2, b3 costs 111.66.  What makes a plan cheap is which object comes when
and where each one goes (which segment of the letter, which side of each other), and the model of
one sequence of non-motion actions (:func:`gtpmip.solve.model.skeleton.skeleton_along`) settles the rest exactly:
with those disjunctions fixed it solves in about 0.2 s at six boxes, with them free in about 15 s.

So the search walks over sequences, starting from the start's own (its model with the start's
choices kept, the start as MIP start):

- a *move* renames objects throughout a plan: swap two of them, or take one out and put it back at
  another place in the order of first appearance (a cycle of the objects in between).  Renaming the
  start's solution gives each object the other's role: its place in the sequence and its choices
  (the renamed solution is not a plan, the objects start elsewhere, but it decides every disjunction,
  :meth:`gtpmip.solve.model.encode.Encoding.fix_choices`).  The renamed sequence's model with those choices fixed
  is solved with the current cost as its objective limit: SCIP prunes every node above it, so a
  move that cannot improve ends sooner (six boxes of task 2: the search reached 111.66 in 52 s, 88 s
  without the limit; at 30 boxes one such move was proven in 9.7 s, where without it the model ran
  16.5 s to its deadline with nothing).  A cheaper plan is taken at once (first improvement) and the
  moves start over from it;
- on a plan of ``WINDOW_FROM`` objects or more, a move solves only the *stretch* its objects touch
  (from the motion before the first action that takes one of them to the motion after the last):
  the plan before it stays as it is, the renamed plan after it too, but for the renamed objects'
  own entries (:meth:`gtpmip.solve.model.encode.Encoding.fix_outside`), and the stretch's disjunctions are left
  free (which segment, which side of each other: the rest is fixed, so they are few).  The moves
  whose objects lie nearest in the order come first.  The model is still the whole sequence's, so
  its plan is one of the problem.  30 boxes of task 2: about 1-2 s a move, not 10-17 s.  A move
  that did not improve is not solved again while the plan over its stretch is unchanged
  (:func:`_stretch_key`; an improvement elsewhere could make room for it, a risk the search
  takes).  Such a search has most of the time (:attr:`gtpmip.solve.policy.context.Budget.WINDOWED_ORDER`): 19 boxes at 300 s
  end at 301.01, where whole moves in 0.3 of the time reached 329.27;
- when no move improves, the sequence's model with its disjunctions free (the current plan as MIP
  start) may place the objects better; if it does, the moves go on from there.

A move whose sequence has a lower bound at or above the current cost (the order bound of its
objects' order, :meth:`gtpmip.solve.bounds.order_bound.OrderBound.floor_of`) is not solved: it cannot improve.
Six boxes at 111.66: 25 of the 720 orders that handle each box once are left.

It proves nothing: every plan it returns is a plan of the problem, found by a model that restricts
the full one, and the models after it start from the cheapest.  Moves that rename into actions the
task does not have (objects of different types), or into a sequence whose preconditions or goal
atoms fail, are skipped.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from gtpmip.dsl.expr import Sym
from gtpmip.hfg.ground import GroundTask
from gtpmip.logs import logger
from gtpmip.solve.model.compress import Compression, RunStep, Start
from gtpmip.solve.model.skeleton import symbolically_valid

log = logger(__name__)

# objects: from this many on, a move solves only the stretch of the plan that its objects touch, the
# rest fixed.  Task 2's 30 boxes: a move over the whole sequence takes about 10 s, windowed 1-3 s; its
# 9 boxes: the search ended at 138.59 windowed, 143.23 whole; its 6 boxes, where a whole move takes
# 0.2 s and re-times the whole plan: 112.67 windowed, 111.66 whole
WINDOW_FROM = 9
IMPROVEMENT = 1e-6  # relative: a plan counts as cheaper below (1 - this) times the current cost



@dataclass(frozen=True)
class Sequence:
    """The model of one sequence of non-motion actions, as the search asks for it
    (:func:`gtpmip.solve.policy.free_order.sequence_model` solves it): its ``actions``, the solution
    whose choices it keeps (``around``, None: free), its MIP ``start``, only plans cheaper than
    ``below``, and the stretch solved (``window``, :func:`_kept_outside`; None: the whole sequence)."""

    actions: list[int]
    around: Start | None = None
    start: Start | None = None
    below: float | None = None
    window: tuple[int, int, set[int]] | None = None


# the model of one sequence solved by a deadline: the plan it found, or None
SolveSequence = Callable[[Sequence, "float | None"], "Start | None"]


@dataclass(frozen=True)
class SearchLimits:
    """When the search stops and what it may skip: each search's deadline (``deadline_of()``, called
    as it begins), the solve's stop, the most seconds for one model with free disjunctions (a heuristic
    step: its proof is not needed), and a lower bound on the plans of a sequence of non-motion actions
    (``floor``), if one is known."""

    deadline_of: Callable[[], float | None]
    stopped: Callable[[], bool]
    free_limit: float
    floor: Callable[[list[int]], float] | None = None


@dataclass
class SearchRecord:
    """What the search did (``plan.checks["order_search"]``)."""

    start_cost: float
    cost: float
    moves_tried: int = 0
    moves_bounded: int = 0  # not solved: their sequence's lower bound was at the current cost or above
    moves_known: int = 0  # not solved: windowed, the same move on the same stretch failed before (:func:`_stretch_key`)
    improvements: int = 0
    free_choice_solves: int = 0
    # the plan found has had its own sequence's model solved (with its choices kept, or free)
    own_sequence: bool = False
    windowed: bool = False  # each move solved only the stretch of the plan its objects touch (WINDOW_FROM)
    seconds: float = 0.0
    order: list[str] = field(default_factory=list)  # the objects in the found plan's order
    # the searches from the other starts (:func:`search_from_each`), whose plans cost more, as dicts
    others: list[dict] = field(default_factory=list)

    def as_dict(self) -> dict:
        return dict(start_cost=self.start_cost, cost=self.cost, moves_tried=self.moves_tried,
                    moves_bounded=self.moves_bounded, moves_known=self.moves_known, improvements=self.improvements,
                    free_choice_solves=self.free_choice_solves, own_sequence=self.own_sequence, windowed=self.windowed,
                    seconds=self.seconds, order=self.order, others=self.others)


class _Renamer:
    """Renames objects in ground actions and state columns (built once per task)."""

    def __init__(self, task: GroundTask):
        self.task = task
        self._action = {(a.schema.name, a.args): a.index for a in task.actions}

    def __call__(self, start: Start, pi: dict[str, str]) -> Start | None:
        """The solution with every object ``o`` replaced by ``pi[o]``, or None where an action or a
        state entry it would need does not exist."""
        task = self.task
        acts, cols = [], []
        for a in task.actions:
            acts.append(self._action.get((a.schema.name, _renamed(a.args, pi)), -1))
        for s in task.state_syms:
            cols.append(task.state_index.get(Sym(s.kind, s.name, _renamed(s.args, pi), s.index), -1))
        acts, cols = np.array(acts), np.array(cols)
        states, runs = start
        used = [a for _, a, _, _ in runs]
        if (acts[used] < 0).any() or (cols < 0).any():
            return None
        moved = np.empty_like(states)
        moved[:, cols] = states
        return Start(moved, [RunStep(level, int(acts[a]), U, k) for level, a, U, k in runs])


def _renamed(args: tuple, pi: dict[str, str]) -> tuple:
    return tuple(pi.get(x, x) for x in args)


def search_orders(task: GroundTask, comp: Compression, start: Start, solve_sequence: SolveSequence,
                  cost: Callable[[Start], float], limits: SearchLimits,
                  deadline: float | None) -> tuple[Start, SearchRecord]:
    """The cheapest plan the moves and the free-choice models reach from ``start`` (see the module
    docstring) by ``deadline``, and what the search did, within ``limits``."""
    t0 = time.perf_counter()
    stopped, floor = limits.stopped, limits.floor
    rename = _Renamer(task)
    best, best_cost = start, cost(start)
    record = SearchRecord(best_cost, best_cost)

    def over() -> bool:
        return stopped() or (deadline is not None and time.perf_counter() >= deadline)

    def cheaper(got: Start | None) -> bool:
        return got is not None and cost(got) < best_cost * (1 - IMPROVEMENT)

    if not over():  # the start's own sequence first, its choices kept: the moves compare with its best timing
        got = solve_sequence(Sequence(sequence_of(comp, best), around=best, start=best), deadline)
        record.own_sequence = got is not None  # the start was its MIP start: what it returns is at least as cheap
        if cheaper(got):
            best, best_cost = got, cost(got)
            record.improvements += 1
    record.windowed = windowed(task, comp, best)
    failed: set = set()  # windowed moves that did not improve, each with the stretch it solved
    while not over():
        found = None
        objects = _objects(task, comp, best)
        moves = _moves(objects)
        if record.windowed:  # the moves whose stretch is shortest first: each solves only that stretch
            moves = sorted(moves, key=lambda pi: _spread(objects, pi))
        for pi in moves:
            if over():
                break
            moved = rename(best, pi)
            actions = None if moved is None else sequence_of(comp, moved)
            if actions is None or not symbolically_valid(task, actions):
                continue
            if floor is not None and floor(actions) >= best_cost:
                record.moves_bounded += 1
                continue
            window = key = None
            if record.windowed:
                moved, window = _kept_outside(task, comp, best, moved, set(pi))
                key = _stretch_key(best, pi, window)
                if key in failed:
                    record.moves_known += 1
                    continue
            record.moves_tried += 1
            got = solve_sequence(Sequence(actions, around=moved, below=best_cost * (1 - IMPROVEMENT), window=window),
                                 deadline)
            if cheaper(got):
                found = got
                break
            if key is not None and not over():  # (one cut short by the deadline proved nothing)
                failed.add(key)
        if found is None and not over():
            record.free_choice_solves += 1
            limit = time.perf_counter() + limits.free_limit
            got = solve_sequence(Sequence(sequence_of(comp, best), start=best),
                                 limit if deadline is None else min(deadline, limit))
            if cheaper(got):
                found = got
        if found is None:
            break
        best, best_cost = found, cost(found)
        record.improvements += 1
        record.own_sequence = True
        log.info("order search: %.6g (%s)", best_cost, ", ".join(_objects(task, comp, best)))
    record.cost, record.seconds = best_cost, time.perf_counter() - t0
    record.order = _objects(task, comp, best)
    return best, record


def search_from_each(task: GroundTask, comp: Compression, starts: list[Start], solve_sequence: SolveSequence,
                     cost: Callable[[Start], float], limits: SearchLimits) -> tuple[Start, SearchRecord]:
    """:func:`search_orders` from each start in turn, and the cheapest plan found, with its search's
    record (the others' in ``record.others``).  Each search has ``limits.deadline_of()`` (called as it
    begins) as its deadline, and the next start is searched from only where one ends before its
    own, at a local optimum.

    Which local optimum a search ends at turns on where it starts: six boxes of task 2 end at 111.66
    from paper mode's plan (128.14) and at 114.04 from the re-timed cheapest-next plan (114.85); task
    1 (19 boxes) at 60 s reached 395.37 from paper mode's plan (399.11) and 336.98 from the other
    (338.42), its search cut short by its deadline."""
    searched = []
    for start in starts:
        if searched:
            log.info("order search: again, from the other start (%.6g)", cost(start))
        deadline = limits.deadline_of()
        searched.append(search_orders(task, comp, start, solve_sequence, cost, limits, deadline))
        if limits.stopped() or (deadline is not None and time.perf_counter() >= deadline):
            break
    best = searched[0]
    for got in searched[1:]:
        if got[1].cost < best[1].cost * (1 - IMPROVEMENT):
            best = got
    best[1].others = [record.as_dict() for _, record in searched if record is not best[1]]
    return best


def _stretch_key(best: Start, pi: dict[str, str], window: tuple[int, int, set[int]]) -> tuple:
    """A windowed move's key: the renaming, ``best`` over the stretch (its runs, bounding motions
    included, and the states before, within and after it, to 1e-7) and the steps ``best``'s runs
    take in all (the stretch may take those the horizon leaves).

    Outside the stretch the plan is fixed, so on a plan that agrees with ``best`` there the model
    is the same but for the final places of the objects handled outside it, which the stretch's
    objects must keep apart from (a separation): an improvement elsewhere may make room or take
    it.  The search takes that risk and does not solve a move that failed on the same key again:
    30 boxes of task 2 from paper mode's plan (816.56), 200 s of search, reached 734.08 where it
    had reached 755.33; 90 moves were known, 75 solved (session script ``memo9.py``).  Most
    improvements there lie in the front third of the order, and the moves start over from the
    front after each one."""
    states, runs = best
    runs = sorted(runs, key=lambda r: r[0])
    i, j, _ = window
    lo, hi = max(i, 0), min(j, len(runs) - 1)
    return (frozenset(pi.items()), sum(k for *_, k in runs),
            tuple((a, k, np.round(U, 7).tobytes()) for _, a, U, k in runs[lo:hi + 1]),
            np.round(states[lo:hi + 2], 7).tobytes())


def _spread(order: list[str], pi: dict[str, str]) -> int:
    """How far apart in the order the objects a move renames lie."""
    at = [order.index(o) for o in pi]
    return max(at) - min(at)


def _kept_outside(task: GroundTask, comp: Compression, best: Start, moved: Start,
                  renamed: set[str]) -> tuple[Start, tuple[int, int, set[int]]]:
    """A windowed move: the renamed solution with ``best``'s states up to its stretch (from the motion
    before the first action that takes a renamed object to the motion after the last), and the
    window ``(i, j, columns)`` for :func:`gtpmip.solve.policy.free_order.sequence_model`: runs i and j bound the
    stretch, and the renamed objects' state columns stay free after it.  Before the stretch the renamed
    solution is not a plan (it swaps where the objects start), ``best`` is; after it, the renamed
    solution is, with the renamed objects where the stretch leaves them."""
    states, runs = moved
    runs = sorted(runs, key=lambda r: r[0])
    touch = [r for r, (_, a, _, _) in enumerate(runs) if renamed & set(task.actions[a].args)]
    i, j = touch[0] - 1, touch[-1] + 1
    while i >= 0 and comp.compressible[runs[i][1]]:
        i -= 1
    while j < len(runs) and comp.compressible[runs[j][1]]:
        j += 1
    kept = states.copy()
    kept[:i + 2] = best[0][:i + 2]  # row r is the state before run r (:meth:`gtpmip.solve.model.skeleton.Skeleton.place`)
    return Start(kept, runs), (i, j, {c for c, s in enumerate(task.state_syms) if renamed & set(s.args)})


def windowed(task: GroundTask, comp: Compression, start: Start) -> bool:
    """Whether the moves on this plan solve only their stretch (``WINDOW_FROM`` objects or more)."""
    return len(_objects(task, comp, start)) >= WINDOW_FROM


def sequence_of(comp: Compression, start: Start) -> list[int]:
    """The non-motion actions of a solution (level states, runs), in order."""
    return [a for _, a, _, _ in sorted(start[1], key=lambda r: r[0]) if not comp.compressible[a]]


def _objects(task: GroundTask, comp: Compression, start: Start) -> list[str]:
    """The objects its non-motion actions take, in order of first appearance."""
    seen: dict[str, None] = {}
    for a in sequence_of(comp, start):
        seen.update(dict.fromkeys(task.actions[a].args))
    return list(seen)


def _moves(order: list[str]):
    """Swaps of two objects, then each object taken out and put back elsewhere (not next to where it
    was: that is a swap), as renamings."""
    for i, j in itertools.combinations(range(len(order)), 2):
        yield {order[i]: order[j], order[j]: order[i]}
    for i, j in itertools.permutations(range(len(order)), 2):
        if abs(i - j) > 1:
            new = list(order)
            new.insert(j, new.pop(i))
            yield {o: n for o, n in zip(order, new) if o != n}
