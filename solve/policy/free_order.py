"""A free order's models before the full one: the order search, the shortest schema skeleton, the start's own
sequence, and the proof by lengths (a bound per number of non-motion actions).

:func:`skeletons_solved` runs the first three, with the proof's cutoff models beside them in a
second thread; :func:`by_lengths` turns their outcome and the path and order bounds
(:mod:`gtpmip.solve.bounds.path_bound`, :mod:`gtpmip.solve.bounds.order_bound`) into a bound for the whole problem.
"""

from __future__ import annotations

import math
import os
import threading
import time
from dataclasses import dataclass

from gtpmip.logs import logger
from gtpmip.solve.backend.scip_run import Incumbent
from gtpmip.solve.backend.stderr_filter import soplex_filtered
from gtpmip.solve.bounds.order_bound import OrderBound
from gtpmip.solve.bounds.path_bound import PathBound, path_bound
from gtpmip.solve.model.compress import expand, runs_of, start_cost, steps_cost
from gtpmip.solve.model.skeleton import skeleton_along
from gtpmip.solve.options import OPTIMALITY_GAP, Options
from gtpmip.solve.plan.plan import Plan
from gtpmip.solve.status import Status

from . import models  # models.run: called through its module, one name to wrap for every model
from .answer import lift_bound
from .context import SolveContext
from .models import Guide, ModelSpec
from .order_search import SearchLimits, Sequence, search_from_each, sequence_of, windowed

log = logger(__name__)


def path_floor(ctx: SolveContext, T: int) -> PathBound | None:
    """The path bound at horizon T (:mod:`gtpmip.solve.bounds.path_bound`) for a free order's own objective (paper
    mode's relaxation needs no help: its order fixes which box each step handles)."""
    return path_bound(ctx.task, ctx.comp, T) if ctx.objective == "problem" and ctx.opts.order == "free" else None


def with_floor(plan: Plan, floor: PathBound | None) -> Plan:
    """The plan with the path bound in its checks (``checks["path_bound"]``) and its bound lifted to it.

    It is not a constraint of the model: as ``objective >= floor`` it slowed SCIP badly where it is
    close to the optimum (two boxes at horizon 11, 97 % of it: no answer in minutes where the model
    alone is solved in seconds; four boxes' schema model: bound 73.0 at 29 s against optimal in 26 s).
    """
    if floor is not None:
        plan.checks["path_bound"] = floor.as_dict()
        lift_bound(plan, floor.floor)
    return plan


@dataclass
class Proofs:
    """What a free order's models found on the way to the answer: the path bound (``floor``), the
    order search's record (``searched``), the shortest schema skeleton's (``record``) and the proof by
    lengths (``proof``); each None where it did not run."""

    floor: PathBound | None = None
    searched: dict | None = None
    record: dict | None = None
    proof: dict | None = None

    def applied(self, plan: Plan) -> Plan:
        """The plan with what they found in its checks, its bound lifted to the proof's, then to the
        path bound (:func:`with_floor`)."""
        if self.searched is not None:
            plan.checks["order_search"] = self.searched
        if self.record is not None:
            plan.checks["schema_skeleton"] = self.record
        if self.proof is not None:
            plan.checks["by_lengths"] = self.proof
            lift_bound(plan, self.proof["bound"])
        return with_floor(plan, self.floor)


def provable(sks: dict | None, floor: PathBound | None) -> bool:
    """Whether a proof by lengths can be made: skeletons for every length, and a path bound over them."""
    return bool(sks) and floor is not None and floor.all_still


