"""One SCIP solve of one built model: its parameters, its event handlers, its outcome.

:func:`solve` takes a pyscipopt model and a :class:`Setup` (what the model is for: a goal-by-goal
stage, a cutoff model, a model holding a start), sets SCIP's parameters for it and solves, without
the GIL, so that a model in another thread solves meanwhile; it returns an :class:`Outcome`.  The
models of one proof share an :class:`Incumbent`.  Building the model and giving it its start is the
policy's part (:mod:`gtpmip.solve.policy.models`).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from gtpmip.logs import logger
from gtpmip.solve.options import OPTIMALITY_GAP
from gtpmip.solve.status import Status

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
class Setup:
    """What SCIP is told about one model: what it is for, the proof it is part of, and the user's options.

    ``small``: a goal-by-goal stage (:data:`STAGE_GAP`, no cuts, one round of nonlinear propagation);
    ``cutoff``: only plans cheaper than it count ('infeasible': there is none; heuristics off, depth
    first); ``below``: that objective limit alone, the model's heuristics and node selection unchanged
    (it looks for a cheaper plan rather than proving there is none); ``started``: the model holds a
    complete start (randomized rounding off); ``partial``: SCIP completes its start (``START_SETTINGS``);
    ``loose``: SCIP's default feasibility tolerance rather than ``SCIP_SETTINGS``'.  ``live``: the
    proof's shared incumbent, offered this model's incumbents and, with a cutoff, followed by it
    (:class:`_Cutoff`, which takes ``extend``, ``covered`` and ``narrower``).
    """

    gap: float | None = None  # the caller's relative gap (None: OPTIMALITY_GAP)
    loose: bool = False
    small: bool = False
    cutoff: float | None = None
    below: float | None = None
    started: bool = False
    partial: bool = False
    live: Incumbent | None = None
    extend: Callable[[float], float | None] | None = None  # extend(cost): a later deadline, or None
    covered: float = math.inf  # at or below this cost the path bound covers the model's plans
    narrower: Callable[[float], list | None] | None = None  # narrower(cost): fewer orders to start again over
    threads: int = 1
    verbose: bool = False
    filter_stderr: bool = False


@dataclass
class Outcome:
    """What one SCIP solve ended with (``solved`` False: it never started, the solve being stopped)."""

    solved: bool
    status: Status = Status.TIME_LIMIT
    objective: float | None = None
    bound: float | None = None
    seconds: float = 0.0
    root_bound: float | None = None
    first_incumbent_s: float | None = None  # SCIP seconds to the first incumbent
    cutoff: float | None = None  # the objective limit in force at the end ('infeasible': nothing below it)
    restart: list | None = None  # a cutoff model stopped to start again over these orders (:class:`_Cutoff`)


# SCIP's statuses that end a model before it is proven: a plan if one was found, as at the time limit
_STOPPED = ("timelimit", "userinterrupt", "nodelimit", "sollimit")


def solve(m, setup: Setup, deadline: float | None, stop: threading.Event) -> Outcome:
    """Solve the model ``m`` as ``setup`` says, by ``deadline`` (``time.perf_counter()``; SCIP's least
    time limit is one second) unless ``stop`` is set first (the user's Ctrl-C: the models beside stop
    too, and no other starts)."""
    progress, limit = _configure(m, setup)
    if deadline is not None:
        m.setParam("limits/time", max(1.0, deadline - time.perf_counter()))
    with soplex_filtered(setup.filter_stderr and not setup.verbose):
        if not optimize(m, stop):
            return Outcome(False, cutoff=setup.cutoff)
    scip = m.getStatus()
    has_sol = m.getNSols() > 0
    if scip == "gaplimit" and m.getGap() <= OPTIMALITY_GAP:
        scip = "optimal"
    status = {"optimal": Status.OPTIMAL, "infeasible": Status.INFEASIBLE, "gaplimit": Status.FEASIBLE,
              "unbounded": Status.UNBOUNDED}.get(scip, Status.TIME_LIMIT if scip in _STOPPED else Status.ERROR)
    if status is Status.ERROR:
        log.warning("SCIP ended with status %r", scip)
    if status is Status.OPTIMAL and not has_sol:
        status = Status.INFEASIBLE
    root = m.getDualboundRoot() if m.getNNodes() > 0 else None
    first = 0.0 if setup.started and has_sol and progress.first is None else progress.first
    return Outcome(True, status, m.getObjVal() if has_sol else None,
                   m.getDualbound() if has_sol or status is Status.TIME_LIMIT else None, m.getSolvingTime(),
                   root if root is not None and abs(root) < 1e19 else None,  # SCIP's infinity: solved in presolve
                   first, setup.cutoff if limit is None else limit.applied, None if limit is None else limit.restart)


def _configure(m, setup: Setup) -> tuple[_Progress, _Cutoff | None]:
    """SCIP's parameters and event handlers for what the model is for."""
    if setup.verbose:
        m.hideOutput(False)
    m.setParam("limits/gap", STAGE_GAP if setup.small else OPTIMALITY_GAP if setup.gap is None else setup.gap)
    set_tolerances(m, setup.loose)
    m.setHeuristics(SCIP_PARAMSETTING.FAST)  # sub-NLP heuristics dominated the time on small models
    m.setParam("heuristics/completesol/freq", 0)  # FAST turns off completing a MIP start: keep it
    if setup.started or setup.partial:
        # Randomized rounding looks for a first plan, which a start already is, and it does not watch
        # the clock: in 19 boxes' full model (115k rows after presolve, 367k cliques) its one call at the
        # root took 59 s, and the solve ended 15-50 s past its time limit (scaling.py: 310.8 / 342.6 s)
        m.setParam("heuristics/randrounding/freq", -1)
    if setup.partial:
        for param, value in START_SETTINGS.items():
            m.setParam(param, value)
    # A cutoff model (a longer skeleton, :func:`gtpmip.solve.policy.free_order.by_lengths`) is an infeasibility
    # proof with a weak root bound either way (four boxes, ten non-motion actions: 6.4 with cuts, 0.9 without,
    # against the cutoff 81.04): separating there costs more than it prunes, 69 s against 44 s to 'infeasible'.
    # A goal-by-goal stage (small) is solved in tenths of a second, and cuts and repeated propagation of
    # its nonlinear rows were most of that: without them the 31 stages of 30 boxes of task 2 took 3.3 s
    # of SCIP, not 6.2 s (greedy 8.4 s -> 5.4 s, the same plan to 1e-6; 19 boxes 3.9 s -> 3.0 s)
    m.setSeparating(SCIP_PARAMSETTING.OFF if setup.cutoff is not None or setup.small else SCIP_PARAMSETTING.FAST)
    if setup.small:
        m.setParam("constraints/nonlinear/maxproprounds", 1)
    if setup.cutoff is not None:
        # and its heuristics look for plans it is there to rule out (39-42 s against 44-48 s); off, it
        # calls no NLP solver, so it may run beside another model (Ipopt's MUMPS is not thread-safe).
        # Every node above the cutoff must be closed in any order: depth first, with the least LP
        # restarts, did it in 47-48 s against 56 s (three settings of the branching rule each way),
        # and four boxes went from 64 s to 54 s (medians of 3, side by side with the schema model)
        m.setHeuristics(SCIP_PARAMSETTING.OFF)
        m.setParam("nodeselection/dfs/stdpriority", DEPTH_FIRST)
        m.setObjlimit(setup.cutoff)
    elif setup.below is not None:
        m.setObjlimit(setup.below)
    if setup.threads > 1:
        m.setParam("lp/threads", setup.threads)
    progress = _Progress(setup.live)
    m.includeEventhdlr(progress, "gtpmip_progress", "logs incumbents")
    limit = None
    if setup.live is not None and setup.cutoff is not None:
        limit = _Cutoff(setup.live, setup.cutoff, setup.extend, setup.covered, setup.narrower)
        m.includeEventhdlr(limit, "gtpmip_cutoff", "follows the shared incumbent")
    return progress, limit


DEPTH_FIRST = 1_000_000  # above every other node selector's standard priority (SCIP's largest is 200,000)


def set_tolerances(m, loose: bool, default_relax: bool = False) -> None:
    """``SCIP_SETTINGS`` on a model, less the feasibility tolerance for a ``loose`` model (SCIP's
    default 1e-6) and the bound relaxation where ``default_relax`` (a skeleton's twin: see
    :func:`gtpmip.solve.policy.models.complete_start`)."""
    for param, value in SCIP_SETTINGS.items():
        if param == "numerics/feastol" and loose:
            continue
        if param == "constraints/nonlinear/varboundrelax" and default_relax:
            continue
        m.setParam(param, value)


def solve_twin(m, deadline: float | None, stop: threading.Event, filter_stderr: bool,
               feastol: float | None = None) -> bool:
    """Solve a twin model (a start's completion, its discrete part fixed) by ``deadline``, at ``feastol``
    where given: False where the solve was stopped before it started."""
    if feastol is not None:
        m.setParam("numerics/feastol", feastol)
    if deadline is not None:
        m.setParam("limits/time", max(1.0, deadline - time.perf_counter()))
    with soplex_filtered(filter_stderr):
        return optimize(m, stop)
