"""Solving: horizon policy, SCIP parameters and status, plan extraction, validation, cvxpy cross-check.

Horizon policy (default).  Every model allows idle steps, so the model at
horizon T contains every plan with at most T actions.  The graph's first goal
level T0 is a lower bound on the number of actions, so:

1. solve at T0 with the problem's objective; if it is feasible, T0 is the
   smallest feasible horizon and we are done;
2. otherwise grow T geometrically (x1.5) solving *feasibility* models whose
   objective is the number of actions, until one is feasible (or the graph's
   ``max_levels`` is passed).  Its optimum k* is the smallest feasible horizon
   (an idle step can always be dropped), found with one infeasible solve per
   growth step instead of one per horizon;
3. solve at k* with the problem's objective, starting from the plan of step 2.

``extra_levels=k`` solves the last model at k* + k instead, which can only
lower a motion cost (more, shorter steps).  ``horizon=T`` skips the search.

Compressed motion has its own policy (:func:`_solve_runs`; when the symbols
force one action sequence, :func:`_solve_skeleton`), and so do pure STRIPS
tasks (:mod:`solve.strips`: ascending feasibility tests).  With a free order,
:func:`_optimise` first solves the shortest schema skeleton, re-optimises the
start's own sequence, and tries to prove the incumbent by lengths (one bound
per number of non-motion actions, :func:`_by_lengths`; their cutoff models run
meanwhile in a second thread, :func:`_skeletons_solved`) before the full model,
which is skipped where those skeletons hold every plan and used the time limit;
every plan's bound is at least the path bound (:mod:`solve.path_bound`).
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import logging
import math
import os
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from pyscipopt import SCIP_EVENTTYPE, SCIP_PARAMSETTING, Eventhdlr

from dsl.errors import GtpmipError
from dsl.ir import ProblemIR
from hfg.graph import build_graph
from hfg.landmarks import action_landmarks
from hfg.ground import GroundTask, ground

from .compress import Compression, analyse, compressed_task, expand, length, runs_of
from .encode import Encoding
from .greedy import greedy_plan
from .interrupt import optimize, stop_on_ctrl_c
from .order_bound import OrderBound, order_bound
from .order_search import search_orders, sequence_of
from .path_bound import PathBound, path_bound
from .plan import STOPPED, Plan, build_plan, gap_of
from .rounding import retimed, rounded_plan
from .skeleton import Skeleton, forced_skeleton, schema_skeletons, skeleton_along
from .strips import is_strips
from .strips import search as strips_search
from .validate import objective_value, read_steps, validate

log = logging.getLogger("gtpmip")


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
# "optimal" means proven within this relative gap (the cvxpy cross-check's tolerance too): with cone
# constraints SCIP's incumbents sit about 1e-6 above the optimum (feasibility tolerance), and closing
# the rest took 8 of 11 s on two boxes of the letter M.
OPTIMALITY_GAP = 1e-5
# A goal-by-goal stage only ranks the goal atoms and hands on where it ends; the plan is validated and
# optimised whole later.  Two stages of task 4's first round held plans within 0.08 % at 1.2 s and took
# 21 and 24 s to close the rest, 45 of the cheapest-next plan's 52 s
STAGE_GAP = 1e-3
POLISH_TOL = 1e-5  # relative agreement of the MICP and the cvxpy re-optimisation


class SolverError(GtpmipError):
    """The solver returned a plan that does not validate: a bug, reported loudly."""


@dataclass
class Options:
    horizon: int | None = None
    extra_levels: int = 0
    time_limit: float | None = None
    gap: float | None = None
    threads: int = 1
    verbose: bool = False
    max_levels: int = 500
    backend: str = "auto"
    polish: bool = True
    compress: bool = True
    extra_slots: int = 0
    order: str = "free"
    greedy_free: bool = True  # with a free order, also build the cheapest-next goal-by-goal plan
    start: Any = None  # a valid plan (Plan or its dict) of this problem: its horizon and a MIP start
    disc_sides: int | None = None  # switched disc guards as inscribed polygons (see Encoding._inner_polygon)
    skeleton: bool = True  # when the symbols force one action sequence, solve its model alone (solve.skeleton)
    # with a free order (and skeleton on), search the order of objects first (solve.order_search)
    order_search: bool = True
    # with a free order (and skeleton on), bound the lengths by orders with the objects apart (solve.order_bound)
    order_bound: bool = True
    # and restrict each skeleton's model to the orders of first times that bound leaves below the incumbent
    first_orders: bool = True
    # models solved at once (the proof by lengths' cutoff models beside the schema skeleton's); None:
    # two where the machine has two cores or more
    jobs: int | None = None
    # set when the user's Ctrl-C stops a model: the solve then starts no other and returns its best plan
    stop: threading.Event = dataclasses.field(default_factory=threading.Event, init=False, repr=False,
                                              compare=False)


class _Incumbent:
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

    def __init__(self, live: _Incumbent | None = None):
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

    def __init__(self, live: _Incumbent, cutoff: float, extend=None, covered: float = math.inf, narrower=None):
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
class _Run:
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


def _run(task, graph, T: int, objective: str, opts: Options, deadline: float | None,
         start: tuple | None = None, comp: Compression | None = None, slots: int | None = None,
         skeleton: list | None = None, around: tuple | None = None, cutoff: float | None = None,
         live: _Incumbent | None = None, extend=None, covered: float = math.inf,
         first_orders: list | None = None, narrower=None, before=None, small: bool = False) -> _Run:
    """One solve.  ``around`` (level states, runs of this model's shape) fixes the model's disjunctions
    to the ones that solution meets (:meth:`Encoding.fix_choices`); with a ``cutoff`` only plans
    cheaper than it count ('infeasible': there is none).  ``live``: the proof's shared incumbent,
    offered this model's incumbents and, with a cutoff, followed by it (:class:`_Cutoff`, which
    takes ``extend``: the deadline a tighter cutoff earns, if any, ``covered``: the cost at which
    the path bound makes the model pointless, and ``narrower``: the orders of first times to start
    again over where a cost leaves far fewer than ``first_orders`` (:attr:`Encoding.first_orders`)).
    ``before``: called with the encoding once it is built; when it returns True (it holds a plan and
    the time is up), SCIP does not solve it and the model ends as at its time limit.  So it does when
    the deadline and ``BUILD_GRACE`` pass while it is built (:attr:`Encoding.unfinished`), unless there
    is a hook (which reads the whole model) or it is ``small``: a goal-by-goal stage, built whole past
    its deadline (the stages left past the goal-by-goal plan's share must still be solved) and solved
    without cuts and with one round of nonlinear propagation.  A model holding a start, built in more
    than ``BUILD_GRACE``, is not solved either where the twin that completes its start
    (:func:`_complete_start`) ran out of time, or where less time is left than its build took.

    SCIP runs without the GIL (``optimizeNogil``), so another thread's model solves meanwhile."""
    t0 = time.perf_counter()
    built_by = None if small or before is not None or deadline is None else deadline + BUILD_GRACE
    enc = Encoding(task, graph, T, objective, comp, slots, opts.order, opts.disc_sides, skeleton,
                   first_orders=first_orders, deadline=built_by)
    if enc.unfinished:
        built = time.perf_counter() - t0
        log.info("horizon %d: the time limit came while its model was built (%.1f s)", T, built)
        return _Run(enc, "time_limit", None, None, 0.0, built, enc.size().as_dict(), cutoff=cutoff)
    if around is not None:
        enc.fix_choices(*around)
    t1 = time.perf_counter()
    size = enc.size()
    log.info("horizon %d%s (%s objective): %d binaries, %d continuous, %d constraints", T,
             f", {slots} runs" if comp is not None else "", objective,
             size.binaries, size.continuous, size.constraints)
    if enc.infeasible_reason:
        return _Run(enc, "infeasible", None, None, 0.0, t1 - t0, size.as_dict(), cutoff=cutoff)
    # the user stopped the solve, or the caller has its answer: this model ends as at its time limit, unsolved
    if (before is not None and before(enc)) or opts.stop.is_set():
        return _Run(enc, "time_limit", None, None, 0.0, t1 - t0, size.as_dict(), cutoff=cutoff)
    m = enc.model
    if opts.verbose:
        m.hideOutput(False)
    m.setParam("limits/gap", STAGE_GAP if small else OPTIMALITY_GAP if opts.gap is None else opts.gap)
    _set_tolerances(m, objective, comp, skeleton)
    m.setHeuristics(SCIP_PARAMSETTING.FAST)  # sub-NLP heuristics dominated the time on small models
    m.setParam("heuristics/completesol/freq", 0)  # FAST turns off completing a MIP start: keep it
    if start is not None:
        # Randomized rounding looks for a first plan, which a start already is, and it does not watch
        # the clock: in 19 boxes' full model (115k rows after presolve, 367k cliques) its one call at the
        # root took 59 s, and the solve ended 15-50 s past its time limit (scaling.py: 310.8 / 342.6 s)
        m.setParam("heuristics/randrounding/freq", -1)
    # A cutoff model (a longer skeleton, :func:`_by_lengths`) is an infeasibility proof with a weak root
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
    if opts.threads > 1:
        m.setParam("lp/threads", opts.threads)
    progress = _Progress(live)
    m.includeEventhdlr(progress, "gtpmip_progress", "logs incumbents")
    limit = _Cutoff(live, cutoff, extend, covered, narrower) if live is not None and cutoff is not None else None
    if limit is not None:
        m.includeEventhdlr(limit, "gtpmip_cutoff", "follows the shared incumbent")
    completed, out_of_time = None, False
    if start is not None:
        completed, out_of_time = _complete_start(enc, task, graph, T, objective, opts, deadline, comp, slots, start,
                                                 skeleton, around)
        left = math.inf if deadline is None else deadline - time.perf_counter()
        if t1 - t0 > BUILD_GRACE and (out_of_time or left < t1 - t0):
            # A large model would end the solve late with nothing better than the start it holds.  Where
            # its twin ran out of time, SCIP would complete the start itself first (completesol), the same
            # search with the same discrete part fixed: 30 boxes' full model (328k rows) spent all its 101 s
            # there, found nothing, and ended 2.1 s past its limit.  And SCIP's presolve checks the clock
            # rarely and takes about as long as the build: that model (built in 37 s) given its last 2 s
            # ended the solve 4.5 s late
            log.info("horizon %d: %s: not solved", T, "its twin ran out of time completing the start" if out_of_time
                     else f"{left:.1f} s left, less than its model's build ({t1 - t0:.1f} s)")
            return _Run(enc, "time_limit", None, None, 0.0, t1 - t0, size.as_dict(), completed=completed,
                        cutoff=cutoff)
    if start is not None and completed is None:
        for param, value in START_SETTINGS.items():
            m.setParam(param, value)
        enc.set_start(*start)
    if deadline is not None:  # after completing the start, whose twin solve takes its share of the time
        m.setParam("limits/time", max(1.0, deadline - time.perf_counter()))
    with _soplex_filtered(not opts.verbose):
        optimize(m, opts.stop)  # a Ctrl-C sets opts.stop: the models beside stop, and no other starts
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
    return _Run(enc, status, obj, bound, seconds, t1 - t0, size.as_dict(), root, first, completed,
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


def _set_tolerances(m, objective: str, comp, skeleton, twin: bool = False) -> None:
    """``SCIP_SETTINGS`` on a model, less what :func:`_loose` models and a skeleton's twin leave at
    SCIP's defaults (see :func:`_complete_start`)."""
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


def _complete_start(enc: Encoding, task, graph, T, objective, opts: Options, deadline, comp, slots, start,
                    skeleton, around) -> tuple[tuple | None, bool]:
    """Complete a start in a twin model with its discrete part fixed (quick), and give that to SCIP.

    SCIP's own completion of a partial start runs after presolving, which on large models can use
    the whole time limit; a complete solution is checked at once, so the solve holds the start's
    plan from its first second.  Returns the completed plan (level states, runs) or None, and
    whether the twin ran out of its time with none.

    A model that keeps a solution's choices (``around``: one sequence's, :func:`_sequence_model`)
    first has its start re-timed (:func:`solve.rounding.retimed`), and that is completed where it
    is cheaper than the start: 30 boxes of task 2 from the cheapest-next plan, 600.34 in 8 s,
    where SCIP's branching on the run lengths reached it in some runs and 738.50 in another.
    """
    def twin() -> Encoding | None:
        return _twin(enc, task, graph, T, objective, opts, comp, slots, skeleton, around)

    if around is not None and comp is not None and objective != "count":
        share = None if deadline is None else time.perf_counter() + TWIN_SHARE * (deadline - time.perf_counter())
        with _soplex_filtered():
            got = retimed(task, comp, twin, start, share, opts.stop)
        if got is not None:
            completed, _ = _completed(enc, twin, objective, comp, skeleton, deadline, opts, got[0])
            before, after = _cost(task, start), math.inf if completed is None else _cost(task, completed)
            if after < before:
                log.info("the start re-timed: %.6g -> %.6g (relaxed %.6g)", before, after, got[1])
                return completed, False
    return _completed(enc, twin, objective, comp, skeleton, deadline, opts, start)


def _twin(enc: Encoding, task, graph, T, objective, opts: Options, comp, slots, skeleton, around) -> Encoding | None:
    """A second encoding of ``enc``'s model, its choices fixed as ``around``'s; None where the time
    limit came while it was built."""
    twin = Encoding(task, graph, T, objective, comp, slots, opts.order, opts.disc_sides, skeleton,
                    first_orders=enc.first_orders, deadline=enc.deadline)
    if twin.unfinished:
        log.info("the start could not be completed: the time limit came while its twin was built")
        return None
    if around is not None:
        twin.fix_choices(*around)
    # the model's own tolerances: a start it accepts completes
    _set_tolerances(twin.model, objective, comp, skeleton, twin=True)
    return twin


def _completed(enc: Encoding, twin, objective, comp, skeleton, deadline, opts: Options,
               start: tuple) -> tuple[tuple | None, bool]:
    """:func:`_complete_start`'s completion of one start in a twin (``twin()`` builds one), given to
    ``enc`` where it meets that model's tolerance.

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
        with _soplex_filtered():
            optimize(tm, opts.stop)
        if tm.getNSols() == 0:
            log.info("the start could not be completed with its discrete part fixed (%s)", tm.getStatus())
            return None, tm.getStatus() == "timelimit"
        best = tm.getBestSol()
        if enc.set_complete_start([tm.getSolVal(best, v) for v in tm.getVars()]):
            return tw.read_runs(best), False
        log.info("the completed start misses the model's tolerance%s", "" if tight else ": again, tighter")
    return None, False


def _trim(states: np.ndarray, steps: list, idle_free: bool) -> tuple[np.ndarray, int]:
    """Drop trailing idle steps (when idling is free) so the horizon is the number of steps used."""
    if not idle_free:
        return states, len(states) - 1
    T = (max(t for t, _, _ in steps) + 1) if steps else 0
    return states[:T + 1], T


def solve(problem, **options: Any) -> Plan:
    """Plan a problem (a :class:`dsl.model.Problem` or a :class:`dsl.ir.ProblemIR`) with one MICP.

    Options: ``horizon``, ``extra_levels``, ``time_limit`` (s, whole process), ``gap``,
    ``threads``, ``verbose`` (SCIP's log), ``max_levels``, ``backend`` ("auto"/"jax"/"numpy"),
    ``polish`` (cvxpy cross-check of the continuous part), ``compress``, ``order`` ("free"/"fixed"),
    ``start`` (a plan), ``disc_sides`` (disc guards as inscribed polygons: fast, not certified),
    ``skeleton`` (solve a forced action sequence's model alone, :mod:`solve.skeleton`; default on),
    ``jobs`` (models solved at once in threads; default two on two cores or more), ``order_search``
    (with a free order, a local search over the order of objects gives the models their start:
    :mod:`solve.order_search`; default on), ``order_bound`` (with a free order, a bound over the
    orders of the objects with their placements apart: :mod:`solve.order_bound`; default on).
    Returns a validated :class:`Plan`.  A Ctrl-C ends the solve (:mod:`solve.interrupt`): no other
    model starts, and the best plan found by then comes back with status ``time_limit`` and a message
    that says so (:attr:`Plan.stopped`); a second one outside SCIP raises ``KeyboardInterrupt``.
    """
    ir: ProblemIR = getattr(problem, "ir", problem)
    opts = Options(**options)
    if opts.disc_sides is not None and opts.disc_sides < 3:
        raise ValueError(f"disc_sides={opts.disc_sides}: an inscribed polygon needs at least 3 sides")
    if opts.jobs is not None and opts.jobs < 1:
        raise ValueError(f"jobs={opts.jobs}: at least one model must be solved at a time")
    t_start = time.perf_counter()
    task = ground(ir)
    with stop_on_ctrl_c(opts.stop):
        plan = _solve(ir, task, opts, t_start)
    if opts.stop.is_set():  # what ended the solve (the models after the Ctrl-C were not solved)
        plan.message = STOPPED + ": " + (
            "the best plan found by then" if plan.objective is not None else "no plan had been found by then")
    return _exact_guards(ir, task, plan, opts.disc_sides) if opts.disc_sides and plan.steps else plan


def _solve(ir: ProblemIR, task: GroundTask, opts: Options, t_start: float) -> Plan:
    deadline = t_start + opts.time_limit if opts.time_limit else None
    timing: dict[str, float] = {"ground": task.seconds}
    graph = build_graph(task, max_levels=opts.max_levels, backend=_backend(task, opts.backend))
    timing["graph"] = graph.seconds
    log.info("graph: %d levels, first goal level %s", len(graph.levels), graph.first_goal_level)
    base = dict(domain=ir.domain.name, problem=ir.name)
    if opts.horizon is None and graph.first_goal_level is None:
        return Plan(**base, status="infeasible", objective=None, bound=None, gap=None, horizon=0,
                    timing_s=_total(timing, t_start), message=f"no plan: {graph.unsolvable_reason}",
                    validation={"valid": False, "errors": []})
    if is_strips(task) and opts.horizon is None and opts.extra_levels == 0:
        return _solve_strips(task, graph, opts, deadline, timing, t_start, ir)
    main_objective = "count" if ir.objective.stage is None and not _has_costs(task) else "problem"
    comp, why = analyse(task) if opts.compress else (None, "compression turned off")
    if comp is not None:
        return _solve_runs(task, graph, comp, main_objective, opts, deadline, timing, t_start, ir)
    log.info("no compressed motion: %s", why)
    if opts.horizon is not None:
        run = _run(task, graph, opts.horizon, main_objective, opts, deadline)
        return _finish(task, run, f"fixed by the caller (horizon={opts.horizon})", timing, t_start, opts, ir)
    T0 = graph.first_goal_level
    T = T0 + opts.extra_levels
    run = _run(task, graph, T, main_objective, opts, deadline)
    reason = f"the graph's first goal level {T0}" + (f" + {opts.extra_levels} extra" if opts.extra_levels else "")
    if run.status != "infeasible" or run.enc.permanent:
        return _finish(task, run, reason, timing, t_start, opts, ir)
    spent = [run]
    grown, why = _grow(task, graph, T, opts, deadline, spent)
    if grown is None:
        status = "infeasible" if why.startswith("infeasible") else "time_limit"
        return Plan(**base, status=status, objective=None, bound=None, gap=None, horizon=T,
                    timing_s=_total(_add_runs(timing, spent), t_start), message=f"no plan: the MICP was {why}",
                    horizon_reason=reason)
    states, runs = grown.enc.read_runs()
    k = len(runs)
    proven = "the fewest" if grown.status == "optimal" else "at most"
    reason = (f"the graph's first goal level {T0} is infeasible; feasible at {grown.enc.T}, where {proven} "
              f"actions is {k}")
    if main_objective == "count" and opts.extra_levels == 0:
        return _finish(task, grown, reason, _add_runs(timing, spent[:-1]), t_start, opts, ir)
    order = sorted(runs, key=lambda s: s[0])
    start = (states[[0] + [t + 1 for t, *_ in order]], [(i, a, u, 1) for i, (_, a, u, _) in enumerate(order)])
    run = _run(task, graph, k + opts.extra_levels, main_objective, opts, deadline,
               start)
    return _finish(task, run, reason, _add_runs(timing, spent), t_start, opts, ir)


def _exact_guards(ir: ProblemIR, task: GroundTask, plan: Plan, sides: int) -> Plan:
    """A plan solved with inscribed polygons: re-optimise its sequence with the exact discs (cvxpy).

    SCIP's status and bound are those of the polygon problem, whose optimum is at or above the exact
    one, so they certify nothing about the exact problem: the plan is ``feasible`` with no bound, and
    ``checks["polygon"]`` keeps what SCIP proved.  The sequence's exact continuous optimum replaces the
    plan's when it validates (never dearer: the polygon plan is feasible for the exact problem).
    """
    inner = dict(sides=sides, status=plan.status, objective=plan.objective, bound=plan.bound)
    got = _reoptimised(task, ir, plan, status="feasible", bound=None)
    if got is not None and got[1].valid and got[0].objective < plan.objective:
        better = got[0]
        better.validation = {"valid": True, "errors": []}
        better.timing_s, better.checks = plan.timing_s, dict(plan.checks)
        plan = better
    plan.status = "feasible" if plan.status == "optimal" else plan.status
    plan.bound = plan.gap = None
    plan.checks["polygon"] = inner
    return plan


def _solve_strips(task, graph, opts: Options, deadline, timing, t_start, ir) -> Plan:
    """Pure STRIPS tasks: ascending feasibility tests (:mod:`solve.strips`), the plan validated."""
    found = strips_search(task, graph, deadline, opts.max_levels, opts.verbose)
    timing["greedy"] = round(found.greedy_seconds, 4)
    timing["encode"] = sum(t.encode_seconds for t in found.tests)
    timing["solve"] = sum(t.solve_seconds for t in found.tests)
    size = found.tests[-1].size if found.tests else None
    log.info("strips: %d feasibility tests, %s", len(found.tests), found.reason)
    base = dict(domain=ir.domain.name, problem=ir.name)
    if found.actions is None:
        return Plan(**base, status=found.status, objective=None, gap=None,
                    bound=None if found.status == "infeasible" else float(found.lower),
                    horizon=found.lower, timing_s=_total(timing, t_start), model=size,
                    message=f"no plan: {found.reason}", horizon_reason=found.reason)
    T = len(found.actions)
    states = np.zeros((T + 1, 0))
    steps = [(t, a, np.zeros(0)) for t, a in enumerate(found.actions)]
    plan = build_plan(task, states, steps, status=found.status, objective=float(T), bound=float(found.lower),
                      horizon=T, model=size, horizon_reason=found.reason)
    plan.checks["feasibility_tests"] = [[t.T, t.status] for t in found.tests]
    _record_check(plan, validate(ir, plan))
    plan.timing_s = _total(timing, t_start)
    return plan


def _solve_runs(task, graph, comp: Compression, objective: str, opts: Options, deadline, timing, t_start, ir) -> Plan:
    """The horizon policy for compressed motion (see :mod:`solve.compress`).

    Levels are runs.  The compressed graph (runs of up to K unit steps) gives the fewest runs S0
    that can reach the goal; S starts at the larger of S0 and a run before each landmark action and
    one at the end.  A plan built goal by goal (:mod:`solve.greedy`) is the first valid plan and the
    MIP start.  A count model at S runs (grown x1.5 while infeasible) finds the fewest unit steps T*
    over plans of at most S runs (or, in its time share, the fewest it finds); the problem's
    objective is then minimised at horizon T* (plus ``extra_levels``) with S runs, starting from that
    plan, over the compressed graph rebuilt for runs of at most T* steps (tighter bounds).
    ``horizon=T`` skips the count model; ``start=plan`` uses that plan's horizon and starts from it.
    """
    base = dict(domain=ir.domain.name, problem=ir.name)
    spent: list = []
    K = opts.horizon or opts.max_levels
    cgraph = _compressed_graph(task, comp, K, opts, timing)
    if cgraph.first_goal_level is None:
        return Plan(**base, status="infeasible", objective=None, bound=None, gap=None, horizon=0,
                    timing_s=_total(timing, t_start), message=f"no plan: {cgraph.unsolvable_reason}")
    sk = forced_skeleton(task, comp, opts.order) if opts.skeleton else None
    if sk is not None:
        return _solve_skeleton(task, comp, sk, objective, opts, deadline, timing, t_start, ir)
    # a run of motion before each landmark action and one at the end, unless the graph needs more levels
    S = max(cgraph.first_goal_level, 2 * len(action_landmarks(task)) + 1) + opts.extra_slots
    if opts.start is not None:
        start, T_start = _read_start(task, comp, opts.start)
        T = opts.horizon or T_start
        reason = (f"the start plan's horizon {T_start}" if opts.horizon is None else
                  f"fixed by the caller (horizon={opts.horizon})")
        return _optimise(task, comp, objective, opts, deadline, timing, t_start, ir, T,
                         max(S, len(start[1]) + opts.extra_slots), start, reason, spent)
    if opts.horizon is not None:
        floor = _path_floor(task, comp, objective, opts, opts.horizon)
        run = _run(task, cgraph, opts.horizon, objective, opts, deadline, comp=comp, slots=S)
        plan = _finish(task, run, f"fixed by the caller (horizon={opts.horizon}), at most {S} runs "
                       f"(the compressed graph's first goal level)", timing, t_start, opts, ir)
        return _with_floor(plan, floor)
    first = _greedy(task, comp, objective, opts, deadline, timing)
    if first is not None:
        timing["first_plan"] = time.perf_counter() - t_start  # when a valid plan was first known
    first = _better_start(task, comp, objective, opts, deadline, timing, first, opts.max_levels)
    if first is not None and length(first[1]) > opts.max_levels:
        log.info("feasible first: the goal-by-goal plan is longer than max_levels=%d", opts.max_levels)
        first = None
    if first is None and deadline is not None and time.perf_counter() >= deadline:
        # no model started past the limit could help: 30 boxes of task 2 with a free order at time_limit=60
        # spent 44 s more encoding two count models of 330k rows, and ended at 132 s with no plan anyway
        return Plan(**base, status="time_limit", objective=None, bound=None, gap=None, horizon=0,
                    timing_s=_total(timing, t_start),
                    message="no plan: the time limit was reached, and the goal-by-goal plans found none (a stage "
                    "had no plan, or time ran out); give a free order its first plan with start=..., e.g. the "
                    "plan of order='fixed'")
    if first is not None:
        S = max(S, len(first[1]) + opts.extra_slots)
        K = length(first[1])  # the fewest unit steps are at most the goal-by-goal plan's
        cgraph = _compressed_graph(task, comp, K, opts, timing)
    count_deadline = None
    if deadline is not None:
        count_deadline = time.perf_counter() + COUNT_SHARE * (deadline - time.perf_counter())
    while True:
        start = first if first is not None else _feasible_first(task, cgraph, K, opts, count_deadline, comp, S,
                                                                spent)
        run = _run(task, cgraph, K, "count", opts, count_deadline, start, comp=comp, slots=S)
        spent.append(run)
        if run.objective is not None or run.enc.permanent or run.status != "infeasible":
            break
        if S >= opts.max_levels:
            break
        S = min(max(S + 1, math.ceil(S * 1.5)), opts.max_levels)
    if run.objective is not None:
        states, runs = run.enc.read_runs()
        proven = "the fewest" if run.status == "optimal" else "at most (count model stopped at its time share)"
    elif first is not None:
        (states, runs), proven = first, "at most (the goal-by-goal plan's; the count model found no better)"
    else:
        why = run.enc.infeasible_reason or (f"infeasible with up to {opts.max_levels} runs" if run.status ==
                                            "infeasible" else f"not solved within the time limit at {S} runs")
        return Plan(**base, status="infeasible" if run.status == "infeasible" else "time_limit", objective=None,
                    bound=None, gap=None, horizon=0, timing_s=_total(_add_runs(timing, spent), t_start),
                    message=f"no plan: {why}")
    t_star = length(runs)
    reason = (f"{proven} unit steps over plans of at most {S} runs is {t_star} (the unit graph's first goal "
              f"level is {graph.first_goal_level}, the compressed graph's {cgraph.first_goal_level} runs)")
    if objective == "count" and opts.extra_levels == 0 and run.objective is not None:
        return _finish(task, run, reason, _add_runs(timing, spent[:-1]), t_start, opts, ir)
    T = t_star + opts.extra_levels
    start = (states, runs)
    if first is not None and first is not start and length(first[1]) <= T \
            and _cost(task, first) < _cost(task, start):
        start = first  # the goal-by-goal plan fits the horizon and costs less than the count model's plan
    return _optimise(task, comp, objective, opts, deadline, timing, t_start, ir, T, S, start, reason, spent)


def _solve_skeleton(task, comp: Compression, sk: Skeleton, objective: str, opts: Options, deadline, timing, t_start,
                    ir) -> Plan:
    """A forced sequence (:mod:`solve.skeleton`): its model alone, exact for the whole problem.

    The fewest unit steps come from its count model (a few integers: the run lengths), then the
    objective is minimised at that horizon from the count model's plan.  Before SCIP branches on the
    count model, its run lengths relaxed and rounded up give the first plan (:mod:`solve.rounding`),
    the answer where the count model finds none in time.  (As a MIP start it cost more than it saved:
    in one 30-box run the solve then went to its 300 s limit, ending at 828.58, where without it the
    count model takes about 4 s and the optimum 816.57 is proven.)  ``horizon=T`` (or a ``start``
    plan's horizon) skips both; the start itself is not needed as a MIP start.
    """
    S, why, spent = len(sk.levels), sk.describe(task), []
    log.info("forced skeleton: %s (%d levels)", why, S)
    start = None
    if opts.horizon is not None or opts.start is not None:
        T = opts.horizon or _read_start(task, comp, opts.start)[1]
        reason = f"{why}; horizon {T} " + ("fixed by the caller" if opts.horizon else "of the start plan")
    else:
        K = opts.max_levels
        rounded = []

        def first_plan(enc: Encoding) -> bool:
            """The rounded plan; True (the count model is not solved) where the time limit has passed."""
            t0 = time.perf_counter()
            rounded.append(rounded_plan(task, ir, enc, deadline, opts.stop))
            timing["rounded"] = time.perf_counter() - t0
            if rounded[0] is None:
                return False
            timing["first_plan"] = time.perf_counter() - t_start  # validated: neither the shortest nor cheap
            return deadline is not None and time.perf_counter() >= deadline

        count = _run(task, _compressed_graph(task, comp, K, opts, timing), K, "count", opts, deadline,
                     comp=comp, slots=S, skeleton=sk.levels, before=first_plan)
        reason = f"{why}; the fewest unit steps"
        if count.objective is None and rounded and rounded[0] is not None:
            return _rounded_answer(rounded[0][1], count, reason, timing, t_start)
        if count.objective is None or (objective == "count" and opts.extra_levels == 0):
            return _finish(task, count, reason, timing, t_start, opts, ir)
        spent.append(count)
        timing.setdefault("first_plan", time.perf_counter() - t_start)  # the count model's plan
        start = count.enc.read_runs()
        T = length(start[1]) + opts.extra_levels
        proven = "the fewest" if count.status == "optimal" else "at most (the count model stopped at its limit)"
        reason = f"{why}; {proven} unit steps is {length(start[1])}" + (
            f", + {opts.extra_levels} extra" if opts.extra_levels else "")
        if deadline is not None and deadline - time.perf_counter() < count.encode_seconds:
            # the objective's model is as large as the count model: too little time is left to even build
            # it (30 boxes at time_limit=10: it took the solve to 18.5 s and still returned this plan)
            return _plan_of_start(task, ir, start, "time_limit", None, reason, timing, t_start, spent,
                                  "time limit reached before the objective could be optimised: the plan of the "
                                  "fewest unit steps is returned", count.size)
    # The graph of runs of at most T steps first (its bounds are tighter; on task 1 SCIP proves the
    # optimum in 0.4 s with it and not in 120 s with the count model's); then the count model's graph:
    # with the first, SCIP declared task 5's objective model infeasible although the count model's
    # plan, validated, lies within its bounds and its actions are all allowed (a numerical failure)
    for K in dict.fromkeys((T, opts.max_levels)):
        run = _run(task, _compressed_graph(task, comp, K, opts, timing), T, objective, opts, deadline, start, comp,
                   S, sk.levels)
        spent.append(run)
        if run.objective is not None or run.status != "infeasible" or start is None:
            break
        log.warning("SCIP declared the forced sequence's model infeasible at horizon %d, where the count model "
                    "found a plan; solving it again with the looser bounds of runs up to %d steps", T, opts.max_levels)
    _add_runs(timing, spent[:-1])
    if run.objective is None and start is not None and length(start[1]) <= T:
        return _plan_of_runs(task, ir, start, run, reason, timing, t_start)
    return _finish(task, run, reason, timing, t_start, opts, ir)


def _rounded_answer(plan: Plan, count: _Run, reason: str, timing, t_start) -> Plan:
    """The rounded plan (validated), where the count model found none in the time left (or was
    stopped): status 'time_limit', no bound."""
    _add_runs(timing, [count])
    plan.status = "time_limit"
    plan.horizon_reason = f"{reason}: not found in time; {plan.horizon_reason}"
    plan.message = ("time limit reached before the count model found a plan: the plan of the run lengths "
                    "relaxed and rounded up is returned")
    plan.model = count.size
    plan.timing_s = _total(timing, t_start)
    return plan


def _read_start(task, comp: Compression, plan) -> tuple[tuple, int]:
    """A start plan (Plan or dict) as level states and runs, and its horizon."""
    d = plan.to_dict() if isinstance(plan, Plan) else plan
    read, errors = read_steps(task, d)
    if read is None:
        raise GtpmipError("the start plan cannot be read:\n  " + "\n  ".join(errors))
    return runs_of(task, comp, read.initial, [(s.t, s.action.index, s.u) for s in read.steps]), read.horizon


def _optimise(task, comp, objective, opts, deadline, timing, t_start, ir, T: int, S: int, start: tuple,
              reason: str, spent: list) -> Plan:
    """The problem's objective at horizon T with at most S runs, from a start (level states, runs)."""
    if opts.start is not None:
        start = _better_start(task, comp, objective, opts, deadline, timing, start, T, retime=True)
        S = max(S, len(start[1]) + opts.extra_slots)
    record, proof, searched = None, None, None
    floor = _path_floor(task, comp, objective, opts, T)
    if opts.skeleton and objective != "count":
        sks = schema_skeletons(task, comp, opts.order, T)
        if opts.order_bound and _provable(sks, floor):  # before the models: the cutoff models skip what it covers
            floor.orders = order_bound(task, comp, _share(deadline, ORDER_BOUND_SHARE, False))
            if floor.orders is not None:
                timing["order_bound"] = floor.orders.seconds
        start, searched, record, models = _skeletons_solved(task, comp, objective, opts, deadline, timing, T, start,
                                                            spent, sks, floor)
        S = max(S, len(start[1]))
        start, proof = _by_lengths(task, comp, objective, opts, deadline, timing, T, start, sks, record, floor,
                                   spent, models)
        proven = proof is not None and proof["bound"] >= _cost(task, start) * (1 - OPTIMALITY_GAP)
        # SCIP stops at its own clock's limit, a little before ours: less than a second left is none
        spent_all = proof is not None and proof["exhaustive"] and deadline is not None \
            and deadline - time.perf_counter() < 1
        if proven or spent_all:
            message = (f"proven by the skeletons of each number of non-motion actions and the {floor.name}" if proven
                       else "time limit reached in the skeletons of each number of non-motion actions, which hold "
                       f"every plan with the {floor.name}")
            plan = _plan_of_start(task, ir, start, "optimal" if proven else "time_limit", proof["bound"], reason,
                                  timing, t_start, spent, message, spent[-1].size if spent else None)
            if proven and opts.polish:
                plan = _cross_check(task, ir, plan)
            return _with_proofs(plan, record, proof, floor, searched)
    S = min(S, T)
    cgraph = _compressed_graph(task, comp, T, opts, timing)
    run = _run(task, cgraph, T, objective, opts, deadline, start, comp, S)
    reason = f"{reason}; at most {S} runs"
    _add_runs(timing, spent)
    plan = _answer(task, ir, opts, start, run, T, reason, timing, t_start)
    return _with_proofs(plan, record, proof, floor, searched)


def _answer(task, ir, opts: Options, start: tuple, run: _Run, T: int, reason: str, timing, t_start) -> Plan:
    """The full model's plan, or its start where SCIP stopped with none or a dearer one (:func:`_plan_of_runs`)."""
    dearer = run.objective is not None and run.objective > _cost(task, start) * (1 + OPTIMALITY_GAP)
    if run.status in ("time_limit", "feasible") and (run.objective is None or dearer) and length(start[1]) <= T:
        return _plan_of_runs(task, ir, start, run, reason, timing, t_start)
    return _finish(task, run, reason, timing, t_start, opts, ir)


def _with_proofs(plan: Plan, record: dict | None, proof: dict | None, floor: PathBound | None,
                 searched: dict | None) -> Plan:
    """The plan with what the order search, the schema skeleton and the proof by lengths found in its
    checks, its bound lifted to the proof's, then to the path bound (:func:`_with_floor`)."""
    if searched is not None:
        plan.checks["order_search"] = searched
    if record is not None:
        plan.checks["schema_skeleton"] = record
    if proof is not None:
        plan.checks["by_lengths"] = proof
        _lift_bound(plan, proof["bound"])
    return _with_floor(plan, floor)


def _lift_bound(plan: Plan, bound: float) -> None:
    """A second valid lower bound (the skeletons by length) where it is above SCIP's: the plan's bound,
    gap and status follow it."""
    if plan.objective is None or (plan.bound is not None and plan.bound >= bound):
        return
    plan.bound = min(bound, plan.objective)
    plan.gap = gap_of(plan.objective, plan.bound)
    if plan.gap <= OPTIMALITY_GAP:
        plan.status = "optimal"


LENGTH_SHARE = 0.5  # of the time left, for each longer skeleton's model with the incumbent as cutoff


def _skeletons_solved(task, comp: Compression, objective: str, opts: Options, deadline, timing, T: int,
                      start: tuple, spent: list, sks: dict, floor: PathBound | None):
    """The search over orders (:func:`_order_searched`), the shortest schema skeleton's model
    (:func:`_by_schemas`), then the start's own sequence (:func:`_sequence_optimised`), unless the
    start is still the search's plan, whose own sequence's model the search solved; with two
    jobs, the proof by lengths' cutoff models (:func:`_cutoff_models`) run meanwhile in a second
    thread.

    They need only the incumbent, which the first two keep improving: each cutoff model follows
    it (:class:`_Incumbent`, :class:`_Cutoff`), so their proofs hold for the final plan.  SCIP
    solves without the GIL, and the two models use the machine's two cores: four boxes of task 2
    take 73 s in turn (the schema model about 29 s, then the 10-action cutoff model) and 55 s side
    by side (medians of 3); the search's few seconds there cost nothing, beside the cutoff model's
    40.  Both models' levels come from one graph, which is why
    :meth:`hfg.graph.HybridFunnelGraph.level` extends it under a lock.  Returns the start, the
    search's and the schema model's records and the cutoff models' outcome (None where they did
    not run, :func:`_by_lengths` then runs them in turn).
    """
    live = _Incumbent(_cost(task, start), opts.stop)
    beside = (opts.jobs or min(2, os.cpu_count() or 1)) > 1 and _provable(sks, floor)
    if beside:  # built here, once, before two threads would build it at once
        _compressed_graph(task, comp, T, opts, timing)
    with _soplex_filtered(not opts.verbose):  # one filter for both threads: fd 2 is the process's
        lengths = _Beside(lambda: _cutoff_models(task, comp, objective, opts, deadline, timing, T, sks, floor,
                                                 live, spent, True)) if beside else None
        try:
            start, searched = _order_searched(task, comp, objective, opts, deadline, timing, T, start, spent, live,
                                              floor)
            settled = start if searched is not None and searched["own_sequence"] else None
            live.offer(_cost(task, start))
            start, record = _by_schemas(task, comp, objective, opts, deadline, timing, T, start, spent, sks,
                                        floor, live)
            live.offer(_cost(task, start))
            if start is not settled:  # else the search solved this very model (30 boxes of task 2: 37 s)
                start = _sequence_optimised(task, comp, objective, opts, deadline, timing, T, start, spent)
            live.offer(_cost(task, start))
        except BaseException:
            live.halt()  # the helper's model stops at its next LP or node instead of running to its limit
            raise
        finally:
            models = lengths.result(opts.stop) if lengths is not None else None
    return start, searched, record, models


class _Beside:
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


def _provable(sks: dict | None, floor: PathBound | None) -> bool:
    """Whether a proof by lengths can be made: skeletons for every length, and a path bound over them."""
    return bool(sks) and floor is not None and floor.all_still


def _by_lengths(task, comp: Compression, objective: str, opts: Options, deadline, timing, T: int, start: tuple,
                sks: dict, record: dict | None, floor: PathBound | None, spent: list,
                models: tuple | None = None) -> tuple[tuple, dict | None]:
    """A bound for the whole problem: for each number L of non-motion actions, one bound over the
    plans that take L of them.

    Every plan of the horizon lies in the schema skeleton of its own L (``sks``).  The shortest one's
    model was solved (``record``).  A plan with L non-motion actions that leave the robot where it is
    moves in at most T - L steps, so it costs at least the path bound over T - L steps, and the
    order bound (:mod:`solve.order_bound`: the boxes apart, at most (L - 2n) / 2 of them handled
    twice) where it was found; :meth:`PathBound.floor_with` takes the least of the two's larger over
    every length from L on, so it grows with L: from the first L where that passes the incumbent's
    cost, no longer plan can be cheaper.  Each length in between has its skeleton's
    model with the incumbent as cutoff (``models``, from :func:`_cutoff_models`, run here when
    they did not run beside the schema model); a cheaper plan found there becomes the start.
    Three boxes of task 2: the path bound over 35 - 8 steps is 69.4, above the 6-action optimum
    67.96, so that optimum is the problem's.  Returns the start and ``{"bound", "lengths": [[L,
    status, bound]], "exhaustive"}`` (every length had its model or the path bound), None where
    the path bound or the shortest skeleton's bound is missing; ``"first_orders": [[L, k]]``: the
    models that took only k orders of first times (:func:`_first_orders`).
    """
    if not _provable(sks, floor) or record is None or record["bound"] is None:
        return start, None
    if models is None:
        live = _Incumbent(_cost(task, start), opts.stop)
        models = _cutoff_models(task, comp, objective, opts, deadline, timing, T, sks, floor, live, spent,
                                record["bound"] >= live.cost * (1 - OPTIMALITY_GAP))
    modelled, exhaustive, better, narrowed = models
    if better is not None and _cost(task, better) < _cost(task, start) - 1e-9:
        start = better
    cost = _cost(task, start)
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
    return start, {"bound": min(bounds), "lengths": found, "exhaustive": exhaustive, "first_orders": first_orders}


def _cutoff_models(task, comp: Compression, objective: str, opts: Options, deadline, timing, T: int, sks: dict,
                   floor: PathBound, live: _Incumbent, spent: list, proven: bool) -> tuple[list, bool, tuple | None]:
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
            share = _share(deadline, LENGTH_SHARE, _last_modelled(floor, longer, cost))
            levels = sks[L].levels
            covered = floor.floor_with(L)
            # after a restart, the orders left at a cost at or above this one: still every one below it
            orders = restart if restart is not None else _first_orders(floor, opts, L, T, cost)
            run = _run(task, _compressed_graph(task, comp, T, opts, timing), T, objective, opts, share, None, comp,
                       len(levels), levels, cutoff=cost, live=live,
                       extend=lambda c, longer=longer: deadline if _last_modelled(floor, longer, c) else None,
                       covered=covered, first_orders=orders,
                       narrower=lambda c, L=L, orders=orders: _narrower(floor, opts, L, T, c, orders))
            spent.append(run)
            restart = run.restart
            if restart is None:
                break
        if orders is not None:
            narrowed[L] = len(orders)
        if covered >= live.cost and run.status != "infeasible":
            return found, True, better, narrowed  # a cheaper incumbent came while it solved: the path bound covers it
        status = run.status
        if run.objective is not None:
            x, steps = run.enc.read()
            found_cost = _objective(task, x, steps)
            if found_cost < live.cost - 1e-9:
                better = runs_of(task, comp, x[0], steps)
                live.offer(found_cost)
            elif status == "optimal" and run.objective >= run.cutoff:
                status = "infeasible"  # its plan came before a tighter cutoff: nothing is below that one
        bound = run.cutoff if status == "infeasible" else run.bound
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
    ``cost`` (:meth:`solve.order_bound.OrderBound.first_orders`); None: every order."""
    orders = _restricting(floor, opts)
    return None if orders is None else orders.first_orders(L, T, cost)


def _narrower(floor: PathBound, opts: Options, L: int, T: int, cost: float, orders: list | None) -> list | None:
    """The orders left at ``cost`` where they are at most half of a model's ``orders`` (None: all of
    them), else None: what a restart over them costs, a new model and its root, is then soon won back."""
    now = _first_orders(floor, opts, L, T, cost)
    if now is None or len(now) > (math.factorial(floor.orders.objects) if orders is None else len(orders)) // 2:
        return None
    return now


def _last_modelled(floor: PathBound | None, longer: list[int], cost: float) -> bool:
    """Whether the path bound covers every longer skeleton than this one (``longer``): then this one's
    model is the last the proof by lengths needs, and the full model has nothing left to find."""
    return floor is not None and floor.all_still and (not longer or floor.floor_with(longer[0]) >= cost)


def _share(deadline: float | None, share: float, last: bool) -> float | None:
    """A model's deadline: ``share`` of the time left, or all of it for the last model the proof needs."""
    if deadline is None or last:
        return deadline
    return time.perf_counter() + share * (deadline - time.perf_counter())


ORDER_BOUND_SHARE = 0.1  # of the time left, at most, for the order bound (six boxes: about 2 s)


def _path_floor(task, comp: Compression, objective: str, opts: Options, T: int) -> PathBound | None:
    """The path bound at horizon T (:mod:`solve.path_bound`) for a free order's own objective (paper
    mode's relaxation needs no help: its order fixes which box each step handles)."""
    return path_bound(task, comp, T) if objective == "problem" and opts.order == "free" else None


def _with_floor(plan: Plan, floor: PathBound | None) -> Plan:
    """The plan with the path bound in its checks (``checks["path_bound"]``) and its bound lifted to it.

    It is not a constraint of the model: as ``objective >= floor`` it slowed SCIP badly where it is
    close to the optimum (two boxes at horizon 11, 97 % of it: no answer in minutes where the model
    alone is solved in seconds; four boxes' schema model: bound 73.0 at 29 s against optimal in 26 s).
    """
    if floor is not None:
        plan.checks["path_bound"] = floor.as_dict()
        _lift_bound(plan, floor.floor)
    return plan


SCHEMA_SHARE = 0.5  # of the time left, for the shortest schema skeleton's model


def _by_schemas(task, comp: Compression, objective: str, opts: Options, deadline, timing, T: int, start: tuple,
                spent: list, sks: dict, floor: PathBound | None,
                live: _Incumbent | None = None) -> tuple[tuple, dict | None]:
    """The shortest schema skeleton (:func:`solve.skeleton.schema_skeletons`, ``sks``) solved from the
    start: a better start, and what it proved.

    Every plan of the horizon takes some number L of non-motion actions, and for each L one group
    skeleton holds all of them.  The shortest one (the warehouse: each box picked and placed once,
    in any order, anywhere on the letter) has counted groups and hull cuts
    (:meth:`Encoding._hull_guards`) that make its bound strong: three boxes solve to optimality in
    about 4 s, where the full model's gap is still 0.9 after 60 s.  Its plan is the best among
    plans that handle each object once; longer plans (a box laid down and fetched again) are
    :func:`_by_lengths`' part; where the path bound covers them all (:func:`_last_modelled`), this
    model gets all the time left.  Its status, cost and bound go into the plan's checks as
    ``schema_skeleton`` (with SCIP's root bound); its incumbents go to ``live``, the cutoff models' shared incumbent.
    ``(start, None)`` when the symbols give no such skeletons.
    """
    if not sks:
        return start, None
    lengths = sorted(sks)
    shortest = sks[lengths[0]]
    cost = _cost(task, start)
    share = _share(deadline, SCHEMA_SHARE, _last_modelled(floor, lengths[1:], cost))
    laid = shortest.place(*start)
    # the start's own order is one of these (its bound is below its cost): the class's optimum stays
    orders = _first_orders(floor, opts, lengths[0], T, cost) if laid is not None else None
    run = _run(task, _compressed_graph(task, comp, T, opts, timing), T, objective, opts, share, laid, comp,
               len(shortest.levels), shortest.levels, live=live, first_orders=orders)
    spent.append(run)
    record = {"non_motion_actions": lengths[0], "status": run.status, "objective": None, "bound": None,
              "root_bound": run.root_bound, "first_orders": None if orders is None else len(orders)}
    if run.objective is None:  # e.g. SCIP ended 'infeasible' although the start lies in the model
        return start, record
    x, steps = run.enc.read()
    found = _objective(task, x, steps)
    better = runs_of(task, comp, x[0], steps) if found < cost - 1e-9 else start
    log.info("schema skeleton of %d non-motion actions (%s): %s %.6g, bound %s%s", lengths[0],
             shortest.schemas(task), run.status, found, run.bound,
             "" if orders is None else f", over {len(orders)} orders of first times")
    # the orders left out cost at least the start's: the bound over every order is the lesser
    return better, {**record, "objective": found, "bound": None if run.bound is None else min(run.bound, cost)}


SEQUENCE_SHARE = 0.25  # of the time left, for re-optimising the start's own sequence


def _sequence_optimised(task, comp: Compression, objective: str, opts: Options, deadline, timing, T: int,
                        start: tuple, spent: list) -> tuple:
    """The start's own sequence of non-motion actions, everything else free, at horizon T.

    With a free order the start (the goal-by-goal plan, or paper mode's) fixes which object comes
    next, and stage by stage where the robot stands and where each object goes.  The model of its
    sequence alone (:func:`_sequence_model`), with its disjunctions (which segment of the letter,
    which side of each other two boxes keep) fixed to the start's, leaves only the run lengths
    integer: it re-optimises the timing and every continuous choice jointly, in seconds, where the
    full model at 19 or 30 boxes does not finish presolving.  Its plan is never dearer than the
    start (its MIP start) and becomes the full model's start; it proves nothing about the full
    problem, whose bound stays the full model's.
    """
    better = _sequence_model(task, comp, objective, opts, timing, T, spent, sequence_of(comp, start), start, start,
                             _share(deadline, SEQUENCE_SHARE, False))
    if better is None:
        return start
    before, after = _cost(task, start), _cost(task, better)
    if after >= before - 1e-9:
        return start
    log.info("the start's own sequence re-optimised at horizon %d: cost %.6g -> %.6g", T, before, after)
    return better


def _sequence_model(task, comp: Compression, objective: str, opts: Options, timing, T: int, spent: list,
                    actions: list[int], around: tuple | None, start: tuple | None, deadline,
                    live: _Incumbent | None = None) -> tuple | None:
    """The plan of the model of one sequence of non-motion actions (:func:`solve.skeleton.skeleton_along`)
    at horizon T, as level states and runs; None where there is none (or no such model).

    ``around``: a solution whose disjunctions the model keeps (:meth:`Encoding.fix_choices`; it need
    not be a plan: :mod:`solve.order_search` passes a renamed one), None to leave them free;
    ``start``: a MIP start.  At paper mode's smallest horizon SCIP may declare this model infeasible
    although the start lies in it, even after accepting the start completed by its twin (task 1:
    with the run lengths continuous it solves, with its propagation off it does not conclude); that
    completed start (the start's run lengths, every continuous choice re-optimised) is then the result.
    Its incumbents go to ``live`` (they are plans of the problem).
    """
    sk = skeleton_along(task, comp, actions)
    if sk is None:
        return None
    fixed = None if around is None else sk.place(*around)
    first = None if start is None else sk.place(*start)
    if (around is not None and fixed is None) or (start is not None and first is None):
        return None
    run = _run(task, _compressed_graph(task, comp, T, opts, timing), T, objective, opts, deadline, first, comp,
               len(sk.levels), sk.levels, around=fixed, live=live)
    spent.append(run)
    got = run.enc.read_runs() if run.objective is not None else run.completed
    if got is None:
        return None
    states, runs = got
    x, steps = expand(task, states[0], runs)
    return runs_of(task, comp, x[0], steps)  # the empty optional levels dropped


ORDER_SHARE = 0.3  # of the time left, for the search over orders (it ends sooner at a local optimum)
FREE_CHOICES_LIMIT = 60.0  # s, the most for one of its models with free disjunctions (six boxes: about 15 s)


def _order_searched(task, comp: Compression, objective: str, opts: Options, deadline, timing, T: int,
                    start: tuple, spent: list, live: _Incumbent, floor: PathBound | None) -> tuple[tuple, dict | None]:
    """The start improved by :func:`solve.order_search.search_orders` (a free order's own objective,
    ``order_search`` on), and its record; ``(start, None)`` where it does not run.  Its models'
    plans go to ``live`` as they come: the cutoff models beside follow them.  With the order bound
    (and ``first_orders`` on), moves into a sequence it bounds at the current cost are skipped."""
    if not (opts.order_search and opts.order == "free" and objective == "problem"):
        return start, None
    t0 = time.perf_counter()

    def model(actions, around, first, until):
        return _sequence_model(task, comp, objective, opts, timing, T, spent, actions, around, first, until, live)

    orders = _restricting(floor, opts)
    bound = None if orders is None else (lambda actions: orders.floor_of(actions, T))
    found, record = search_orders(task, comp, start, model, lambda s: _cost(task, s),
                                  _share(deadline, ORDER_SHARE, False), opts.stop.is_set, FREE_CHOICES_LIMIT, bound)
    timing["order_search"] = time.perf_counter() - t0
    log.info("order search: %.6g -> %.6g in %.1f s (%d moves tried, %d improvements)", record.start_cost, record.cost,
             record.seconds, record.moves_tried, record.improvements)
    return found, record.as_dict()


def _plan_of_runs(task, ir, start: tuple, run: _Run, reason: str, timing, t_start) -> Plan:
    """The start itself, when SCIP stopped at its limit before it had a solution of its own, or with
    a dearer one.

    On large models presolving can use the whole limit before the MIP start is even completed; the
    start is a valid plan of this problem (re-validated here), so it is the answer, with SCIP's
    bound where it has one.  Nine boxes of task 2 at 300 s: the full model ended at 146.86 from a
    start of at most 141.38 (the schema model's plan), and that was the answer.
    """
    why = ("SCIP found no plan of its own within the time limit" if run.objective is None else
           f"SCIP's best plan ({run.objective:.6g}) is dearer than its start")
    plan = _plan_of_start(task, ir, start, "feasible" if run.status == "feasible" else "time_limit", run.bound,
                          reason, timing, t_start, [run], f"{why}: the start plan is returned", run.size)
    plan.checks["root_bound"] = run.root_bound
    return plan


# of the time left, for the goal-by-goal plan: the cheapest-next plan of 30 boxes of task 2 takes
# 34-43 s; from it (738.99) a 300 s solve reaches 600.34, from paper mode's plan alone 803.35
GREEDY_SHARE = 0.5


def _plan_of_start(task, ir, start: tuple, status: str, bound: float | None, reason: str, timing, t_start,
                   runs: list, message: str, size: dict | None = None) -> Plan:
    """A plan (level states, runs) as the answer, re-validated, with a bound where one is known."""
    _add_runs(timing, runs)
    x, steps = expand(task, start[0][0], start[1])
    objective = _objective(task, x, steps)
    if bound is not None and not -1e19 < bound < 1e19:
        bound = None
    elif bound is not None and bound > objective + 1e-9:  # a proof reaches past the plan's own cost
        bound = objective if status == "optimal" else None  # within tolerances; else it is not this plan's
    plan = build_plan(task, x, steps, status=status, objective=objective, bound=bound, model=size or {},
                      horizon_reason=reason, message=message)
    _record_check(plan, validate(ir, plan), "the start plan")
    plan.timing_s = _total(timing, t_start)
    return plan


def _greedy(task, comp: Compression, objective: str, opts: Options, deadline, timing: dict, cheapest=False,
            finish=True):
    """The goal-by-goal plan (:mod:`solve.greedy`) as level states and runs, or None (``finish`` False:
    also when its time share ends first)."""
    t0 = time.perf_counter()
    g_deadline = None if deadline is None else t0 + GREEDY_SHARE * (deadline - t0)
    with _quiet():
        result = greedy_plan(task, comp, lambda sub, sc, S, dl: _solve_stage(sub, sc, S, dl, objective, opts),
                             g_deadline, cheapest, finish)
    key = "greedy_cheapest" if cheapest else "greedy"
    timing[key] = time.perf_counter() - t0
    if result is None:
        return None
    log.info("feasible first: a plan of %d unit steps built goal by goal (%s) in %.2f s, cost %.6g",
             len(result[1]), "cheapest next" if cheapest else "listed order", timing[key],
             _objective(task, *result))
    return runs_of(task, comp, result[0][0], result[1])


def _better_start(task, comp, objective, opts, deadline, timing, start: tuple | None, T: int,
                  retime: bool = False) -> tuple | None:
    """With a free order, the cheapest-next goal-by-goal plan replaces ``start`` when it fits and costs
    less, or (with ``retime``: T is the horizon, not a cap) when it is too long for T but, re-timed
    in its own sequence's model at horizon T (:func:`_retimed`), costs less; with a start, it is
    given up once it would end well past its time share (:func:`solve.greedy.greedy_plan`; the
    start is then kept).

    Not where it fits and costs more: re-timed, six boxes of task 2's (133.27) became a better start
    (114.85) than paper mode's plan (128.14), but the order search went from it to 114.04, where
    from paper mode's it reaches 111.66 (three runs of ``benchmarks/scaling.py``)."""
    if opts.order != "free" or not opts.greedy_free:
        return start
    alt = _greedy(task, comp, objective, opts, deadline, timing, cheapest=True, finish=start is None)
    if alt is None:
        return start
    fits = length(alt[1]) <= T
    if fits and (start is None or _cost(task, alt) < _cost(task, start) - 1e-9):
        log.info("feasible first: the cheapest-next plan is the start")
        return alt
    if fits or not retime or start is None or objective != "problem":
        return start
    timed = _retimed(task, comp, objective, opts, deadline, timing, T, alt)
    if timed is not None and _cost(task, timed) < _cost(task, start) - 1e-9:
        log.info("feasible first: the cheapest-next plan re-timed (%.6g in %d steps -> %.6g in %d) is the start",
                 _cost(task, alt), length(alt[1]), _cost(task, timed), length(timed[1]))
        return timed
    return start


def _retimed(task, comp: Compression, objective: str, opts: Options, deadline, timing, T: int,
             plan: tuple) -> tuple | None:
    """``plan`` re-timed at horizon T in its own sequence's model, its choices kept
    (:func:`_complete_start`), or None.  The cheapest-next plan runs each stage in its fewest
    steps, so its length says little of the horizon its order needs: four boxes of task 3 take 55
    steps goal by goal, and 54 re-timed (103.33, paper mode 112.81 at 54)."""
    sk = skeleton_along(task, comp, sequence_of(comp, plan))
    placed = None if sk is None else sk.place(*plan)
    if placed is None:
        return None
    graph = _compressed_graph(task, comp, T, opts, timing)
    enc = Encoding(task, graph, T, objective, comp, len(sk.levels), opts.order, opts.disc_sides, sk.levels)
    enc.fix_choices(*placed)
    got, _ = _complete_start(enc, task, graph, T, objective, opts, deadline, comp, len(sk.levels), placed,
                             sk.levels, placed)
    if got is None:
        return None
    x, steps = expand(task, got[0][0], got[1])
    return runs_of(task, comp, x[0], steps)


def _cost(task, start: tuple) -> float:
    """The objective of a start (level states, runs) once expanded into unit steps."""
    return _objective(task, *expand(task, start[0][0], start[1]))


def _objective(task, states: np.ndarray, steps: list[tuple[int, int, np.ndarray]]) -> float:
    """The plan objective of unit-step states and steps ``(t, action index, u)``."""
    return objective_value(task, states, [(t, task.actions[a], u) for t, a, u in steps])


def _solve_stage(sub, sub_comp, S: int, deadline, objective: str, opts: Options):
    """One stage of the goal-by-goal plan: fewest unit steps, then the objective; unit (states, steps)."""
    cg = build_graph(compressed_task(sub, sub_comp, opts.max_levels), max_levels=opts.max_levels, backend="numpy")
    if cg.first_goal_level is None:
        return None
    S = max(S, cg.first_goal_level)
    run = _run(sub, cg, opts.max_levels, "count", opts, deadline, comp=sub_comp, slots=S, small=True)
    if run.objective is None:
        return None
    T = length(run.enc.read_runs()[1])
    if T == 0 or objective == "count":
        return (*run.enc.read(), run.objective)
    # No start: completing the count model's plan took most of the objective model's time, in a twin
    # (:func:`_complete_start`) or in SCIP's completesol (0.45 of 0.61 s on a stage of 30 boxes of task
    # 2), and SCIP finds the optimum of so small a model without one (30 boxes: the stages' SCIP time
    # 4.9 s -> 3.1 s, the same plan)
    cg = build_graph(compressed_task(sub, sub_comp, T), max_levels=opts.max_levels, backend="numpy")
    best = _run(sub, cg, T, objective, opts, deadline, None, sub_comp, min(S, T), small=True)
    best = best if best.objective is not None else run
    return (*best.enc.read(), best.objective)


# SoPlex's complaints when SCIP tightens an LP tolerance past what it can do without GMP (the optimality
# one reached stderr six times in one `benchmarks/scaling.py --runs 3 --limit 300`)
SOPLEX_NOISE = (b"Cannot set feasibility tolerance", b"Cannot set optimality tolerance")


_filter_lock = threading.Lock()
_filter_users: list = [0, None]  # calls inside the filter now, and the function that ends it


@contextlib.contextmanager
def _soplex_filtered(active: bool = True):
    """Drop SoPlex's tolerance complaints from stderr while SCIP solves; everything else passes.

    SoPlex, built without GMP, prints "Cannot set feasibility tolerance to small value 1e-11 ..."
    each time SCIP tightens the LP tolerance to resolve numerical trouble: 169 lines in the
    README's main command.  File descriptor 2 is pointed at an unlinked temporary file for the
    call, and a thread copies every other line (our own log of incumbents included) to the real
    stderr, in order, and the rest once SCIP returns.  Not a pipe: a solve that held the GIL kept
    the copier from draining it, and once 64 KiB of complaints filled it (thirty boxes, paper mode)
    SoPlex's next write blocked the solve for good.  The descriptor is the process's, so calls
    that overlap (nested, or models solved in two threads) share one filter: the first sets it up,
    the last one out takes it down.  ``verbose=True`` keeps everything.
    """
    if not active:
        yield
        return
    with _filter_lock:
        _filter_users[0] += 1
        if _filter_users[0] == 1:
            _filter_users[1] = _start_filter()
    try:
        yield
    finally:
        with _filter_lock:
            _filter_users[0] -= 1
            if _filter_users[0] == 0:
                _filter_users[1]()


def _start_filter():
    """Point fd 2 at the filter's file and start its copier; returns the function that undoes both."""
    sys.stderr.flush()
    saved = os.dup(2)
    fd, path = tempfile.mkstemp(prefix="gtpmip_stderr_")
    reader = open(path, "rb")
    os.unlink(path)
    os.dup2(fd, 2)
    os.close(fd)
    done = threading.Event()

    def forward() -> None:
        partial = b""
        while True:
            finished = done.is_set()  # read after the flag: nothing written before it is missed
            partial += reader.read()
            *lines, partial = partial.split(b"\n")
            for line in lines:
                if not line.startswith(SOPLEX_NOISE):
                    os.write(saved, line + b"\n")
            if finished:
                if partial and not partial.startswith(SOPLEX_NOISE):
                    os.write(saved, partial)
                return
            done.wait(0.05)

    copier = threading.Thread(target=forward, daemon=True)
    copier.start()

    def stop() -> None:
        sys.stderr.flush()
        ctypes.CDLL(None).fflush(None)
        os.dup2(saved, 2)
        done.set()
        copier.join()
        reader.close()
        os.close(saved)
    return stop


@contextlib.contextmanager
def _quiet():
    """Stage solves log nothing below warnings (dozens of tiny models)."""
    loggers = [logging.getLogger(name) for name in ("gtpmip", "hfg", "solve")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.WARNING)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


def _feasible_first(task, cgraph, K: int, opts: Options, deadline, comp, S: int, spent: list):
    """A quick plan for the free-order count model: the same model with the goal's order fixed.

    Fixing the order in which goal atoms become true (paper mode) removes most of the search (which
    object next), so SCIP finds and proves it fast; its plan is feasible for the free model and is
    given to it as a MIP start, so the free model always has an incumbent.
    """
    if opts.order != "free":
        return None
    fixed = dataclasses.replace(opts, order="fixed")
    fixed.stop = opts.stop  # the solve's own (replace makes a new one)
    half = None if deadline is None else time.perf_counter() + 0.5 * (deadline - time.perf_counter())
    run = _run(task, cgraph, K, "count", fixed, half, comp=comp, slots=S)
    spent.append(run)
    if run.objective is None:
        return None
    log.info("feasible first: %d unit steps with the goal's order fixed", round(run.objective))
    return run.enc.read_runs()


COUNT_SHARE = 0.3  # of the time left, for finding the fewest unit steps before optimising the objective


def _compressed_graph(task, comp: Compression, K: int, opts: Options, timing: dict):
    """The graph of runs of up to K unit steps, built once per K in a solve (the policy asks for the
    goal-by-goal plan's length, then for the horizon, often the same)."""
    built = task.__dict__.setdefault("_compressed_graphs", {})
    if K not in built:
        built[K] = build_graph(compressed_task(task, comp, K), max_levels=opts.max_levels,
                               backend=_backend(task, opts.backend))
        timing["graph"] = timing.get("graph", 0.0) + built[K].seconds
        log.info("compressed graph (runs of up to %d steps): first goal level %s", K, built[K].first_goal_level)
    return built[K]


def _grow(task, graph, T: int, opts: Options, deadline, spent: list):
    """Geometric growth of feasibility (fewest-actions) models until one has a plan."""
    while True:
        if T >= opts.max_levels:
            return None, f"infeasible at every horizon up to {opts.max_levels}"
        T = min(max(T + 1, math.ceil(T * 1.5)), opts.max_levels)  # the last try is max_levels itself
        run = _run(task, graph, T, "count", opts, deadline)
        spent.append(run)
        if run.objective is not None:
            return run, "feasible"
        if run.enc.permanent:
            return None, f"infeasible: {run.enc.infeasible_reason}"
        if run.status != "infeasible":
            return None, f"not solved within the time limit at horizon {T}"


def _add_runs(timing: dict[str, float], runs: list) -> dict[str, float]:
    timing["encode"] = timing.get("encode", 0.0) + sum(r.encode_seconds for r in runs)
    timing["solve"] = timing.get("solve", 0.0) + sum(r.seconds for r in runs)
    return timing


def _finish(task: GroundTask, run: _Run, reason: str, timing, t_start, opts: Options, ir) -> Plan:
    _add_runs(timing, [run])
    T = run.enc.T
    size = run.size
    base = dict(domain=ir.domain.name, problem=ir.name)
    if run.objective is None:
        msg = run.enc.infeasible_reason or f"the MICP at horizon {T} is {run.status}"
        return Plan(**base, status=run.status, objective=None, bound=run.bound, gap=None, horizon=T,
                    timing_s=_total(timing, t_start), model=size, message=f"no plan: {msg}",
                    horizon_reason=reason)
    states, steps = run.enc.read()
    states, horizon = _trim(states, steps, run.enc._idle_is_free())
    # the reported cost is that of the returned trajectory (SCIP's value can differ in the 7th digit)
    objective = _objective(task, states, steps)
    plan = build_plan(task, states, steps, status=run.status, objective=objective, bound=run.bound,
                      horizon=horizon, model=size, horizon_reason=reason)
    check = validate(ir, plan)
    if not check.valid:
        plan, check = _repair(task, ir, plan, check)
    _record_check(plan, check)
    plan.checks.update(root_bound=run.root_bound, first_incumbent_s=run.first_incumbent_s)
    if opts.polish and run.status == "optimal" and steps and task.n_state and not opts.disc_sides:
        plan = _cross_check(task, ir, plan)
    plan.timing_s = _total(timing, t_start)
    return plan


def _repair(task: GroundTask, ir, plan: Plan, check):
    """Re-solve the continuous part of a plan that misses a guard by a hair, for the same discrete choices.

    A switched guard ``g <= M (1 - q)`` leaks ``M`` times SCIP's integrality tolerance when ``q`` is
    1 - 1e-8 rather than 1: with the graph's bounds ten units wide that is about 1e-4.  cvxpy, given the
    plan's action sequence and region choices, returns the exact continuous optimum for them.
    """
    got = _reoptimised(task, ir, plan, status=plan.status, bound=plan.bound)
    if got is None or not got[1].valid:
        return plan, check
    fixed, fixed_check = got
    log.info("the MICP's plan missed %d check(s) by solver tolerance; its continuous part was re-solved "
             "with cvxpy (objective %.6g -> %.6g)", len(check.errors), plan.objective, fixed.objective)
    fixed.checks["repaired"] = list(check.errors)
    return fixed, fixed_check


def _reoptimised(task: GroundTask, ir, plan: Plan, status: str, bound: float | None, pol=None):
    """The plan's own action sequence with cvxpy's exact continuous optimum (``pol``, where it is
    already known), and the validator's check of it; None when cvxpy finds no optimum.  The bound
    is kept, but never above the new cost (the same actions: SCIP's bound can only be numerically off)."""
    from .polish import polish_plan

    pol = polish_plan(task, plan) if pol is None else pol
    if pol.status != "optimal":
        return None
    read, _ = read_steps(task, plan)
    sequence = [(s.t, s.action.index) for s in read.steps]
    bound = None if bound is None else min(bound, pol.objective)
    new = build_plan(task, pol.states, pol.steps(sequence), status=status, objective=pol.objective, bound=bound,
                     horizon=plan.horizon, model=plan.model, horizon_reason=plan.horizon_reason)
    return new, validate(ir, new)


def _record_check(plan: Plan, check, what: str = "the solver's plan") -> None:
    """Keep the validator's verdict on the plan; a plan that fails it is a bug, raised loudly."""
    plan.validation = {"valid": check.valid, "errors": list(check.errors)}
    if not check.valid:
        raise SolverError(f"{what} does not validate:\n  " + "\n  ".join(check.errors))


def _cross_check(task: GroundTask, ir, plan: Plan) -> Plan:
    """Re-optimise the continuous part of the plan's action sequence with cvxpy and compare.

    A polish slightly *above* is expected where guards are tangent (the MICP meets them to SCIP's
    feasibility tolerance, and the optimum moves like its square root).  A polish *below* by more
    than ``POLISH_TOL`` means SCIP stopped short of the sequence's continuous optimum (paper mode on
    19 and 30 boxes: 2.6e-5 and 1.5e-5 dearer, where its gap limit and its 1e-6 feasibility tolerance
    meet): the polished plan (the same actions, validated) is returned instead, its bound no higher
    than its cost, and ``checks["polished_from"]`` keeps the MICP's objective.  Below SCIP's own bound
    by more than the tolerance, the MICP's continuous part would be wrong: that is warned about.
    """
    from .polish import polish_plan

    pol = polish_plan(task, plan)
    if pol.status != "optimal":
        plan.checks["polish_status"] = pol.status
        return plan
    diff = (pol.objective - plan.objective) / max(1.0, abs(plan.objective))
    plan.checks["polish_objective"] = pol.objective
    plan.checks["polish_relative_difference"] = diff
    if diff >= -POLISH_TOL:
        return plan
    if plan.bound is not None and pol.objective < plan.bound - POLISH_TOL * max(1.0, abs(plan.bound)):
        log.warning("SCIP's bound %.8g lies %.3g (relative) above a plan of its own actions (cvxpy's, %.8g): "
                    "numerically off; the bound becomes that plan's cost", plan.bound,
                    (plan.bound - pol.objective) / max(1.0, abs(plan.bound)), pol.objective)
    got = _reoptimised(task, ir, plan, plan.status, plan.bound, pol)
    if not got[1].valid:
        return plan
    better = got[0]
    log.info("cvxpy re-solved the plan's continuous part %.3g (relative) cheaper: %.8g -> %.8g", -diff,
             plan.objective, better.objective)
    _record_check(better, got[1])
    better.timing_s, better.message = plan.timing_s, plan.message
    better.checks = dict(plan.checks, polished_from=plan.objective)
    return better


JAX_ABOVE = 200_000  # funnels x state entries beyond which JAX's 1-3 s compile pays for itself


def _backend(task: GroundTask, backend: str) -> str:
    """``auto``: numpy for small tasks, JAX for large ones (measured by benchmarks/graph.py: warm JAX is
    about 2x numpy on the paper's tasks, 5x on levels at 1000 boxes, but each shape bucket compiles once)."""
    if backend != "auto":
        return backend
    return "jax" if len(task.actions) * max(1, task.n_state) > JAX_ABOVE else "numpy"


def _has_costs(task: GroundTask) -> bool:
    return any(a.cost is not None for a in task.actions)


def _total(timing: dict[str, float], t_start: float) -> dict[str, float]:
    out = {k: round(v, 4) for k, v in timing.items()}
    out["total"] = round(time.perf_counter() - t_start, 4)
    return out