def skeletons_solved(ctx: SolveContext, T: int, start: tuple, sks: dict, proofs: Proofs,
                     runner_up: tuple | None = None) -> tuple[tuple, tuple | None]:
    """The search over orders (:func:`_order_searched`, from ``start``, then from ``runner_up`` if
    time is left), the shortest schema skeleton's model (:func:`_by_schemas`), then the start's own
    sequence (:func:`sequence_optimised`), unless the start is still the search's plan, whose own
    sequence's model the search solved; with two jobs, the proof by lengths' cutoff models
    (:func:`_cutoff_models`) run meanwhile in a second thread.

    They need only the incumbent, which the first two keep improving: each cutoff model follows
    it (:class:`gtpmip.solve.backend.scip_run.Incumbent`, :class:`gtpmip.solve.backend.scip_run._Cutoff`), so their proofs hold
    for the final plan.  SCIP solves without the GIL, and the two models use the machine's two
    cores: four boxes of task 2 take 73 s in turn (the schema model about 29 s, then the 10-action
    cutoff model) and 55 s side by side (medians of 3); the search's few seconds there cost
    nothing, beside the cutoff model's 40.  Both models' levels come from one graph, which is why
    :meth:`gtpmip.hfg.graph.HybridFunnelGraph.level` extends it under a lock.  Returns the start, the
    search's and the schema model's records and the cutoff models' outcome (None where they did
    not run, :func:`by_lengths` then runs them in turn); the records go in ``proofs``.
    """
    task, opts, floor = ctx.task, ctx.opts, proofs.floor
    live = Incumbent(start_cost(task, start), opts.stop)
    beside = (opts.jobs or min(2, os.cpu_count() or 1)) > 1 and provable(sks, floor)
    if beside:  # built here, once, before two threads would build it at once
        ctx.compressed_graph(T)
    with soplex_filtered(opts.filter_stderr and not opts.verbose):  # one filter for both threads: fd 2 is the process's
        lengths = Beside(lambda: _cutoff_models(ctx, T, sks, floor, live, True)) if beside else None
        try:
            start, proofs.searched = _order_searched(ctx, T, start, live, floor, runner_up)
            settled = start if proofs.searched is not None and proofs.searched["own_sequence"] else None
            live.offer(start_cost(task, start))
            start, proofs.record = _by_schemas(ctx, T, start, sks, floor, live)
            live.offer(start_cost(task, start))
            if start is not settled:  # else the search solved this very model (30 boxes of task 2: 37 s)
                start = sequence_optimised(ctx, T, start)
            live.offer(start_cost(task, start))
        except BaseException:
            live.halt()  # the helper's model stops at its next LP or node instead of running to its limit
            raise
        finally:
            beside_models = lengths.result(opts.stop) if lengths is not None else None
    return start, beside_models


class Beside:
    """``work()`` in a second thread; :meth:`result` waits for it and returns its value or raises its error."""

    def __init__(self, work):
        self._out: dict = {}
        self._done = threading.Event()  # waited on rather than join: an interrupted join may not wait again

        def target() -> None:
            try:
                self._out["value"] = work()
            except BaseException as error:  # re-raised in the caller's thread
                self._out["error"] = error
            finally:
                self._done.set()
        threading.Thread(target=target, name="gtpmip-lengths", daemon=True).start()

    def result(self, stop: threading.Event):
        """The helper's value (or its error).  A Ctrl-C while this thread waits for it is the user's stop,
        as one inside SCIP is: the helper's model ends at its next LP or node, and its result still comes."""
        try:
            self._done.wait()
        except KeyboardInterrupt:
            stop.set()
            self._done.wait()
        if "error" in self._out:
            raise self._out["error"]
        return self._out["value"]


