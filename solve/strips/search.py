"""Pure STRIPS tasks: a state-change encoding and a SAT-planning horizon policy.

A task with no continuous state, no controls and unit action costs (the
competition benchmarks) gets a leaner and stronger model than the hybrid
encoder's, and a different horizon policy.

**Model at horizon T** (exactly T actions, one per step).  Binary ``q[t][a]``
for the actions the graph allows at step t, binary ``p[t][f]`` where the
graph leaves the atom open (else the constant it must be).  With one action
per step, preconditions aggregate: ``sum of q[t][a] over the actions that
need f <= p[t][f]``.  Effects follow the state-change formulation of Vossen
et al.: an action whose precondition deletes f lowers it by exactly one, an
action that adds f where the graph proves f false (f is mutex with one of its
preconditions) raises it by exactly one, so for most atoms

    p[t+1][f] = p[t][f] + sum(exact adders) - sum(precondition deleters),

an equality whose LP relaxation keeps every invariant of the domain (the
blocks-world "a block is on one thing, held or on the table" is a sum of
these).  Atoms that an action may set while already true, or clear while
already false, keep the four-inequality form.  Action landmarks
(:mod:`gtpmip.hfg.landmarks`) occur at some step.  There is no objective: the model
is a feasibility test.

**Horizon policy** (as in SAT planning): the graph's first goal level L is a
lower bound on the number of actions; test T = L, L+1, ... in turn.  The
first feasible T is the optimal length, since every shorter length was
proven infeasible.  Feasibility tests near the optimal length are what SCIP
does fast (blocks 9-0: 0.2-2 s each); a fewest-actions model at a horizon
well above the optimum is what it does slowly (80 s at 34 against 2.7 s at
30), which is why the hybrid policy's geometric growth is not used here.  A
greedy plan (:mod:`gtpmip.solve.strips.greedy`) caps the search: when every
horizon below its length is infeasible it is optimal, and when the time
limit ends the proof it is returned with the proven lower bound.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from gtpmip.hfg.ground import GroundTask
from gtpmip.hfg.landmarks import action_landmarks
from gtpmip.logs import logger
from gtpmip.solve.backend.scip import CONST, SCIP_PARAMSETTING, SCIP_STAGE, Expr, Model, quicksum

from .greedy import NoPlan, greedy_strips

log = logger(__name__)


def is_strips(task: GroundTask) -> bool:
    """No continuous state, no controls, no costs besides counting actions: this module's tasks."""
    return (task.n_state == 0 and task.stage_cost is None and task.count_actions
            and not task.goal_constraints and not task.always and not task.final and not task.separations
            and all(a.n_controls == 0 and a.cost is None and not a.guards and not a.effects and not a.conditioned
                    for a in task.actions))


@dataclass
class Trial:
    """One feasibility test: the horizon, SCIP's answer, the plan's actions when feasible, seconds."""

    T: int
    status: str  # "feasible", "infeasible" or "time_limit"
    actions: list[int] | None
    encode_seconds: float
    solve_seconds: float
    size: dict[str, int]


@dataclass
class Step:
    """What the model needs of step ``t``: from level t of the graph and the task.

    ``need[f]`` / ``avoid[f]``: the step's actions with f as a positive / negative precondition.
    ``plus``, ``minus``: exact +1 / -1 changes of f; ``sets``, ``clears``: actions that make f true /
    false where it may already be so.  ``cliques``: a cover of level t's mutex pairs among its open atoms.
    """

    actions: list[int]
    value: np.ndarray  # per atom at level t: 0 or 1 where the graph decides it, else -1 (open)
    need: dict[int, list[int]]
    avoid: dict[int, list[int]]
    plus: dict[int, list[int]]
    minus: dict[int, list[int]]
    sets: dict[int, list[int]]
    clears: dict[int, list[int]]
    cliques: list[list[int]]


