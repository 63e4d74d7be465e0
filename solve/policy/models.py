"""One model of the policy: built from its :class:`ModelSpec`, given what its :class:`Guide` says, solved.

:func:`run` builds an :class:`gtpmip.solve.model.encode.Encoding`, fixes its choices where the
policy asks, completes a start in a twin model with its discrete part fixed (:func:`complete_start`)
and hands the model to SCIP (:func:`gtpmip.solve.backend.scip_run.solve`); the :class:`Run` it
returns is what the rest of the policy reads.  Every run but a goal-by-goal stage's goes in the
solve's ledger (:attr:`gtpmip.solve.policy.context.SolveContext.ledger`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

from gtpmip.hfg.ground import GroundTask
from gtpmip.logs import logger
from gtpmip.solve.backend import scip_run
from gtpmip.solve.backend.scip_run import Incumbent, Outcome, Setup, set_tolerances, solve_twin
from gtpmip.solve.backend.stderr_filter import soplex_filtered
from gtpmip.solve.model.compress import Compression, start_cost
from gtpmip.solve.model.encode import Encoding
from gtpmip.solve.status import Status

from .context import Budget, SolveContext
from .rounding import retimed

log = logger(__name__)


@dataclass(frozen=True)
class ModelSpec:
    """Which model: the task and graph it is built from, its unit horizon ``T`` and objective, and, for
    compressed motion, its runs (``comp``, ``slots`` levels), the skeleton its levels follow and the
    orders of first times it may take (:attr:`Encoding.first_orders`).  ``order``: the goal's order
    ("fixed" or "free"; None: the solve's option)."""

    task: GroundTask
    graph: object
    T: int
    objective: str
    comp: Compression | None = None
    slots: int | None = None
    skeleton: list | None = None
    first_orders: list | None = None
    order: str | None = None

    def encoding(self, ctx: SolveContext, deadline: float | None) -> Encoding:
        """The model built, its levels given up past ``deadline`` (:attr:`Encoding.unfinished`)."""
        return Encoding(self.task, self.graph, self.T, self.objective, self.comp, self.slots,
                        self.order or ctx.opts.order, ctx.opts.disc_sides, self.skeleton,
                        first_orders=self.first_orders, deadline=deadline)

    @property
    def loose(self) -> bool:
        """Solved at SCIP's default feasibility tolerance (1e-6) rather than 1e-8.

        A compressed count model only sizes the horizon: at 1e-8 its LP tolerance thrashed (10 s and
        thousands of SoPlex lines on two boxes).  A skeleton's objective model is a handful of run
        lengths under cones, and at 1e-8 SCIP's LP ran into numerical trouble at every node (task 1:
        gap 0.75 % after 40 s, against optimal in 0.4 s at 1e-6); its plan still goes through the
        validator, the tolerance repair and the cvxpy cross-check.  A skeleton's count model stays at
        1e-8, so that its horizon also holds in the looser objective model.
        """
        if self.skeleton is not None:
            return self.objective != "count"
        return self.objective == "count" and self.comp is not None


@dataclass(frozen=True)
class Guide:
    """What the policy gives a model beyond its shape.

    ``start`` (level states, runs): a MIP start.  ``around`` (a solution of this model's shape) fixes
    the model's disjunctions to the ones it meets (:meth:`Encoding.fix_choices`); with ``window``
    (levels, state columns) everything outside those levels instead, the disjunctions inside them
    left free (:meth:`Encoding.fix_outside`).  ``cutoff``, ``below``, ``live``, ``extend``,
    ``covered``, ``narrower``: as :class:`gtpmip.solve.backend.scip_run.Setup` has them.
    ``before``: called with the encoding once it is built; when it returns True (it holds a plan and
    the time is up), SCIP does not solve it and the model ends as at its time limit.  ``small``: a
    goal-by-goal stage (built whole past its deadline, solved quickly, not in the ledger).
    """

    start: tuple | None = None
    around: tuple | None = None
    window: tuple[range, set[int]] | None = None
    cutoff: float | None = None
    below: float | None = None
    live: Incumbent | None = None
    extend: Callable[[float], float | None] | None = None
    covered: float = math.inf
    narrower: Callable[[float], list | None] | None = None
    before: Callable[[Encoding], bool] | None = None
    small: bool = False


@dataclass
class Run:
    """One model's run: its encoding (to read the plan from), how SCIP ended, and what it cost."""

    enc: Encoding
    status: Status
    objective: float | None
    bound: float | None
    seconds: float
    encode_seconds: float
    size: dict[str, int]
    root_bound: float | None = None
    first_incumbent_s: float | None = None
    completed: tuple | None = None  # the start completed by the twin (level states, runs), if it was
    cutoff: float | None = None  # the objective limit in force at the end ('infeasible': nothing below it)
    restart: list | None = None  # a cutoff model stopped to start again over these orders


# past its deadline a model is still built for this long, as SCIP still solves it for its least time
# limit (one second): a model built just past its deadline keeps its second, as before the cut (a
# three-box schema model at time_limit=2.5 gave its bound so), and one of 25 s stops there
BUILD_GRACE = 1.0


def run(ctx: SolveContext, spec: ModelSpec, deadline: float | None, guide: Guide = Guide()) -> Run:
    """One model built, started and solved by ``deadline``; recorded in the ledger unless ``guide.small``.

    A model is given up while it is built where the deadline and ``BUILD_GRACE`` pass
    (:attr:`Encoding.unfinished`; for a model with a start or a cutoff, the deadline alone: the solve
    holds a plan), unless there is a ``before`` hook (which reads the whole model) or it is ``small``
    (the stages left past the goal-by-goal plan's share must still be solved).  A model holding a start
    is not solved either where its deadline has passed once the twin that completes its start
    (:func:`complete_start`) is done (SCIP's least second would be spent past it: task 3 at
    ``time_limit=30`` ended at 33.2 s, its full model built 1.2 s late and then solved), nor, built in
    more than ``BUILD_GRACE``, where that twin ran out of time or less time is left than its build
    took.  (A cutoff model built past its deadline ran SCIP's least second past it: task 3 at
    ``time_limit=3`` ended at 4.5 s, now at 3.1 s.)
    """
    got = _built(ctx, spec, deadline, guide)
    if not guide.small:
        ctx.spend(got)
    return got


def _built(ctx: SolveContext, spec: ModelSpec, deadline: float | None, guide: Guide) -> Run:
    """:func:`run`'s model: built and fixed as ``guide`` says, then solved (or left unsolved)."""
    t0 = time.perf_counter()
    held = guide.start is not None or guide.cutoff is not None
    built_by = None if guide.small or guide.before is not None or deadline is None else \
        deadline + (0.0 if held else BUILD_GRACE)
    enc = spec.encoding(ctx, built_by)
    if enc.unfinished:
        built = time.perf_counter() - t0
        log.info("horizon %d: the time limit came while its model was built (%.1f s)", spec.T, built)
        # no size: a part of the model (none of it past a deadline already gone) would read as the model's
        return Run(enc, Status.TIME_LIMIT, None, None, 0.0, built, {}, cutoff=guide.cutoff)
    if guide.around is not None:
        if guide.window is not None:
            enc.fix_outside(*guide.around, *guide.window)
        else:
            enc.fix_choices(*guide.around)
    build = time.perf_counter() - t0
    size = enc.size()
    log.info("horizon %d%s (%s objective): %d binaries, %d continuous, %d constraints", spec.T,
             f", {spec.slots} runs" if spec.comp is not None else "", spec.objective,
             size.binaries, size.continuous, size.constraints)
    unsolved = Run(enc, Status.TIME_LIMIT, None, None, 0.0, build, size.as_dict(), cutoff=guide.cutoff)
    if enc.infeasible_reason:
        return replace(unsolved, status=Status.INFEASIBLE)
    # the user stopped the solve, or the caller has its answer: this model ends as at its time limit, unsolved
    if (guide.before is not None and guide.before(enc)) or ctx.stop.is_set():
        return unsolved
    completed = None
    if guide.start is not None:
        completed, out_of_time = complete_start(ctx, spec, enc, guide.start, guide.around, deadline)
        left = math.inf if deadline is None else deadline - time.perf_counter()
        if left <= 0 or (build > BUILD_GRACE and (out_of_time or left < build)):
            # A large model would end the solve late with nothing better than the start it holds.  Where
            # its twin ran out of time, SCIP would complete the start itself first (completesol), the same
            # search with the same discrete part fixed: 30 boxes' full model (328k rows) spent all its 101 s
            # there, found nothing, and ended 2.1 s past its limit.  And SCIP's presolve checks the clock
            # rarely and takes about as long as the build: that model (built in 37 s) given its last 2 s
            # ended the solve 4.5 s late
            log.info("horizon %d: %s: not solved", spec.T, "past its deadline" if left <= 0 else
                     "its twin ran out of time completing the start" if out_of_time
                     else f"{left:.1f} s left, less than its model's build ({build:.1f} s)")
            return replace(unsolved, completed=completed)
        if completed is None:
            enc.set_start(*guide.start)
    out = scip_run.solve(enc.model, _setup(ctx, spec, guide, partial=guide.start is not None and completed is None),
                         deadline, ctx.stop)
    return _of(enc, out, build, size.as_dict(), completed)


def _setup(ctx: SolveContext, spec: ModelSpec, guide: Guide, partial: bool) -> Setup:
    """What SCIP is told about this model."""
    opts = ctx.opts
    return Setup(gap=opts.gap, loose=spec.loose, small=guide.small, cutoff=guide.cutoff, below=guide.below,
                 started=guide.start is not None, partial=partial, live=guide.live, extend=guide.extend,
                 covered=guide.covered, narrower=guide.narrower, threads=opts.threads, verbose=opts.verbose,
                 filter_stderr=opts.filter_stderr)


def _of(enc: Encoding, out: Outcome, build: float, size: dict, completed: tuple | None) -> Run:
    """The run of a model SCIP was given."""
    if not out.solved:
        return Run(enc, Status.TIME_LIMIT, None, None, 0.0, build, size, completed=completed, cutoff=out.cutoff)
    return Run(enc, out.status, out.objective, out.bound, out.seconds, build, size, out.root_bound,
               out.first_incumbent_s, completed, out.cutoff, out.restart)


# a loose model's twin, second try: six boxes' schema model got a completed start 1.0e-6 over a run's
# control bound from its twin at 1e-6, and SCIP dropped it (no plan in 25 s); always at 1e-7, paper
# mode's 30-box twin completed a start that SCIP then did not improve to optimal within 60 s
TWIN_FEASTOL = 1e-7


def complete_start(ctx: SolveContext, spec: ModelSpec, enc: Encoding | None, start: tuple, around: tuple | None,
                   deadline: float | None) -> tuple[tuple | None, bool]:
    """Complete a start in a twin model with its discrete part fixed (quick), and give that to ``enc``.

    SCIP's own completion of a partial start runs after presolving, which on large models can use
    the whole time limit; a complete solution is checked at once, so the solve holds the start's
    plan from its first second.  Returns the completed plan (level states, runs) or None, and
    whether the twin ran out of its time with none.  ``enc`` None: no model is to hold it, the plan
    is all that is wanted (:func:`gtpmip.solve.policy.starts.better_start`'s re-timing).

    A model that keeps a solution's choices (``around``: one sequence's,
    :func:`gtpmip.solve.policy.free_order.sequence_model`) first has its start re-timed
    (:func:`gtpmip.solve.policy.rounding.retimed`), and that is completed where it is cheaper than the
    start: 30 boxes of task 2 from the cheapest-next plan, 600.34 in 8 s, where SCIP's branching on the
    run lengths reached it in some runs and 738.50 in another.
    """
    twin = _Twin(ctx, spec, enc, deadline)
    # A count is the run lengths, fixed with the rest: the start's own choices lose nothing, and left free
    # they keep the twin a MIP (where on the letter each box goes: 30 boxes of task 2 in their listed
    # order, slots free, found none in the twin's share from the goal-by-goal plan)
    fixing = start if around is None and spec.objective == "count" else around
    if around is not None and spec.comp is not None and spec.objective != "count":
        with soplex_filtered(ctx.opts.filter_stderr):
            got = retimed(spec.task, spec.comp, lambda: twin.built(fixing), start,
                          Budget.part(deadline, Budget.TWIN), ctx.stop)
        if got is not None:
            completed, _ = twin.completed(fixing, got[0])
            before = start_cost(spec.task, start)
            after = math.inf if completed is None else start_cost(spec.task, completed)
            if after < before:
                log.info("the start re-timed: %.6g -> %.6g (relaxed %.6g)", before, after, got[1])
                return completed, False
    completed, out_of_time = twin.completed(fixing, start)
    if completed is None and out_of_time and around is None and spec.skeleton is not None:
        # A sequence's twin with its choices free is a MIP still (where on the letter each box goes, slots
        # free: 30 boxes of task 2 in their listed order found none in its share, and SCIP then found no
        # plan in 40 s); with the start's own choices it is convex.  Only a sequence's model: its size is
        # a sequence's, where a full model whose twin runs out of time is not solved at all (:func:`run`)
        log.info("completing the start again with its own choices fixed")
        return twin.completed(start, start)
    return completed, out_of_time


@dataclass
class _Twin:
    """The twins of one model (``enc``; None: of the model ``spec`` gives), for :func:`complete_start`."""

    ctx: SolveContext
    spec: ModelSpec
    enc: Encoding | None
    deadline: float | None

    def built(self, around: tuple | None) -> Encoding | None:
        """A second encoding of the model, its choices fixed as ``around``'s; None where the time
        limit came while it was built."""
        enc = self.enc
        spec = self.spec if enc is None else replace(self.spec, first_orders=enc.first_orders)
        twin = spec.encoding(self.ctx, None if enc is None else enc.deadline)
        if twin.unfinished:
            log.info("the start could not be completed: the time limit came while its twin was built")
            return None
        if around is not None:
            twin.fix_choices(*around)
        # the model's own tolerances: a start it accepts completes.  A skeleton's twin keeps SCIP's default
        # bound relaxation: with the absolute one of SCIP_SETTINGS the twin of task 1's start sequence (free
        # order, paper mode's run lengths) found nothing in 20 s, against its optimum in 0.22 s without
        set_tolerances(twin.model, spec.loose, default_relax=spec.skeleton is not None)
        return twin

    def completed(self, around: tuple | None, start: tuple) -> tuple[tuple | None, bool]:
        """One start completed in a twin fixed as ``around``'s, given to the model where it meets that
        model's tolerance (where there is one): the plan, and whether the twin ran out of time."""
        for tight in (False, True) if self.spec.loose else (False,):
            tw = self.built(around)
            if tw is None:
                return None, True
            tw.fix_discrete(*start)
            tm = tw.model
            share = Budget.part(self.deadline, Budget.TWIN)
            if not solve_twin(tm, share, self.ctx.stop, self.ctx.opts.filter_stderr,
                              TWIN_FEASTOL if tight else None):
                return None, False  # the solve was stopped: its model will not start either
            if tm.getNSols() == 0:
                log.info("the start could not be completed with its discrete part fixed (%s)", tm.getStatus())
                return None, tm.getStatus() == "timelimit"
            best = tm.getBestSol()
            if self.enc is None or self.enc.set_complete_start([tm.getSolVal(best, v) for v in tm.getVars()]):
                return tw.read_runs(best), False
            log.info("the completed start misses the model's tolerance%s", "" if tight else ": again, tighter")
        return None, False
