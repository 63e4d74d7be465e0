"""One SCIP solve of one encoding: its parameters and status, the event handlers, and its start completed in a twin.

:func:`run` builds an :class:`gtpmip.solve.model.encode.Encoding`, sets SCIP's parameters for what the model is
for (a goal-by-goal stage, a cutoff model, a model holding a start), completes a start in a twin
model with its discrete part fixed (:func:`complete_start`) and solves, without the GIL, so that a
model in another thread solves meanwhile.  The models of one proof share an :class:`Incumbent`.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

from gtpmip.logs import logger
from gtpmip.solve.model.compress import Compression, start_cost
from gtpmip.solve.model.encode import Encoding
from gtpmip.solve.options import OPTIMALITY_GAP, Options
from gtpmip.solve.policy.rounding import retimed

from .interrupt import optimize
from .scip import SCIP_EVENTTYPE, SCIP_PARAMSETTING, Eventhdlr
from .stderr_filter import soplex_filtered

log = logger(__name__)


SCIP_SETTINGS = {
    # guards met to 1e-8, so a plan's cost is that of a feasible plan (the validator allows 1e-6)
    "numerics/feastol": 1e-8,
    # Relax bounds that the nonlinear handler tightens by an absolute 1e-9, not a relative one: where
    # an optimum is a single point (the serve task at its smallest horizon: the last place is exactly
    # where the reach disc touches the velocity bound), relative relaxation near 0 cut it off and SCIP
    # reported 'infeasible', or 'optimal' at 3.966 where a plan of 3.654 exists.
    "constraints/nonlinear/varboundrelax": "a",
}


# Complete a MIP start (we give the binaries, controls and states, not the epigraph and region variables)
# before presolving, whatever the share of unknowns and the number of continuous variables: on large
# models presolving alone can use the time limit.
START_SETTINGS = {
    "heuristics/completesol/beforepresol": True,
    "heuristics/completesol/maxunknownrate": 1.0,
    "heuristics/completesol/ignorecont": True,
}


# A goal-by-goal stage only ranks the goal atoms and hands on where it ends; the plan is validated and
# optimised whole later.  Two stages of task 4's first round held plans within 0.08 % at 1.2 s and took
# 21 and 24 s to close the rest, 45 of the cheapest-next plan's 52 s
STAGE_GAP = 1e-3


class Incumbent:
    """The cheapest plan cost known to the models of one proof, shared between their threads: each
    model's incumbents are offered here, and a cutoff model tightens its limit to it (:class:`_Cutoff`)."""

    def __init__(self, cost: float, stop: threading.Event):
        self.cost = cost
        self._halted = False
        self._stop = stop  # the solve's: the user's Ctrl-C
        self._lock = threading.Lock()

    def offer(self, cost: float) -> None:
        with self._lock:
            self.cost = min(self.cost, cost)

    def halt(self) -> None:
        """The main thread failed: the models beside it stop too."""
        self._halted = True

    @property
    def halted(self) -> bool:
        return self._halted or self._stop.is_set()


class _Progress(Eventhdlr):
    """Logs each new incumbent with the dual bound and gap as SCIP improves them (and offers it to
    ``live``, the proof's shared incumbent, when there is one)."""

    def __init__(self, live: Incumbent | None = None):
        self.live = live

    def eventinit(self):
        self.model.catchEvent(SCIP_EVENTTYPE.BESTSOLFOUND, self)

    def eventexit(self):
        self.model.dropEvent(SCIP_EVENTTYPE.BESTSOLFOUND, self)

    first: float | None = None  # SCIP seconds to the first incumbent

    def eventexec(self, event):
        m = self.model
        if m.getPrimalbound() >= 1e19:
            return
        if self.first is None:
            self.first = m.getSolvingTime()
        if self.live is not None:
            self.live.offer(m.getPrimalbound())
        log.info("  incumbent %.6g  bound %.6g  gap %.3g%%  (%.1f s)", m.getPrimalbound(), m.getDualbound(),
                 100 * m.getGap(), m.getSolvingTime())