class Steps:
    """The steps of a task's graph, built on first use; steps past the graph's fixed point share one."""

    def __init__(self, task: GroundTask, graph) -> None:
        self.task, self.graph = task, graph
        self._cache: dict[int, Step] = {}

    def __getitem__(self, t: int) -> Step:
        off = self.graph.leveled_off_at
        key = t if off is None else min(t, off + 1)  # levels past the fixed point are the same
        if key not in self._cache:
            self._cache[key] = self._step(self.graph.level(t))
        return self._cache[key]

    def _step(self, lvl) -> Step:
        task = self.task
        value = np.where(~lvl.atoms, 0, np.where(~lvl.atoms_false, 1, -1))
        mutex = lvl.mutex_matrix()
        lists: tuple[dict[int, list[int]], ...] = ({}, {}, {}, {}, {}, {})
        need, avoid, plus, minus, sets, clears = lists
        for a in map(int, lvl.actions):
            act = task.actions[a]
            pre = [int(f) for f in act.pre_pos]
            absent = set(int(f) for f in act.pre_neg)
            false_before = absent | set(np.flatnonzero(mutex[pre].any(axis=0)).tolist() if pre else [])
            added = set(int(f) for f in act.add)
            for f in pre:
                need.setdefault(f, []).append(a)
            for f in absent:
                avoid.setdefault(f, []).append(a)
            for f in added - set(pre):
                (plus if f in false_before else sets).setdefault(f, []).append(a)
            for f in set(int(f) for f in act.delete) - added - false_before:
                (minus if f in pre else clears).setdefault(f, []).append(a)
        return Step([int(a) for a in lvl.actions], value, *lists,
                    _cliques(mutex, [int(f) for f in np.flatnonzero(value < 0)]))