def by_lengths(ctx: SolveContext, T: int, start: tuple, sks: dict, proofs: Proofs,
               beside: tuple | None = None) -> tuple:
    """A bound for the whole problem: for each number L of non-motion actions, one bound over the
    plans that take L of them.

    Every plan of the horizon lies in the schema skeleton of its own L (``sks``).  The shortest one's
    model was solved (``proofs.record``).  A plan with L non-motion actions that leave the robot where it is
    moves in at most T - L steps, so it costs at least the path bound over T - L steps, and the
    order bound (:mod:`gtpmip.solve.bounds.order_bound`: the boxes apart, at most (L - 2n) / 2 of them handled
    twice) where it was found; :meth:`PathBound.floor_with` takes the least of the two's larger over
    every length from L on, so it grows with L: from the first L where that passes the incumbent's
    cost, no longer plan can be cheaper.  Each length in between has its skeleton's
    model with the incumbent as cutoff (``beside``, from :func:`_cutoff_models`, run here when
    they did not run beside the schema model); a cheaper plan found there becomes the start.
    Three boxes of task 2: the path bound over 35 - 8 steps is 69.4, above the 6-action optimum
    67.96, so that optimum is the problem's.  Returns the start; ``proofs.proof`` becomes ``{"bound",
    "lengths": [[L, status, bound]], "exhaustive"}`` (every length had its model or the path bound),
    None where the path bound or the shortest skeleton's bound is missing; ``"first_orders": [[L, k]]``:
    the models that took only k orders of first times (:func:`_first_orders`).
    """
    task, floor, record = ctx.task, proofs.floor, proofs.record
    if not provable(sks, floor) or record is None or record["bound"] is None:
        return start
    if beside is None:
        live = Incumbent(start_cost(task, start), ctx.stop)
        beside = _cutoff_models(ctx, T, sks, floor, live, record["bound"] >= live.cost * (1 - OPTIMALITY_GAP))
    modelled, exhaustive, better, narrowed = beside
    if better is not None and start_cost(task, better) < start_cost(task, start) - 1e-9:
        start = better
    cost = start_cost(task, start)
    for i, (L, _, _) in enumerate(modelled):  # beside the schema model, some ran before the final incumbent
        if floor.floor_with(L) >= cost:
            modelled, exhaustive = modelled[:i], True  # the floor covers it at the final cost
            break
    lengths = sorted(sks)
    found = [[lengths[0], record["status"], record["bound"]], *modelled]
    narrowed = {lengths[0]: record["first_orders"], **narrowed}
    first_orders = [[L, narrowed[L]] for L, _, _ in found if narrowed.get(L) is not None]  # of the models kept
    bounds = [max(floor.floor_with(L), -math.inf if b is None else b) for L, _, b in found]
    rest = lengths[len(found):]
    if rest:  # the floor at the first length left holds for all of them (it is the least over longer ones)
        found.append([rest[0], floor.name, floor.floor_with(rest[0])])
        bounds.append(floor.floor_with(rest[0]))
    proofs.proof = {"bound": min(bounds), "lengths": found, "exhaustive": exhaustive, "first_orders": first_orders}
    return start