class _Cutoff(Eventhdlr):
    """A cutoff model's objective limit, tightened to the shared incumbent as other models improve it.

    The schema skeleton's model runs beside the longer skeletons' cutoff models (four boxes: it finds
    81.26 after 22 s and 81.04 after 28 s, from a start of 89.76).  Each time a node is taken up, a
    cheaper shared incumbent becomes this model's limit (SCIP lets a limit be tightened while it
    solves): 'infeasible' then means no plan of this skeleton is cheaper than ``applied``.  At that
    cost the path bound may cover the skeleton (the model stops: nothing left to prove), leave so
    few orders of first times that a model over them only pays (``narrower``: it stops, and
    ``restart`` holds them), or make it the last model the proof needs (``extend``: its time limit
    becomes the solve's).
    """

    def __init__(self, live: Incumbent, cutoff: float, extend=None, covered: float = math.inf, narrower=None):
        self.live, self.applied, self.extend = live, cutoff, extend  # extend(cost): a later deadline, or None
        self.covered = covered  # at or below this cost the path bound covers the model's plans: it stops
        self.narrower = narrower  # narrower(cost): the fewer orders to start again over, or None
        self.restart: list | None = None  # the orders it stopped to start again over
        self.asked = cutoff  # the last cost narrower was asked about

    # a halt is also seen after each LP: a model's root node alone can take longer than 15 s (task 3's
    # 20-action skeleton ran on that long after a Ctrl-C when it was seen at nodes only)
    EVENTS = SCIP_EVENTTYPE.NODEFOCUSED | SCIP_EVENTTYPE.LPSOLVED

    def eventinit(self):
        self.model.catchEvent(self.EVENTS, self)

    def eventexit(self):
        self.model.dropEvent(self.EVENTS, self)

    def eventexec(self, event):
        if self.live.halted:
            self.model.interruptSolve()
            return
        cost = self.live.cost
        if self.narrower is not None and cost < self.asked * (1 - 1e-9):  # also in a long root: at each LP
            self.asked = cost
            self.restart = self.narrower(cost)
            if self.restart is not None:
                log.info("  at %.6g far fewer orders of first times are left: it starts again over them", cost)
                self.model.interruptSolve()
                return
        if event.getType() != SCIP_EVENTTYPE.NODEFOCUSED:
            return
        if cost < self.applied * (1 - 1e-9):
            self.model.setObjlimit(cost)
            self.applied = cost
            log.info("  cutoff tightened to %.6g by the shared incumbent", cost)
            if cost <= self.covered:
                log.info("  the path bound covers this skeleton at that cost: it stops")
                self.model.interruptSolve()
                return
            later = self.extend(cost) if self.extend is not None else None
            if later is not None:  # this model has become the last one the proof needs: all the time left
                m = self.model
                m.setParam("limits/time", max(1.0, m.getSolvingTime() + later - time.perf_counter()))


@dataclass
class Run:
    enc: Encoding
    status: str
    objective: float | None
    bound: float | None
    seconds: float
    encode_seconds: float
    size: dict[str, int]
    root_bound: float | None = None
    first_incumbent_s: float | None = None
    completed: tuple | None = None  # the start completed by the twin (level states, runs), if it was
    cutoff: float | None = None  # the objective limit in force at the end ('infeasible': nothing below it)
    restart: list | None = None  # a cutoff model stopped to start again over these orders (:class:`_Cutoff`)