class StripsModel:
    """The pyscipopt feasibility model "exactly ``T`` actions", grown one step at a time.

    The horizon policy tests T, T+1, ...: each test adds one step (its actions, atoms, preconditions,
    state change and cliques) to the model of the previous one, and moves the goal from the old last
    level to the new one (as variable bounds), instead of building every model anew.
    """

    def __init__(self, task: GroundTask, steps: Steps) -> None:
        self.task, self.steps, self.T = task, steps, 0
        m = self.model = Model(f"{task.problem.name}_strips")
        m.hideOutput()
        # no objective, so cutting planes only slow the search down (gripper 1: 1.8 s -> 0.25 s at 11),
        # and finding a plan is the work of heuristics (logistics 4-0 at 20: 35 s -> 6.5 s; never worse
        # on blocks 7-1, 9-0, gripper 2 or miconic 5)
        m.setSeparating(SCIP_PARAMSETTING.OFF)
        m.setHeuristics(SCIP_PARAMSETTING.AGGRESSIVE)
        self.q: list[dict[int, object]] = []
        self.p = [self._atoms(steps[0], 0)]
        self.dead = False  # no plan passes the steps built so far, whatever the horizon
        self._landmarks = {a: None for a in action_landmarks(task)}  # action -> its "occurs" row
        self._cliques(0)

    def extend(self) -> None:
        """Add step ``T`` (level ``T + 1``): the model of exactly ``T + 1`` actions."""
        m, t = self.model, self.T
        if m.getStage() != SCIP_STAGE.PROBLEM:  # after a solve, back to the original problem
            m.freeTransform()
        st = self.steps[t]
        if not st.actions:
            self.dead = True
        qt = {a: m.addVar(vtype="B", name=f"q_{t}_{a}") for a in st.actions}
        self.q.append(qt)
        if qt:
            m.addCons(quicksum(qt.values()) == 1)
        self.p.append(self._atoms(self.steps[t + 1], t + 1))
        self._step(st, qt, self.p[t], self.p[t + 1])
        self._cliques(t + 1)
        for a, row in self._landmarks.items():
            if a not in qt:
                continue
            if row is None:
                self._landmarks[a] = m.addCons(qt[a] >= 1)
            else:
                m.addConsCoeff(row, qt[a], 1.0)
        self.T = t + 1

    def _cliques(self, t: int) -> None:
        for clique in self.steps[t].cliques:
            self.model.addCons(quicksum(self.p[t][f] for f in clique) <= 1)

    def _atoms(self, st: Step, t: int) -> list:
        """Level ``t``'s atoms: 0.0 / 1.0 where the graph decides them, else a binary."""
        return [float(v) if v >= 0 else self.model.addVar(vtype="B", name=f"p_{t}_{f}")
                for f, v in enumerate(st.value)]

    def _step(self, st: Step, qt: dict, pt: list, nxt: list) -> None:
        """Preconditions (aggregated over the step's one action) and state change per atom."""
        m = self.model

        def total(groups: dict[int, list[int]], f: int):
            return quicksum(qt[a] for a in groups.get(f, ()))

        for f in st.need:
            m.addCons(total(st.need, f) <= pt[f])
        for f in st.avoid:
            m.addCons(total(st.avoid, f) <= 1 - pt[f])
        for f in range(len(pt)):
            up, down = total(st.plus, f), total(st.minus, f)
            change = nxt[f] - pt[f]
            if f not in st.sets and f not in st.clears:
                self._add(change - up + down, "==")
                continue
            loose_up, loose_down = total(st.sets, f), total(st.clears, f)
            self._add(change - up - loose_up, "<=")
            self._add(up - down - loose_down - change, "<=")
            self._add(up + loose_up - nxt[f], "<=")
            self._add(nxt[f] - 1 + down + loose_down, "<=")

    def _add(self, e, sense: str) -> None:
        """``e <= 0`` or ``e == 0``; over constants only, a check (a false one makes the model infeasible)."""
        e = e if isinstance(e, Expr) else Expr() + e
        if any(len(term) for term in e.terms):
            self.model.addCons(e <= 0 if sense == "<=" else e == 0)
            return
        value = e.terms.get(CONST, 0.0)
        if value > 1e-9 or (sense == "==" and value < -1e-9):
            self.dead = True

    def _goal(self, value: float | None) -> bool:
        """Fix the goal atoms of the last level (``value`` None: release them); False if a constant misses."""
        met = True
        for ids, want in ((self.task.goal_pos, 1.0), (self.task.goal_neg, 0.0)):
            for f in ids:
                v = self.p[self.T][int(f)]
                if not _open(v):
                    met = met and v == want
                elif value is None:
                    self.model.chgVarLb(v, 0.0)
                    self.model.chgVarUb(v, 1.0)
                elif want == 1.0:
                    self.model.chgVarLb(v, 1.0)
                else:
                    self.model.chgVarUb(v, 0.0)
        return met

    def size(self) -> dict[str, int]:
        m = self.model
        return dict(binaries=m.getNBinVars(), continuous=0, constraints=m.getNConss())

    def solve(self, deadline: float | None) -> tuple[str, list[int] | None]:
        """Is there a plan of exactly ``T`` actions?  ("feasible" with its actions, "infeasible", "time_limit")."""
        if self.dead or any(row is None for row in self._landmarks.values()):
            return "infeasible", None
        if not self._goal(1.0):  # a goal atom the graph decides the wrong way at this level
            self._goal(None)
            return "infeasible", None
        m = self.model
        if deadline is not None:
            m.setParam("limits/time", max(0.1, deadline - time.perf_counter()))
        m.optimize()
        status = "feasible" if m.getNSols() > 0 else "infeasible" if m.getStatus() == "infeasible" else "time_limit"
        actions = None
        if status == "feasible":
            sol = m.getBestSol()
            actions = [next(a for a, qa in qt.items() if m.getSolVal(sol, qa) > 0.5) for qt in self.q]
        m.freeTransform()
        self._goal(None)
        return status, actions


def _open(v) -> bool:
    return not isinstance(v, float)