def _cutoff_models(ctx: SolveContext, T: int, sks: dict, floor: PathBound, live: Incumbent,
                   proven: bool) -> tuple[list, bool, tuple | None, dict]:
    """The models of the skeletons longer than the shortest, in turn, with the incumbent as cutoff
    ('infeasible': nothing there is cheaper), up to the first length the path bound covers.

    ``proven``: whether the shortest skeleton's bound reached the incumbent (True when that is not
    known yet: these models run beside it).  After the first length left unproven only the path
    bound is used, and the time goes to the full model.  The last length the proof needs (the path
    bound covers every longer one) gets all the time left, also when a tighter incumbent makes it
    the last while it solves: with it the skeletons hold every plan, so the full model could find
    nothing they miss (four boxes: 8 actions optimal in 18 s, 10 infeasible in 41 s, 12 and more
    by the path bound).  Each model takes only the orders of first times the order bound leaves
    below its cutoff (:func:`_first_orders`), and starts again when a cheaper incumbent halves
    them (four boxes: 10 actions over 2 of the 24 orders, infeasible in 11 s against 50 s).
    Returns ``[[L, status, bound]]``, whether every length up to the path bound's had its model
    (``exhaustive``), the cheapest plan found below the cutoff, or None, and ``{L: orders}`` for
    the models restricted to some orders.
    """
    task, opts = ctx.task, ctx.opts
    lengths = sorted(sks)
    found: list = []
    better = None
    narrowed: dict[int, int] = {}
    for i, L in enumerate(lengths[1:], 1):
        longer = lengths[i + 1:]
        restart = None
        while True:
            cost = live.cost
            if floor.floor_with(L) >= cost:
                return found, True, better, narrowed  # the path bound covers this length and every longer one
            if live.halted:
                return found, False, better, narrowed
            if not proven:
                return found, False, better, narrowed  # a length is unproven: the full model's time
            share = ctx.budget.share(ctx.budget.LENGTH, last_modelled(floor, longer, cost))
            levels = sks[L].levels
            covered = floor.floor_with(L)
            # after a restart, the orders left at a cost at or above this one: still every one below it
            orders = restart if restart is not None else _first_orders(floor, opts, L, T, cost)
            spec = ModelSpec(task, ctx.compressed_graph(T), T, ctx.objective, ctx.comp, len(levels), levels, orders)
            guide = Guide(cutoff=cost, live=live, covered=covered,
                          extend=lambda c, longer=longer: ctx.deadline if last_modelled(floor, longer, c) else None,
                          narrower=lambda c, L=L, orders=orders: fewer_orders(floor, opts, L, T, c, orders))
            run = models.run(ctx, spec, share, guide)
            restart = run.restart
            if restart is None:
                break
        if orders is not None:
            narrowed[L] = len(orders)
        if covered >= live.cost and run.status != Status.INFEASIBLE:
            return found, True, better, narrowed  # a cheaper incumbent came while it solved: the path bound covers it
        status = run.status
        if run.objective is not None:
            x, steps = run.enc.read()
            found_cost = steps_cost(task, x, steps)
            if found_cost < live.cost - 1e-9:
                better = runs_of(task, ctx.comp, x[0], steps)
                live.offer(found_cost)
            elif status == Status.OPTIMAL and run.objective >= run.cutoff:
                status = Status.INFEASIBLE  # its plan came before a tighter cutoff: nothing is below that one
        bound = run.cutoff if status == Status.INFEASIBLE else run.bound
        if orders is not None and bound is not None:
            bound = min(bound, cost)  # the orders left out cost at least the cost they were cut at
        found.append([L, status, bound])
        proven = bound is not None and bound >= live.cost * (1 - OPTIMALITY_GAP)
        log.info("skeleton of %d non-motion actions with cutoff %.6g: %s, bound %s", L, run.cutoff, status, bound)
    return found, True, better, narrowed


def _restricting(floor: PathBound | None, opts: Options) -> OrderBound | None:
    """The order bound that restricts the models' orders of first times and the order search's moves
    (``first_orders`` on, and an order bound the floor uses), or None."""
    return floor.orders if opts.first_orders and floor is not None and floor.all_still else None


def _first_orders(floor: PathBound | None, opts: Options, L: int, T: int, cost: float) -> list | None:
    """The orders of first times a model of L non-motion actions needs to find a plan cheaper than
    ``cost`` (:meth:`gtpmip.solve.bounds.order_bound.OrderBound.first_orders`); None: every order."""
    orders = _restricting(floor, opts)
    return None if orders is None else orders.first_orders(L, T, cost)


def fewer_orders(floor: PathBound, opts: Options, L: int, T: int, cost: float, orders: list | None) -> list | None:
    """The orders left at ``cost`` where they are at most half of a model's ``orders`` (None: all of
    them), else None: what a restart over them costs, a new model and its root, is then soon won back."""
    now = _first_orders(floor, opts, L, T, cost)
    if now is None or len(now) > (math.factorial(floor.orders.objects) if orders is None else len(orders)) // 2:
        return None
    return now


def last_modelled(floor: PathBound | None, longer: list[int], cost: float) -> bool:
    """Whether the path bound covers every longer skeleton than this one (``longer``): then this one's
    model is the last the proof by lengths needs, and the full model has nothing left to find."""
    return floor is not None and floor.all_still and (not longer or floor.floor_with(longer[0]) >= cost)