def run(task, graph, T: int, objective: str, opts: Options, deadline: float | None,
        start: tuple | None = None, comp: Compression | None = None, slots: int | None = None,
        skeleton: list | None = None, around: tuple | None = None, cutoff: float | None = None,
        live: Incumbent | None = None, extend=None, covered: float = math.inf,
        first_orders: list | None = None, narrower=None, before=None, small: bool = False,
        below: float | None = None, window: tuple[range, set[int]] | None = None) -> Run:
    """One solve.  ``around`` (level states, runs of this model's shape) fixes the model's disjunctions
    to the ones that solution meets (:meth:`Encoding.fix_choices`); with ``window`` (levels, state
    columns) it fixes everything outside those levels instead, the disjunctions inside them left free
    (:meth:`Encoding.fix_outside`); with a ``cutoff`` only plans
    cheaper than it count ('infeasible': there is none).  ``below`` is that objective limit alone,
    the model's heuristics and node selection unchanged: it looks for a cheaper plan rather than
    proving there is none (a move of :mod:`gtpmip.solve.policy.order_search`).  ``live``: the proof's shared incumbent,
    offered this model's incumbents and, with a cutoff, followed by it (:class:`_Cutoff`, which
    takes ``extend``: the deadline a tighter cutoff earns, if any, ``covered``: the cost at which
    the path bound makes the model pointless, and ``narrower``: the orders of first times to start
    again over where a cost leaves far fewer than ``first_orders`` (:attr:`Encoding.first_orders`)).
    ``before``: called with the encoding once it is built; when it returns True (it holds a plan and
    the time is up), SCIP does not solve it and the model ends as at its time limit.  So it does when
    the deadline and ``BUILD_GRACE`` pass while it is built (:attr:`Encoding.unfinished`; for a model
    with a start or a cutoff, the deadline alone: the solve holds a plan), unless there is a hook
    (which reads the whole model) or it is ``small``: a goal-by-goal stage, built whole past its deadline
    (the stages left past the goal-by-goal plan's share must still be solved) and solved without cuts
    and with one round of nonlinear propagation.  A model holding a start is not solved either where
    its deadline has passed once the twin that completes its start (:func:`complete_start`) is done
    (SCIP's least second would be spent past it: task 3 at ``time_limit=30`` ended at 33.2 s, its full
    model built 1.2 s late and then solved), nor, built in more than ``BUILD_GRACE``, where that twin
    ran out of time or less time is left than its build took.  (A cutoff model built past its deadline
    ran SCIP's least second past it: task 3 at ``time_limit=3`` ended at 4.5 s, now at 3.1 s.)

    SCIP runs without the GIL (``optimizeNogil``), so another thread's model solves meanwhile."""
    t0 = time.perf_counter()
    # with a start or a cutoff the solve holds a plan without this model: past its deadline it is not
    # built on, nor solved (a model with neither may hold the only plan: it gets the grace and SCIP's second)
    held = start is not None or cutoff is not None
    built_by = None if small or before is not None or deadline is None else deadline + (0.0 if held else BUILD_GRACE)
    enc = Encoding(task, graph, T, objective, comp, slots, opts.order, opts.disc_sides, skeleton,
                   first_orders=first_orders, deadline=built_by)
    if enc.unfinished:
        built = time.perf_counter() - t0
        log.info("horizon %d: the time limit came while its model was built (%.1f s)", T, built)
        # no size: a part of the model (none of it past a deadline already gone) would read as the model's
        return Run(enc, "time_limit", None, None, 0.0, built, {}, cutoff=cutoff)
    if around is not None:
        if window is not None:
            enc.fix_outside(*around, *window)
        else:
            enc.fix_choices(*around)
    t1 = time.perf_counter()
    size = enc.size()
    log.info("horizon %d%s (%s objective): %d binaries, %d continuous, %d constraints", T,
             f", {slots} runs" if comp is not None else "", objective,
             size.binaries, size.continuous, size.constraints)
    if enc.infeasible_reason:
        return Run(enc, "infeasible", None, None, 0.0, t1 - t0, size.as_dict(), cutoff=cutoff)

    def unsolved(completed: tuple | None = None) -> Run:
        """This model ended as at its time limit, SCIP not having solved it."""
        return Run(enc, "time_limit", None, None, 0.0, t1 - t0, size.as_dict(), completed=completed, cutoff=cutoff)

    # the user stopped the solve, or the caller has its answer: this model ends as at its time limit, unsolved
    if (before is not None and before(enc)) or opts.stop.is_set():
        return unsolved()
    m = enc.model
    if opts.verbose:
        m.hideOutput(False)
    m.setParam("limits/gap", STAGE_GAP if small else OPTIMALITY_GAP if opts.gap is None else opts.gap)
    set_tolerances(m, objective, comp, skeleton)
    m.setHeuristics(SCIP_PARAMSETTING.FAST)  # sub-NLP heuristics dominated the time on small models
    m.setParam("heuristics/completesol/freq", 0)  # FAST turns off completing a MIP start: keep it
    if start is not None:
        # Randomized rounding looks for a first plan, which a start already is, and it does not watch
        # the clock: in 19 boxes' full model (115k rows after presolve, 367k cliques) its one call at the
        # root took 59 s, and the solve ended 15-50 s past its time limit (scaling.py: 310.8 / 342.6 s)
        m.setParam("heuristics/randrounding/freq", -1)
    # A cutoff model (a longer skeleton, :func:`gtpmip.solve.policy.free_order.by_lengths`) is an infeasibility proof with a weak root
    # bound either way (four boxes, ten non-motion actions: 6.4 with cuts, 0.9 without, against the
    # cutoff 81.04): separating there costs more than it prunes, 69 s against 44 s to 'infeasible'
    # A goal-by-goal stage (small) is solved in tenths of a second, and cuts and repeated propagation of
    # its nonlinear rows were most of that: without them the 31 stages of 30 boxes of task 2 took 3.3 s
    # of SCIP, not 6.2 s (greedy 8.4 s -> 5.4 s, the same plan to 1e-6; 19 boxes 3.9 s -> 3.0 s)
    m.setSeparating(SCIP_PARAMSETTING.OFF if cutoff is not None or small else SCIP_PARAMSETTING.FAST)
    if small:
        m.setParam("constraints/nonlinear/maxproprounds", 1)
    if cutoff is not None:
        # and its heuristics look for plans it is there to rule out (39-42 s against 44-48 s); off, it
        # calls no NLP solver, so it may run beside another model (Ipopt's MUMPS is not thread-safe).
        # Every node above the cutoff must be closed in any order: depth first, with the least LP
        # restarts, did it in 47-48 s against 56 s (three settings of the branching rule each way),
        # and four boxes went from 64 s to 54 s (medians of 3, side by side with the schema model)
        m.setHeuristics(SCIP_PARAMSETTING.OFF)
        m.setParam("nodeselection/dfs/stdpriority", DEPTH_FIRST)
        m.setObjlimit(cutoff)
    elif below is not None:
        m.setObjlimit(below)
    if opts.threads > 1:
        m.setParam("lp/threads", opts.threads)
    progress = _Progress(live)
    m.includeEventhdlr(progress, "gtpmip_progress", "logs incumbents")
    limit = _Cutoff(live, cutoff, extend, covered, narrower) if live is not None and cutoff is not None else None
    if limit is not None:
        m.includeEventhdlr(limit, "gtpmip_cutoff", "follows the shared incumbent")
    completed, out_of_time = None, False
    if start is not None:
        completed, out_of_time = complete_start(enc, task, graph, T, objective, opts, deadline, comp, slots, start,
                                                skeleton, around)
        left = math.inf if deadline is None else deadline - time.perf_counter()
        if left <= 0 or (t1 - t0 > BUILD_GRACE and (out_of_time or left < t1 - t0)):
            # A large model would end the solve late with nothing better than the start it holds.  Where
            # its twin ran out of time, SCIP would complete the start itself first (completesol), the same
            # search with the same discrete part fixed: 30 boxes' full model (328k rows) spent all its 101 s
            # there, found nothing, and ended 2.1 s past its limit.  And SCIP's presolve checks the clock
            # rarely and takes about as long as the build: that model (built in 37 s) given its last 2 s
            # ended the solve 4.5 s late
            log.info("horizon %d: %s: not solved", T, "past its deadline" if left <= 0 else
                     "its twin ran out of time completing the start" if out_of_time
                     else f"{left:.1f} s left, less than its model's build ({t1 - t0:.1f} s)")
            return unsolved(completed)
    if start is not None and completed is None:
        for param, value in START_SETTINGS.items():
            m.setParam(param, value)
        enc.set_start(*start)
    if deadline is not None:  # after completing the start, whose twin solve takes its share of the time
        m.setParam("limits/time", max(1.0, deadline - time.perf_counter()))
    with soplex_filtered(opts.filter_stderr and not opts.verbose):
        solved = optimize(m, opts.stop)  # a Ctrl-C sets opts.stop: the models beside stop, and no other starts
    if not solved:
        return unsolved(completed)
    seconds = m.getSolvingTime()
    scip = m.getStatus()
    has_sol = m.getNSols() > 0
    if scip == "gaplimit" and m.getGap() <= OPTIMALITY_GAP:
        scip = "optimal"
    status = {"optimal": "optimal", "infeasible": "infeasible", "gaplimit": "feasible"}.get(
        scip, "time_limit" if scip in ("timelimit", "userinterrupt", "nodelimit", "sollimit") else scip)
    if status == "optimal" and not has_sol:
        status = "infeasible"
    obj = m.getObjVal() if has_sol else None
    bound = m.getDualbound() if has_sol or status == "time_limit" else None
    root = m.getDualboundRoot() if m.getNNodes() > 0 else None
    root = root if root is not None and abs(root) < 1e19 else None  # SCIP's infinity: solved in presolve
    first = 0.0 if start is not None and has_sol and progress.first is None else progress.first
    return Run(enc, status, obj, bound, seconds, t1 - t0, size.as_dict(), root, first, completed,
               cutoff if limit is None else limit.applied, None if limit is None else limit.restart)