def _cliques(mutex: np.ndarray, atoms: list[int]) -> list[list[int]]:
    """A greedy cover of the mutex pairs among ``atoms`` by cliques: each becomes one ``sum <= 1`` row.

    SCIP's presolve reasons on these cliques (probing, the clique table): with them the tests of
    blocks 9-0 take 0.1-0.5 s each, without any mutex rows 2-3 s.
    """
    idx = np.asarray(atoms, dtype=np.int64)
    adj = mutex[np.ix_(idx, idx)].copy()
    np.fill_diagonal(adj, False)
    out = []
    while adj.any():
        i = int(np.argmax(adj.sum(axis=1)))
        clique = [i]
        cand = adj[i].copy()
        while cand.any():
            j = int(np.flatnonzero(cand)[np.argmax(adj[cand].sum(axis=1))])
            clique.append(j)
            cand &= adj[j]
        adj[np.ix_(clique, clique)] = False
        out.append([int(idx[k]) for k in clique])
    return out


@dataclass
class Search:
    """The outcome of the horizon policy: a plan's actions (or None) and what is proven about them."""

    actions: list[int] | None
    status: str  # "optimal", "time_limit" (a plan not proven optimal, or none), "infeasible", "error" (none
    # of at most max_levels actions, and none proven impossible)
    lower: int  # every plan has at least this many actions
    reason: str
    tests: list[Trial]
    greedy_seconds: float


def search(task: GroundTask, graph, deadline: float | None, max_levels: int, verbose: bool = False) -> Search:
    """Ascending feasibility tests from the graph's first goal level, capped by a greedy plan."""
    t0 = time.perf_counter()
    try:
        greedy = greedy_strips(task, _share(deadline, 0.5))  # a plan matters most under a short limit
    except NoPlan as none:
        return Search(None, "infeasible", 0, f"the greedy search proved it: {none}", [], time.perf_counter() - t0)
    g_secs = time.perf_counter() - t0
    log.info("greedy plan: %s (%.2f s)", f"{len(greedy)} actions" if greedy is not None else "none", g_secs)
    L = graph.first_goal_level
    cap = min(len(greedy), max_levels + 1) if greedy is not None else max_levels + 1
    model = StripsModel(task, Steps(task, graph))
    if verbose:
        model.model.hideOutput(False)
    tests: list[Trial] = []
    T = L
    while T < cap:
        t1 = time.perf_counter()
        while model.T < T:
            model.extend()
        size = model.size()
        t2 = time.perf_counter()
        status, actions = model.solve(deadline)
        test = Trial(T, status, actions, t2 - t1, time.perf_counter() - t2, size)
        tests.append(test)
        log.info("horizon %d: %s (%d binaries; encode %.2f s, solve %.2f s)", T, test.status,
                 test.size["binaries"], test.encode_seconds, test.solve_seconds)
        if test.status == "feasible":
            return Search(test.actions, "optimal", T, _why(L, T, "feasible at"), tests, g_secs)
        if test.status == "time_limit":
            why = f"the time limit ended the test of horizon {T}; " + (
                f"every horizon from {L} to {T - 1} is infeasible" if T > L else f"{L} is the graph's bound")
            return Search(greedy, "time_limit", T, why + (", the plan is the greedy one" if greedy else ""),
                          tests, g_secs)
        T += 1
    if greedy is not None and len(greedy) <= T:
        return Search(greedy, "optimal", T, _why(L, T, "the greedy plan's length"), tests, g_secs)
    if greedy is not None:
        return Search(greedy, "feasible", T, f"every horizon from {L} to {max_levels} (max_levels) is "
                      f"infeasible; the plan is the greedy one", tests, g_secs)
    return Search(None, "error", T, f"no plan of at most {max_levels} actions (every horizon from {L} is "
                  f"infeasible; not proven unsolvable: a larger max_levels, --max-levels, searches further)",
                  tests, g_secs)


def _why(L: int, T: int, what: str) -> str:
    if T == L:
        return f"the graph's first goal level {L}, {what} it"
    return f"every horizon from the graph's first goal level {L} to {T - 1} is infeasible; {what} {T}"


def _share(deadline: float | None, share: float) -> float | None:
    return None if deadline is None else time.perf_counter() + share * max(0.0, deadline - time.perf_counter())