def _by_schemas(ctx: SolveContext, T: int, start: tuple, sks: dict, floor: PathBound | None,
                live: Incumbent | None = None) -> tuple[tuple, dict | None]:
    """The shortest schema skeleton (:func:`gtpmip.solve.model.skeleton.schema_skeletons`, ``sks``) solved from the
    start: a better start, and what it proved.

    Every plan of the horizon takes some number L of non-motion actions, and for each L one group
    skeleton holds all of them.  The shortest one (the warehouse: each box picked and placed once,
    in any order, anywhere on the letter) has counted groups and hull cuts
    (:meth:`Encoding._hull_guards`) that make its bound strong: three boxes solve to optimality in
    about 4 s, where the full model's gap is still 0.9 after 60 s.  Its plan is the best among
    plans that handle each object once; longer plans (a box laid down and fetched again) are
    :func:`by_lengths`' part; where the path bound covers them all (:func:`last_modelled`), this
    model gets all the time left.  Its status, cost and bound go into the plan's checks as
    ``schema_skeleton`` (with SCIP's root bound); its incumbents go to ``live``, the cutoff models' shared incumbent.
    ``(start, None)`` when the symbols give no such skeletons.
    """
    if not sks:
        return start, None
    task, comp = ctx.task, ctx.comp
    lengths = sorted(sks)
    shortest = sks[lengths[0]]
    cost = start_cost(task, start)
    share = ctx.budget.share(ctx.budget.SCHEMA, last_modelled(floor, lengths[1:], cost))
    laid = shortest.place(*start)
    # the start's own order is one of these (its bound is below its cost): the class's optimum stays
    orders = _first_orders(floor, ctx.opts, lengths[0], T, cost) if laid is not None else None
    spec = ModelSpec(task, ctx.compressed_graph(T), T, ctx.objective, comp, len(shortest.levels), shortest.levels,
                     orders)
    run = models.run(ctx, spec, share, Guide(start=laid, live=live))
    record = {"non_motion_actions": lengths[0], "status": run.status, "objective": None, "bound": None,
              "root_bound": run.root_bound, "first_orders": None if orders is None else len(orders)}
    if run.objective is None:  # e.g. SCIP ended 'infeasible' although the start lies in the model
        return start, record
    x, steps = run.enc.read()
    found = steps_cost(task, x, steps)
    better = runs_of(task, comp, x[0], steps) if found < cost - 1e-9 else start
    log.info("schema skeleton of %d non-motion actions (%s): %s %.6g, bound %s%s", lengths[0],
             shortest.schemas(task), run.status, found, run.bound,
             "" if orders is None else f", over {len(orders)} orders of first times")
    # the orders left out cost at least the start's: the bound over every order is the lesser
    return better, {**record, "objective": found, "bound": None if run.bound is None else min(run.bound, cost)}


def sequence_optimised(ctx: SolveContext, T: int, start: tuple) -> tuple:
    """The start's own sequence of non-motion actions, everything else free, at horizon T.

    With a free order the start (the goal-by-goal plan, or paper mode's) fixes which object comes
    next, and stage by stage where the robot stands and where each object goes.  The model of its
    sequence alone (:func:`sequence_model`), with its disjunctions (which segment of the letter,
    which side of each other two boxes keep) fixed to the start's, leaves only the run lengths
    integer: it re-optimises the timing and every continuous choice jointly, in seconds, where the
    full model at 19 or 30 boxes does not finish presolving.  Its plan is never dearer than the
    start (its MIP start) and becomes the full model's start; it proves nothing about the full
    problem, whose bound stays the full model's.
    """
    along = Sequence(sequence_of(ctx.comp, start), around=start, start=start)
    better = sequence_model(ctx, T, along, ctx.budget.share(ctx.budget.SEQUENCE))
    if better is None:
        return start
    before, after = start_cost(ctx.task, start), start_cost(ctx.task, better)
    if after >= before - 1e-9:
        return start
    log.info("the start's own sequence re-optimised at horizon %d: cost %.6g -> %.6g", T, before, after)
    return better