# past its deadline a model is still built for this long, as SCIP still solves it for its least time
# limit (one second): a model built just past its deadline keeps its second, as before the cut (a
# three-box schema model at time_limit=2.5 gave its bound so), and one of 25 s stops there
BUILD_GRACE = 1.0
DEPTH_FIRST = 1_000_000  # above every other node selector's standard priority (SCIP's largest is 200,000)


# a loose model's twin, second try: six boxes' schema model got a completed start 1.0e-6 over a run's
# control bound from its twin at 1e-6, and SCIP dropped it (no plan in 25 s); always at 1e-7, paper
# mode's 30-box twin completed a start that SCIP then did not improve to optimal within 60 s
TWIN_FEASTOL = 1e-7
TWIN_SHARE = 0.2  # of the time left, for each twin solve: a start's completion, or its re-timing


def set_tolerances(m, objective: str, comp, skeleton, twin: bool = False) -> None:
    """``SCIP_SETTINGS`` on a model, less what :func:`_loose` models and a skeleton's twin leave at
    SCIP's defaults (see :func:`complete_start`)."""
    for param, value in SCIP_SETTINGS.items():
        if param == "numerics/feastol" and _loose(objective, comp, skeleton):
            continue
        if param == "constraints/nonlinear/varboundrelax" and twin and skeleton is not None:
            continue
        m.setParam(param, value)