def sequence_model(ctx: SolveContext, T: int, along: Sequence, deadline: float | None,
                   live: Incumbent | None = None) -> tuple | None:
    """The plan of the model of one sequence of non-motion actions (``along.actions``,
    :func:`gtpmip.solve.model.skeleton.skeleton_along`) at horizon T, as level states and runs; None
    where there is none (or no such model).

    ``around``: a solution whose disjunctions the model keeps (:meth:`Encoding.fix_choices`; it need
    not be a plan: :mod:`gtpmip.solve.policy.order_search` passes a renamed one), None to leave them free;
    ``start``: a MIP start.  At paper mode's smallest horizon SCIP may declare this model infeasible
    although the start lies in it, even after accepting the start completed by its twin (task 1:
    with the run lengths continuous it solves, with its propagation off it does not conclude); that
    completed start (the start's run lengths, every continuous choice re-optimised) is then the result.
    Its incumbents go to ``live`` (they are plans of the problem); ``below``: only plans cheaper than
    this are looked for (None where there is none); ``window``: ``(i, j, columns)``, only the levels
    between ``around``'s runs i and j (by level; -1 and its number of runs for none) are solved, with
    their disjunctions free, the rest kept as ``around`` has them, but the state ``columns`` after
    them (:meth:`Encoding.fix_outside`).
    """
    task, comp = ctx.task, ctx.comp
    sk = skeleton_along(task, comp, along.actions)
    if sk is None:
        return None
    fixed = None if along.around is None else sk.place(*along.around)
    first = None if along.start is None else sk.place(*along.start)
    if (along.around is not None and fixed is None) or (along.start is not None and first is None):
        return None
    levels = None
    if along.window is not None:
        i, j, columns = along.window
        placed = [r.level for r in fixed.runs]
        levels = (range(placed[i] + 1 if i >= 0 else 0, placed[j] if j < len(placed) else len(sk.levels)), columns)
    spec = ModelSpec(task, ctx.compressed_graph(T), T, ctx.objective, comp, len(sk.levels), sk.levels)
    run = models.run(ctx, spec, deadline, Guide(start=first, around=fixed, live=live, below=along.below,
                                                window=levels))
    got = run.enc.read_runs() if run.objective is not None else run.completed
    if got is None:
        return None
    states, runs = got
    x, steps = expand(task, states[0], runs)
    return runs_of(task, comp, x[0], steps)  # the empty optional levels dropped


FREE_CHOICES_LIMIT = 60.0  # s, the most for one of its models with free disjunctions (six boxes: about 15 s)


def _order_searched(ctx: SolveContext, T: int, start: tuple, live: Incumbent, floor: PathBound | None,
                    runner_up: tuple | None = None) -> tuple[tuple, dict | None]:
    """The start improved by :func:`gtpmip.solve.policy.order_search.search_from_each` (a free order's own
    objective, ``order_search`` on; from ``runner_up`` too, with its own share of the time then
    left, where the first search ends at a local optimum before its share ends), and its record;
    ``(start, None)`` where it does not run.  Its models' plans go to ``live`` as they come: the
    cutoff models beside follow them.  With the order bound (and ``first_orders`` on), moves into a
    sequence it bounds at the current cost are skipped."""
    opts, task, comp = ctx.opts, ctx.task, ctx.comp
    if not (opts.order_search and opts.order == "free" and ctx.objective == "problem"):
        return start, None
    t0 = time.perf_counter()

    def model(along: Sequence, until: float | None) -> tuple | None:
        return sequence_model(ctx, T, along, until, live)

    orders = _restricting(floor, opts)
    bound = None if orders is None else (lambda actions: orders.floor_of(actions, T))
    starts = [start] if runner_up is None else [start, runner_up]
    share = ctx.budget.WINDOWED_ORDER if windowed(task, comp, start) else ctx.budget.ORDER
    limits = SearchLimits(lambda: ctx.budget.share(share), opts.stop.is_set, FREE_CHOICES_LIMIT, bound)
    found, record = search_from_each(task, comp, starts, model, lambda s: start_cost(task, s), limits)
    ctx.timing["order_search"] = time.perf_counter() - t0
    log.info("order search: %.6g -> %.6g in %.1f s (%d moves tried, %d improvements)", record.start_cost, record.cost,
             record.seconds, record.moves_tried, record.improvements)
    return found, record.as_dict()