def _loose(objective: str, comp, skeleton) -> bool:
    """Models solved at SCIP's default feasibility tolerance (1e-6) rather than 1e-8.

    A compressed count model only sizes the horizon: at 1e-8 its LP tolerance thrashed (10 s and
    thousands of SoPlex lines on two boxes).  A skeleton's objective model is a handful of run
    lengths under cones, and at 1e-8 SCIP's LP ran into numerical trouble at every node (task 1:
    gap 0.75 % after 40 s, against optimal in 0.4 s at 1e-6); its plan still goes through the
    validator, the tolerance repair and the cvxpy cross-check.  A skeleton's count model stays at
    1e-8, so that its horizon also holds in the looser objective model.
    """
    if skeleton is not None:
        return objective != "count"
    return objective == "count" and comp is not None


def complete_start(enc: Encoding | None, task, graph, T, objective, opts: Options, deadline, comp, slots, start,
                   skeleton, around) -> tuple[tuple | None, bool]:
    """Complete a start in a twin model with its discrete part fixed (quick), and give that to SCIP.

    SCIP's own completion of a partial start runs after presolving, which on large models can use
    the whole time limit; a complete solution is checked at once, so the solve holds the start's
    plan from its first second.  Returns the completed plan (level states, runs) or None, and
    whether the twin ran out of its time with none.  ``enc`` None: no model is to hold it, the plan
    is all that is wanted (:func:`gtpmip.solve.policy.starts.better_start`'s re-timing).

    A model that keeps a solution's choices (``around``: one sequence's, :func:`gtpmip.solve.policy.free_order._sequence_model`)
    first has its start re-timed (:func:`gtpmip.solve.policy.rounding.retimed`), and that is completed where it
    is cheaper than the start: 30 boxes of task 2 from the cheapest-next plan, 600.34 in 8 s,
    where SCIP's branching on the run lengths reached it in some runs and 738.50 in another.
    """
    # A count is the run lengths, fixed with the rest: the start's own choices lose nothing, and left free
    # they keep the twin a MIP (where on the letter each box goes: 30 boxes of task 2 in their listed
    # order, slots free, found none in the twin's share from the goal-by-goal plan)
    def twin_fixing(choices: tuple | None):
        return lambda: _twin(enc, task, graph, T, objective, opts, comp, slots, skeleton, choices)

    twin = twin_fixing(start if around is None and objective == "count" else around)

    if around is not None and comp is not None and objective != "count":
        share = None if deadline is None else time.perf_counter() + TWIN_SHARE * (deadline - time.perf_counter())
        with soplex_filtered(opts.filter_stderr):
            got = retimed(task, comp, twin, start, share, opts.stop)
        if got is not None:
            completed, _ = _completed(enc, twin, objective, comp, skeleton, deadline, opts, got[0])
            before, after = start_cost(task, start), math.inf if completed is None else start_cost(task, completed)
            if after < before:
                log.info("the start re-timed: %.6g -> %.6g (relaxed %.6g)", before, after, got[1])
                return completed, False
    completed, out_of_time = _completed(enc, twin, objective, comp, skeleton, deadline, opts, start)
    if completed is None and out_of_time and around is None and skeleton is not None:
        # A sequence's twin with its choices free is a MIP still (where on the letter each box goes, slots
        # free: 30 boxes of task 2 in their listed order found none in its share, and SCIP then found no
        # plan in 40 s); with the start's own choices it is convex.  Only a sequence's model: its size is
        # a sequence's, where a full model whose twin runs out of time is not solved at all (below)
        log.info("completing the start again with its own choices fixed")
        return _completed(enc, twin_fixing(start), objective, comp, skeleton, deadline, opts, start)
    return completed, out_of_time


def _twin(enc: Encoding | None, task, graph, T, objective, opts: Options, comp, slots, skeleton,
          around) -> Encoding | None:
    """A second encoding of ``enc``'s model (None: of the model these arguments give), its choices
    fixed as ``around``'s; None where the time limit came while it was built."""
    twin = Encoding(task, graph, T, objective, comp, slots, opts.order, opts.disc_sides, skeleton,
                    first_orders=None if enc is None else enc.first_orders,
                    deadline=None if enc is None else enc.deadline)
    if twin.unfinished:
        log.info("the start could not be completed: the time limit came while its twin was built")
        return None
    if around is not None:
        twin.fix_choices(*around)
    # the model's own tolerances: a start it accepts completes
    set_tolerances(twin.model, objective, comp, skeleton, twin=True)
    return twin


def _completed(enc: Encoding | None, twin, objective, comp, skeleton, deadline, opts: Options,
               start: tuple) -> tuple[tuple | None, bool]:
    """:func:`complete_start`'s completion of one start in a twin (``twin()`` builds one), given to
    ``enc`` where it meets that model's tolerance (where there is one).

    A skeleton's twin keeps SCIP's default bound relaxation: with the absolute one of
    ``SCIP_SETTINGS`` the twin of task 1's start sequence (free order, paper mode's run lengths)
    found nothing in 20 s, against its optimum in 0.22 s without.
    """
    for tight in (False, True) if _loose(objective, comp, skeleton) else (False,):
        tw = twin()
        if tw is None:
            return None, True
        tw.fix_discrete(*start)
        tm = tw.model
        if tight:
            tm.setParam("numerics/feastol", TWIN_FEASTOL)
        if deadline is not None:
            tm.setParam("limits/time", max(1.0, TWIN_SHARE * (deadline - time.perf_counter())))
        with soplex_filtered(opts.filter_stderr):
            if not optimize(tm, opts.stop):
                return None, False  # the solve was stopped: its model will not start either
        if tm.getNSols() == 0:
            log.info("the start could not be completed with its discrete part fixed (%s)", tm.getStatus())
            return None, tm.getStatus() == "timelimit"
        best = tm.getBestSol()
        if enc is None or enc.set_complete_start([tm.getSolVal(best, v) for v in tm.getVars()]):
            return tw.read_runs(best), False
        log.info("the completed start misses the model's tolerance%s", "" if tight else ": again, tighter")
    return None, False
