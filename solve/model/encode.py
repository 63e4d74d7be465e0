"""One MICP for a fixed horizon: the paper's Eq. 1-9 as a pyscipopt model, built from the graph.

Variables exist only where the Hybrid Funnel Graph says something can
happen: an action binary ``q[t][a]`` for each funnel applicable at level t;
an atom binary ``p[t][f]`` only where the atom may hold *and* may have changed
since the previous level (otherwise the previous level's variable, or the
constant, is reused); a state variable ``x[t][i]`` only where some applicable
funnel of step t-1 sets entry i (otherwise it *is* ``x[t-1][i]``, which is the
continuous frame axiom for free).  Bounds come from the graph's levels, and
every big-M constant is the range of the switched expression over those
bounds (``gtpmip.hfg.intervals``), never an arbitrary large number.

Switched constraints: linear guards, effects and region constraints are
big-M rows with ``M`` from their range on the graph's box (SCIP indicator
constraints where that range is unbounded); nonlinear (quadratic or cone)
ones are ``g(z) <= M (1 - q)`` with ``M`` the upper end of ``g``'s range.

Compressed motion (:mod:`gtpmip.solve.model.compress`): with a ``compression``, the model
has ``slots`` levels, each a *run*: a compressible action repeated ``k``
times (an integer ``k[s][a]`` in ``[q, K q]``, its control the run's total
``U`` in ``k`` times the unit box, so ``k = 0`` forces ``U = 0``), or one
other action, or idle.  The runs' durations sum to at most the unit horizon
``T``; the stage cost of a run is ``c >= Q(delta) / k``, written as the
rotated cone ``c * k >= Q(delta)``.  The graph is then the compressed task's
(level s bounds the state after s runs).
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field

import numpy as np

from gtpmip.dsl.errors import GtpmipError
from gtpmip.dsl.expr import Lowered
from gtpmip.hfg.ground import GroundConstraint, GroundTask, UnionOfRegions
from gtpmip.hfg.intervals import IntervalForm, affine_range
from gtpmip.hfg.landmarks import action_landmarks, untouched_before
from gtpmip.solve.backend.scip import Model, quicksum

from .compress import Compression, RunStep, Start, expand, is_control_guard
from .skeleton import group_of


class EncodingError(GtpmipError):
    """The problem cannot be encoded (an unbounded switched constraint, a missing initial value)."""


@dataclass
class ModelSize:
    binaries: int
    continuous: int
    constraints: int

    def as_dict(self) -> dict[str, int]:
        return {"binaries": self.binaries, "continuous": self.continuous, "constraints": self.constraints}


def _form(low: Lowered) -> IntervalForm:
    form = getattr(low, "_interval_form", None)
    if form is None:
        form = IntervalForm.of(low)
        low._interval_form = form  # type: ignore[attr-defined]
    return form


def _is_var(v) -> bool:
    return not isinstance(v, (float, int, np.floating))


@dataclass
class _Disjunct:
    """One disjunct of a group level's hull (:meth:`Encoding._hull_guards`): what its copies are made from.

    Level ``t``, action ``a``, the disjunct's binary ``w`` (the action's, or one region's), the
    action's ``z = [x_t, u_a,t]`` with its box ``lo, hi`` (:meth:`Encoding._z`), and ``copies``: each
    column's copy made so far (column -> its variable), shared by the disjunct's constraints and effects.
    """

    t: int
    a: int
    w: object
    zs: list
    lo: np.ndarray
    hi: np.ndarray
    copies: dict[int, object] = field(default_factory=dict)


@dataclass
class Encoding:
    """The pyscipopt model of a task at horizon ``T`` and the variables needed to read a plan back."""

    task: GroundTask
    graph: object
    T: int
    objective: str = "problem"  # "problem" (the task's objective) or "count" (number of actions)
    compression: Compression | None = None
    slots: int | None = None  # levels of a compressed model (runs); T is then the unit horizon
    order: str = "free"  # "fixed": the goal's atoms become true in the order the goal lists them (paper mode)
    # switched disc guards as the inscribed regular polygon with this many sides (None: the exact disc)
    disc_sides: int | None = None
    # a fixed sequence (:mod:`gtpmip.solve.model.skeleton`, forced or a start's): level s may take only skeleton[s]'s
    # action (or one of its group), and must when it is required; its levels are the runs (``slots``)
    skeleton: list[tuple[int, bool]] | None = None
    # a group skeleton's counted groups and hull cuts (_counted_groups, _hull_guards): valid, tighter
    hull: bool = True
    # the orders (ground actions) in which plans may first take the order bound's landmarks, where every
    # other order is proven too dear (:meth:`gtpmip.solve.bounds.order_bound.OrderBound.first_orders`); None: any order
    first_orders: list[tuple[int, ...]] | None = None
    # past it (time.perf_counter()) the levels stop being built: the model is then :attr:`unfinished`
    deadline: float | None = None
    model: Model = field(init=False)
    infeasible_reason: str | None = field(default=None, init=False)
    # a violated constraint over entries no action changes: no horizon can help
    permanent: bool = field(default=False, init=False)
    # the deadline came while the levels were built: a part of the model, never to be solved (30 boxes of
    # task 2 at the goal-by-goal plan's 335 unit steps: 25 s to encode, where the solve had 60 s in all)
    unfinished: bool = field(default=False, init=False)

    def __post_init__(self) -> None:
        self.L = self.slots if self.compression is not None else self.T
        self.model = Model(f"{self.task.problem.name}_T{self.T}" + (f"_S{self.L}" if self.compression else ""))
        self.model.hideOutput()
        self.q: list[dict[int, object]] = []
        self.k: list[dict[int, object]] = []  # run lengths of compressible actions (compressed models)
        self.dur: list = []  # unit steps of each level: the run's length, 1 for another action, 0 idle
        self.u: list[dict[int, list]] = []
        self.x: list[list] = []
        self.p: list[list] = []
        self._costs: list = []
        # disjunctions for fix_choices: (on, zs, [(pick, test of known values of zs: its disjunct holds)])
        self._choices: list = []
        self._untouched_of: dict[int, set[int]] = {}  # _untouched's answers, per action
        self._build()

    # ------------------------------------------------------------------ helpers
    def _z(self, t: int, a: int | None) -> tuple[list, np.ndarray, np.ndarray]:
        """The vector z = [x_t, u_a,t] as SCIP variables/constants, with its box."""
        lvl = self.graph.level(t)
        zs = list(self.x[t])
        lo, hi = lvl.lower.astype(float), lvl.upper.astype(float)
        if a is not None:
            zs = zs + self.u[t][a]
            lo = np.concatenate([lo, lvl.control_lower[a]])
            hi = np.concatenate([hi, lvl.control_upper[a]])
        return zs, lo, hi

    def _affine(self, low: Lowered, zs: list):
        return low.const + quicksum(float(c) * zs[k] for k, c in zip(low.cols, low.lin) if c)

    def _convex(self, low: Lowered, zs: list):
        """A convex expression: squares from the interval form's split, cones through epigraph variables."""
        form = _form(low)
        if form.concave:
            raise EncodingError("internal: a concave expression reached the encoder")
        expr = form.c + quicksum(float(c) * zs[k] for k, c in zip(form.cols, form.n) if c)
        for row, mk in zip(form.V, form.m):
            term = mk + quicksum(float(c) * zs[k] for k, c in zip(form.cols, row) if abs(c) > 1e-15)
            expr = expr + term * term
        for w, A, c0 in low.norms:
            s = self.model.addVar(lb=0.0, name="cone")
            rows = [c0[r] + quicksum(float(c) * zs[k] for k, c in zip(low.cols, A[r]) if c) for r in range(len(A))]
            self.model.addCons(quicksum(e * e for e in rows) <= s * s)
            expr = expr + w * s
        return expr

    def _constant_value(self, low: Lowered, zs: list) -> float | None:
        if any(_is_var(zs[k]) for k in low.cols):
            return None
        z = np.zeros(max(low.cols, default=-1) + 1)
        for k in low.cols:
            z[k] = float(zs[k])
        return low.value(z)

    def _add(self, c: GroundConstraint, zs: list, where: str) -> None:
        """An unconditional constraint (constants are checked here and never reach SCIP)."""
        v = self._constant_value(c.lowered, zs)
        if v is not None:
            if _violated(c.sense, v):
                self.infeasible_reason = self.infeasible_reason or (
                    f"{where}: '{c.text}' is violated by {abs(v):.4g} on values no action can change")
                self.permanent = True
            return
        if c.lowered.is_affine:
            e = self._affine(c.lowered, zs)
            self.model.addCons(e == 0 if c.sense == "==" else e <= 0)
        else:
            self.model.addCons(self._convex(c.lowered, zs) <= 0)

    def _add_switched(self, c: GroundConstraint, zs: list, box: tuple[np.ndarray, np.ndarray], on, where: str):
        """``c`` holds when the binary ``on`` is 1."""
        if not _is_var(on):
            if on:
                self._add(c, zs, where)
            return
        low = c.lowered
        if low.is_affine:
            v = self._constant_value(low, zs)
            if v is not None:
                if _violated(c.sense, v):
                    self.model.addCons(on == 0)
                return
            lo, hi = _form(low).range(*box)
            self._switch_linear(self._affine(low, zs), lo, hi, c.sense, on)
            return
        if self.disc_sides and self._inner_polygon(low, zs, box, on):
            return
        _, big = _form(low).range(*box)
        if not np.isfinite(big):
            unbounded = [self._name(k) for k in low.cols if not (np.isfinite(box[0][k]) and np.isfinite(box[1][k]))]
            raise EncodingError(f"{where}: the constraint '{c.text}' cannot be switched off: "
                                f"{', '.join(unbounded) or 'its range'} is unbounded at this step")
        self.model.addCons(self._convex(low, zs) <= max(big, 0.0) * (1 - on))
        self._implied_cuts(low, zs, box, on)

    def _inner_polygon(self, low: Lowered, zs: list, box, on) -> bool:
        """A disc guard ``(m1 + V1 z)^2 + (m2 + V2 z)^2 <= R^2`` as the inscribed regular polygon, switched.

        The polygon's vertices lie on the circle, so every point it allows meets the exact guard: a
        plan found with it is valid as it stands (the cost is at most that of shrinking the reach by
        the factor cos(pi / sides)).  Its rows are linear, switched by big-M from the graph's box.
        Guards of another shape (a linear part, norms, more squares) keep the exact form: False.
        """
        form = _form(low)
        if form.concave or len(form.V) != 2 or np.any(form.n) or low.norms or form.c >= 0:
            return False
        sides = self.disc_sides
        inner = math.sqrt(-form.c) * math.cos(math.pi / sides)
        lo, hi = box[0][form.cols], box[1][form.cols]
        for k in range(sides):
            cos, sin = math.cos(2 * math.pi * k / sides), math.sin(2 * math.pi * k / sides)
            a = cos * form.V[0] + sin * form.V[1]
            c0 = cos * form.m[0] + sin * form.m[1] - inner
            e = c0 + quicksum(float(c) * zs[j] for j, c in zip(form.cols, a) if abs(c) > 1e-15)
            self._switch_linear(e, *affine_range(a, c0, lo, hi), "<=", on)
        return True

    def _implied_cuts(self, low: Lowered, zs: list, box, on) -> None:
        """Linear consequences of a switched convex guard (``|xr - xb| <= r`` from a disc), switched too.

        The conic big-M alone gives SCIP a weak relaxation; these cuts are implied by the guard on the
        graph's box (``IntervalForm.linear_cuts``), so they remove no feasible point.
        """
        cuts = _form(low).linear_cuts(*box)
        if not cuts:
            return
        cols = low.cols
        for a, lb, ub in cuts:
            e = quicksum(float(c) * zs[k] for k, c in zip(cols, a) if c)
            lo, hi = affine_range(a, 0.0, box[0][cols], box[1][cols])
            if np.isfinite(ub) and hi > ub + 1e-9:
                self.model.addCons(e <= ub + (hi - ub) * (1 - on))
            if np.isfinite(lb) and lo < lb - 1e-9:
                self.model.addCons(e >= lb - (lb - lo) * (1 - on))

    def _switch_linear(self, e, lo: float, hi: float, sense: str, on) -> None:
        """``e <= 0`` (or ``e == 0``) when ``on`` is 1, for an affine ``e`` with range ``[lo, hi]`` on the box.

        Big-M from the range where it is finite (a tighter LP than an indicator), else an indicator.
        """
        m = self.model
        if np.isfinite(hi):
            if hi > 0:
                m.addCons(e <= hi * (1 - on))
        else:
            m.addConsIndicator(e <= 0, on)
        if sense == "==":
            if np.isfinite(lo):
                if lo < 0:
                    m.addCons(-e <= -lo * (1 - on))
            else:
                m.addConsIndicator(-e <= 0, on)

    def _name(self, k: int) -> str:
        n = self.task.n_state
        return self.task.state_names[k] if k < n else f"control {k - n}"

    def _union(self, union: UnionOfRegions, zs, box, on, where: str) -> None:
        """At least one region holds (exactly one chosen) when ``on`` is 1 (``on`` may be the constant 1)."""
        if len(union) == 1:
            for c in union[0]:
                self._add_switched(c, zs, box, on, where)
            return None
        picks = [self.model.addVar(vtype="B", name="region") for _ in union]
        self.model.addCons(quicksum(picks) == on)
        self._choices.append((on, zs, [(pick, lambda z, region=region: _region_holds(region, z))
                                       for pick, region in zip(picks, union)]))
        for r, region in zip(picks, union):
            for c in region:
                self._add_switched(c, zs, box, r, where)
        return picks

    # ------------------------------------------------------------------ the model
    def _build(self) -> None:
        """The whole model: the start, then level by level its actions, atoms, states and guards, then
        the rows over all levels (:meth:`_across_levels`), the goal and the objective."""
        task, g = self.task, self.graph
        missing = task.missing_initial_values()
        if missing:
            raise EncodingError(f"problem '{task.problem.name}': no initial value for {', '.join(missing)}")
        self.x.append([float(v) for v in task.init_state])
        self.p.append([1.0 if b else 0.0 for b in task.init_atoms])
        # which actions of a step set each state entry: one buffer, refilled per step (:meth:`_states`)
        setters = [set() for _ in range(task.n_state)]
        marks = action_landmarks(task)
        self._once, never = self._counted_groups(set(marks))
        for t in range(self.L):
            # checked per level, as the levels are most of a large model's build time
            if self.deadline is not None and time.perf_counter() > self.deadline:
                self.unfinished = True
                return
            lvl, nxt = g.level(t), g.level(t + 1)
            qt, forced = self._actions(t, lvl, never)
            self._atoms(t, qt, forced)
            x_next = self._states(t, qt, lvl, nxt, setters)
            disjuncts = self._guards(t, qt)
            if self.hull and self.skeleton is not None and self.skeleton[t][1] and len(qt) > 1 \
                    and self._bounded_level(t, qt):
                self._hull_guards(t, qt, disjuncts, x_next, nxt)
        self._across_levels(marks)

    def _actions(self, t: int, lvl, never: set[int]) -> tuple[dict, bool]:
        """Level t's action binaries ``q[t]``, their controls ``u[t]`` and run lengths; with whether the
        level is *forced* (a skeleton's required level with one action: its binary is fixed to 1)."""
        m = self.model
        acts = [int(a) for a in lvl.actions]
        if self.skeleton is not None:
            acts = [a for a in self._skeleton_level(t, acts) if a not in never]
        required = self.skeleton is not None and self.skeleton[t][1]
        forced = required and len(acts) == 1  # its one action's binary is fixed to 1
        qt = {a: m.addVar(vtype="B", lb=1.0 if forced else 0.0, name=f"q_{t}_{a}") for a in acts}
        self.q.append(qt)
        if qt:  # a required group takes one of its actions; a single required one has its bound
            m.addCons(quicksum(qt.values()) == 1 if required and len(qt) > 1 else quicksum(qt.values()) <= 1)
        self.u.append({a: [m.addVar(lb=_fin(lo), ub=_fin(hi), name=f"u_{t}_{a}_{k}")
                           for k, (lo, hi) in enumerate(zip(lvl.control_lower[a], lvl.control_upper[a]))]
                       for a in acts})
        self._durations(t, qt)
        return qt, forced

    def _atoms(self, t: int, qt: dict, forced: bool) -> None:
        """The symbolic part of step t: preconditions on ``p[t]``, then ``p[t + 1]`` from the adds and
        deletes (a new binary only where an atom may change; elsewhere the frame keeps ``p[t]``'s)."""
        task, m = self.task, self.model
        pt = self.p[t]
        # preconditions: a constant atom either allows the action or rules it out (no row with a constant)
        for a, qa in qt.items():
            act = task.actions[a]
            for f in act.pre_pos:
                if _is_var(pt[f]):
                    m.addCons(qa <= pt[f])
                elif pt[f] == 0.0:
                    m.addCons(qa == 0)
            for f in act.pre_neg:
                if _is_var(pt[f]):
                    m.addCons(qa <= 1 - pt[f])
                elif pt[f] == 1.0:
                    m.addCons(qa == 0)
        # the binaries that add / delete each atom (an atom both deleted and added by one action is added)
        adds: dict[int, list] = {}
        dels: dict[int, list] = {}
        for a, qa in qt.items():
            act = task.actions[a]
            for f in act.add:
                adds.setdefault(int(f), []).append(qa)
            for f in act.delete:
                if f not in act.add:
                    dels.setdefault(int(f), []).append(qa)
        p_next = list(pt)
        for f in sorted(set(adds) | set(dels)):
            if f not in adds and not _is_var(pt[f]) and pt[f] == 0.0:
                continue  # deleting an atom that is false: it stays false
            # Where the next value is known, it is a constant, as the rows below would force it: a
            # forced action's effects, or an atom true that only an add touches (a motion that keeps
            # its precondition).  A skeleton's atoms are then all constants, and its mutex cuts
            # (pairs with a variable) are none: 30 boxes of task 2 had 41,500 of its 49,000 rows
            if forced or (f not in dels and not _is_var(pt[f]) and pt[f] == 1.0):
                p_next[f] = 1.0 if f in adds else 0.0
                continue
            v = m.addVar(vtype="B", name=f"p_{t + 1}_{f}")
            p_next[f] = v
            m.addCons(v <= pt[f] + quicksum(adds.get(f, [])))
            m.addCons(v >= pt[f] - quicksum(dels.get(f, [])))
            for qa in adds.get(f, []):
                m.addCons(v >= qa)
            for qa in dels.get(f, []):
                m.addCons(v <= 1 - qa)
        self.p.append(p_next)

    def _states(self, t: int, qt: dict, lvl, nxt, setters: list[set]) -> list:
        """The continuous part of step t: ``x[t + 1]`` (a new variable only where an action of the step
        sets the entry: elsewhere it *is* ``x[t]``'s, the frame axiom for free), the switched effects,
        and the frame rows that hold an entry still when none of its setters is taken."""
        task, m = self.task, self.model
        for s in setters:
            s.clear()
        for a in qt:
            for col, _ in task.actions[a].effects:
                setters[col].add(a)
        x_next = list(self.x[t])
        for i in range(task.n_state):
            if setters[i]:
                x_next[i] = m.addVar(lb=_fin(nxt.lower[i]), ub=_fin(nxt.upper[i]), name=f"x_{t + 1}_{i}")
        self.x.append(x_next)
        # effects: big-M with M the range of x_next - effect on the two levels' boxes
        for a, qa in qt.items():
            zs, lo, hi = self._z(t, a)
            for col, eff in task.actions[a].effects:
                e_lo, e_hi = _form(eff).range(lo, hi)
                diff = x_next[col] - self._affine(eff, zs)
                self._switch_linear(diff, nxt.lower[col] - e_hi, nxt.upper[col] - e_lo, "==", qa)
        # frame: an entry moves only when one of its setters is taken (indicators where the boxes are unbounded)
        for i in range(task.n_state):
            if not setters[i]:
                continue
            moved = quicksum(qt[a] for a in setters[i])
            up = nxt.upper[i] - lvl.lower[i]
            down = lvl.upper[i] - nxt.lower[i]
            if np.isfinite(up) and np.isfinite(down):
                m.addCons(x_next[i] - self.x[t][i] <= up * moved)
                m.addCons(self.x[t][i] - x_next[i] <= down * moved)
            else:
                still = m.addVar(vtype="B", name=f"still_{t}_{i}")
                m.addCons(still + moved == 1)
                m.addConsIndicator(x_next[i] - self.x[t][i] <= 0, still)
                m.addConsIndicator(self.x[t][i] - x_next[i] <= 0, still)
        return x_next

    def _guards(self, t: int, qt: dict) -> dict:
        """Step t's guards, action-conditioned task constraints and action costs, switched by the binaries.

        Returns each action's disjuncts for :meth:`_hull_guards`: ``[(its binary, or a region's of its
        first union of several regions, the constraints that then hold)]``.
        """
        task, n = self.task, self.task.n_state
        disjuncts = {}
        for a, qa in qt.items():
            act = task.actions[a]
            zs, lo, hi = self._z(t, a)
            where = f"step {t} {act.name}"
            plain = []
            for gc in act.guards:
                # a run's control guard holds on its mean control (no switching needed), not in the hull
                if a in self.k[t] and is_control_guard(gc, n):
                    self._mean_control_guard(gc, zs, self.k[t][a])
                else:
                    self._add_switched(gc, zs, (lo, hi), qa, where)
                    plain.append(gc)
            split = None
            for union in act.conditioned:
                picks = self._union(union, zs, (lo, hi), qa, where)
                if picks is None:
                    plain.extend(union[0])
                elif split is None:  # the first union of several regions splits the disjunct
                    split = [(pick, list(region)) for pick, region in zip(picks, union)]
            disjuncts[a] = [(pick, plain + region) for pick, region in split] if split else [(qa, plain)]
            if act.cost is not None:
                self._action_cost(act.cost, zs, (lo, hi), qa)
        return disjuncts

    def _across_levels(self, marks: list[int]) -> None:
        """The rows that tie the levels together (after all of them are built, as they read every
        level's binaries): the runs' total duration, counted and landmark actions, the landmarks'
        orders, the always-constraints and mutexes of each level, the goal and the objective."""
        m = self.model
        if self.compression is not None:
            m.addCons(quicksum(self.dur) <= self.T)
        for a in self._once:
            taken = [qt[a] for qt in self.q if a in qt]
            if len(taken) > 1:  # a single required level fixes it already: no redundant rows for SCIP
                m.addCons(quicksum(taken) == 1)
        self._landmarks(marks)
        if self.first_orders is not None:
            self._first_orders()
        if self.order == "fixed":
            self._fixed_order()
        self._levels_constraints()
        self._goal()
        self._objective()

    def _skeleton_level(self, t: int, acts: list[int]) -> list[int]:
        """The actions the skeleton allows at level t (one, or a group: one of them), where the graph does."""
        allowed, required = self.skeleton[t]
        group = group_of(allowed)
        kept = [a for a in acts if a in group]
        if required and not kept:
            names = " or ".join(self.task.actions[a].name for a in group[:3]) + (" ..." if len(group) > 3 else "")
            self.infeasible_reason = self.infeasible_reason or (
                f"the graph rules out {names} at level {t}, where the sequence takes it")
        return kept

    def _bounded_level(self, t: int, qt: dict) -> bool:
        """Whether every column a hull copy of level t could take has a finite box: the copies live in
        ``w`` times that box, and an unbounded control (no bounds given, none the graph derives) has
        none, so the level keeps its switched rows alone (the hull's rows are cuts: no plan is lost)."""
        for a in qt:
            _, lo, hi = self._z(t, a)
            if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
                return False
        return True

    def _hull_guards(self, t: int, qt: dict, disjuncts: dict, x_next: list, nxt) -> None:
        """The convex hull of a group level's disjunction (exactly one of its actions is taken): valid cuts.

        Big-M switching lets a fractional relaxation take "a tenth of a pick" of every box from
        wherever the robot is, so it never needs to move.  Here every disjunct (an action of the
        group, or an action and one region of its conditioned union: a place onto one segment of
        the letter) gets a copy ``y`` of the columns its constraints read (state entries and the
        action's controls), ``y`` in ``w`` times the graph's box for the disjunct's binary ``w``;
        its constraints hold in perspective form on ``(y, w)`` (``g(y / w) w <= 0``), and each
        column's value is the sum of its users' copies plus a rest in the other disjuncts' share
        of the box.  At an integer point the chosen disjunct's copy is the state itself, so no plan
        is cut off; at a fractional one the robot must stand in the convex hull of the reach discs
        of the boxes (and of the letter at a place), the constraint issue 5's hand-written model
        measured.  Affine effects join the disjuncts (:meth:`_hull_effects`), so the next state is
        the sum of its setters' copies too.  Disjunctive programming (Balas); norms keep their
        big-M form only.
        """
        m = self.model
        users: dict[int, tuple] = {}  # id of a column's SCIP variable -> it, and [(weight, copy, lo, hi)]
        weights = []
        for a, parts in disjuncts.items():
            zs, lo, hi = self._z(t, a)
            for w, constraints in parts:
                weights.append(w)
                d = _Disjunct(t, a, w, zs, lo, hi)  # its copies start afresh: each disjunct has its own
                for gc in constraints:
                    low = gc.lowered
                    form = _form(low)
                    if low.norms or form.concave:
                        continue
                    ys = [self._hull_copy(d, int(k), users) for k in form.cols]
                    lin = quicksum(float(c) * y for c, y in zip(form.n, ys) if c)
                    if low.is_affine:
                        e = form.c * w + lin
                        m.addCons(e == 0 if gc.sense == "==" else e <= 0)
                        continue
                    squares = [mk * w + quicksum(float(c) * y for c, y in zip(row, ys) if abs(c) > 1e-15)
                               for row, mk in zip(form.V, form.m)]
                    if not np.any(form.n):  # a ball: ||m w + V y|| <= sqrt(-c) w, a second-order cone
                        m.addCons(quicksum(e * e for e in squares) <= -form.c * w * w)
                        continue
                    slack = m.addVar(lb=0.0, name=f"hull_s_{t}_{a}")
                    m.addCons(slack == -(form.c * w + lin))
                    m.addCons(quicksum(e * e for e in squares) <= w * slack)
                if self.compression is None:
                    self._hull_effects(d, users, x_next, nxt)
        for var, used in users.values():
            mine = {id(w) for w, *_ in used}
            rest = quicksum(w for w in weights if id(w) not in mine)
            e = var - quicksum(y for _, y, _, _ in used)
            m.addCons(e <= max(hi for *_, hi in used) * rest)
            m.addCons(e >= min(lo for *_, lo, _ in used) * rest)

    def _hull_effects(self, d: _Disjunct, users: dict, x_next: list, nxt) -> None:
        """A disjunct's affine effects in the hull: the next state's copy ``y = c w + sum n_k y_k``.

        Without them only the guards hold on the copies, and the next state follows from the big-M
        effect rows, which at a fractional level leave it anywhere in its box: in Digit, where each
        action walks to its stance, a fractional pick from the table left the robot at the shelf
        (root bound 0.50 of shelf stocking's 5.65; 5.55 with them).  Not in compressed models: there
        the warehouse's bounds did not move (three and four boxes: the same times), and two boxes' optimum
        came out 1.7e-5 below the unit-step model's (a binary at its integrality tolerance lets the
        next state off by that share of its box)."""
        w, lo, hi = d.w, d.lo, d.hi
        for col, eff in self.task.actions[d.a].effects:
            b_lo, b_hi = float(nxt.lower[col]), float(nxt.upper[col])
            if not (eff.is_affine and _is_var(x_next[col]) and np.isfinite(b_lo) and np.isfinite(b_hi)
                    and all(np.isfinite(lo[k]) and np.isfinite(hi[k]) for k in eff.cols)):
                continue
            ys = [self._hull_copy(d, int(k), users) for k in eff.cols]
            y = self.model.addVar(lb=None, ub=None, name=f"hull_n_{d.t}_{col}")
            self.model.addCons(y == float(eff.const) * w + quicksum(float(c) * v for c, v in zip(eff.lin, ys) if c))
            self.model.addCons(y <= b_hi * w)
            self.model.addCons(y >= b_lo * w)
            users.setdefault(id(x_next[col]), (x_next[col], []))[1].append((w, y, b_lo, b_hi))

    def _counted_groups(self, marks: set[int]) -> tuple[set[int], set[int]]:
        """Actions a group skeleton takes exactly once, and actions it never takes, by counting.

        When a group of actions fills c required levels and no other level, and c of its actions
        are landmarks (every plan takes each of them, :mod:`gtpmip.hfg.landmarks`), each landmark takes
        exactly one of those levels and the group's other actions none (the warehouse's n pick
        levels over n boxes: every box is picked once).
        """
        once: set[int] = set()
        never: set[int] = set()
        if self.skeleton is None or not self.hull:
            return once, never
        groups = [tuple(sorted(group_of(g))) for g, _ in self.skeleton]
        for group in set(groups):
            levels = [t for t, g in enumerate(groups) if g == group]
            alone = all(self.skeleton[t][1] for t in levels) and not any(
                set(g) & set(group) for g in groups if g != group)
            hits = marks & set(group)
            if alone and len(hits) == len(levels):
                once |= hits
                never |= set(group) - hits
        return once, never

    def _untouched(self, a: int) -> set[int]:
        """State entries at their initial value when ``a`` is taken (:func:`gtpmip.hfg.landmarks.untouched_before`:
        ``a`` is taken once here, so its first time is its only one)."""
        if a not in self._untouched_of:
            self._untouched_of[a] = untouched_before(self.task, a)
        return self._untouched_of[a]

    def _hull_copy(self, d: _Disjunct, k: int, users: dict):
        """Column k of a disjunct (binary ``w``) of action ``a`` in the hull: ``w`` times a constant, or its copy.

        A new copy is registered in ``users`` (the level's columns and their copies) for the sum rows
        of :meth:`_hull_guards`."""
        zs, lo, hi, w, copies = d.zs, d.lo, d.hi, d.w, d.copies
        if k < self.task.n_state and d.a in self._once and k in self._untouched(d.a):
            return float(self.task.init_state[k]) * w
        if not _is_var(zs[k]):
            return float(zs[k]) * w
        if k not in copies:
            y = self.model.addVar(lb=None, ub=None, name=f"hull_{d.t}_{k}")
            self.model.addCons(y <= float(hi[k]) * w)
            self.model.addCons(y >= float(lo[k]) * w)
            copies[k] = y
            users.setdefault(id(zs[k]), (zs[k], []))[1].append((w, y, float(lo[k]), float(hi[k])))
        return copies[k]

    def _durations(self, t: int, qt: dict) -> None:
        """Run lengths of compressible actions (perspective control box ``k lo <= U <= k hi``), level duration."""
        m, comp = self.model, self.compression
        ks = {}
        if comp is not None:
            for a, qa in qt.items():
                if not comp.compressible[a]:
                    continue
                k = m.addVar(vtype="I", lb=0, ub=self.T, name=f"k_{t}_{a}")
                m.addCons(k >= qa)
                m.addCons(k <= self.T * qa)
                act = self.task.actions[a]
                for v, lo, hi in zip(self.u[t][a], act.control_lower, act.control_upper):
                    m.addCons(v <= float(hi) * k)
                    m.addCons(v >= float(lo) * k)
                ks[a] = k
        self.k.append(ks)
        self.dur.append(quicksum(ks.values()) + quicksum(qa for a, qa in qt.items() if a not in ks))

    def _mean_control_guard(self, gc: GroundConstraint, zs: list, k) -> None:
        """A guard on the controls of a run, applied to the mean ``U / k`` and multiplied by ``k``.

        Affine: ``c k + a.U <= 0``.  Convex quadratic (perspective): ``sum (m k + V U)^2 <= k w`` with
        ``w = -(c k + n.U) >= 0``.  Both hold trivially at ``k = 0, U = 0``, so no switching is needed.
        """
        m, low = self.model, gc.lowered
        if low.is_affine:
            e = low.const * k + quicksum(float(c) * zs[j] for j, c in zip(low.cols, low.lin) if c)
            m.addCons(e == 0 if gc.sense == "==" else e <= 0)
            return
        form = _form(low)
        w = m.addVar(lb=0.0, name="persp")
        m.addCons(w == -(form.c * k + quicksum(float(c) * zs[j] for j, c in zip(form.cols, form.n) if c)))
        squares = [mk * k + quicksum(float(c) * zs[j] for j, c in zip(form.cols, row) if abs(c) > 1e-15)
                   for row, mk in zip(form.V, form.m)]
        m.addCons(quicksum(e * e for e in squares) <= k * w)

    def _run_cost(self, delta: list, t: int):
        """The least stage cost of level t's run: ``c * duration >= Q(delta)`` (a rotated cone)."""
        m = self.model
        rows = self.compression.stage_rows
        terms = [quicksum(float(w) * delta[i] for i, w in enumerate(r) if w and _is_var(delta[i])) for r in rows]
        c = m.addVar(lb=0.0, name=f"stage_{t}")
        d = m.addVar(lb=0.0, ub=self.T, name=f"dur_{t}")
        m.addCons(d == self.dur[t])
        m.addCons(quicksum(e * e for e in terms) <= c * d)
        return c

    def _landmarks(self, marks: list[int]) -> None:
        """Every action landmark (:mod:`gtpmip.hfg.landmarks`) is taken at some step: a valid inequality."""
        for a in marks:
            taken = [qt[a] for qt in self.q if a in qt]
            if taken:
                self.model.addCons(quicksum(taken) >= 1)
            else:
                self.infeasible_reason = self.infeasible_reason or (
                    f"every plan needs {self.task.actions[a].name}, which no step of this horizon can take")

    def _first_orders(self) -> None:
        """Plans first take the landmarks in one of ``first_orders``.

        The orders as a trie: each prefix with siblings has a binary, its children's binaries sum to
        it, and along the edge from a prefix that ends in ``a`` to its child ending in ``b``, a step
        that takes ``b`` needs an earlier one that takes ``a`` where the child's binary is 1.  So
        the first times follow the order of the leaf whose path is taken.  A cutoff model of four
        boxes' plans that handle one box twice took 50 s over every order and 11 s over the 2 left.
        """
        if not self.first_orders:
            self.infeasible_reason = self.infeasible_reason or "every order of the landmarks' first times is too dear"
            return
        self._order_trie((), 1.0, self.first_orders)

    def _order_trie(self, prefix: tuple, on, orders: list[tuple[int, ...]]) -> None:
        if len(prefix) == len(orders[0]):
            return
        nexts = sorted({o[len(prefix)] for o in orders})
        ons = [on] if len(nexts) == 1 else [
            self.model.addVar(vtype="B", name="order_" + "_".join(map(str, prefix + (b,)))) for b in nexts]
        if len(nexts) > 1:
            self.model.addCons(quicksum(ons) == on)
        for b, y in zip(nexts, ons):
            if prefix:
                a = prefix[-1]
                for t, qt in enumerate(self.q):
                    if b in qt:
                        earlier = quicksum(self.q[s][a] for s in range(t) if a in self.q[s])
                        self.model.addCons(qt[b] <= earlier + 1 - y)
            self._order_trie(prefix + (b,), y, [o for o in orders if o[len(prefix)] == b])

    def _fixed_order(self) -> None:
        """Paper mode: goal atoms become true in the order the goal lists them, and then stay true.

        In the warehouse: box i is laid only once boxes 1..i-1 are, and a laid box is never picked
        again, which is the authors' setting (each box fetched once, in order).
        """
        goals = [int(f) for f in self.task.goal_pos if not self.task.init_atoms[f]]
        for t in range(self.L):
            for f in goals:
                now, nxt = self.p[t][f], self.p[t + 1][f]
                if _is_var(now) or _is_var(nxt):
                    self.model.addCons(nxt >= now)
        for t in range(self.L + 1):
            for f, g in zip(goals, goals[1:]):
                before, after = self.p[t][f], self.p[t][g]
                if _is_var(after):
                    self.model.addCons(after <= before)
                elif after == 1.0 and not (before == 1.0 or _is_var(before)):
                    self.infeasible_reason = self.infeasible_reason or f"goal order: {self.task.atoms[g]} before " \
                                                                      f"{self.task.atoms[f]} at level {t}"
                elif after == 1.0 and _is_var(before):
                    self.model.addCons(before >= 1)

    def _levels_constraints(self) -> None:
        task = self.task
        for t in range(self.L + 1):
            lvl = self.graph.level(t)
            box = (lvl.lower.astype(float), lvl.upper.astype(float))
            for union in task.always:
                self._union(union, self.x[t], box, 1.0, f"level {t}")
            # atom mutexes of the graph, as cuts; only pairs with a variable (a skeleton fixes most
            # atoms: at 30 boxes the pairs of constants were a million Python steps per model)
            pt = self.p[t]
            var = np.fromiter((_is_var(v) for v in pt), bool, len(pt))
            pairs = lvl.atom_mutex
            for i, j in pairs[var[pairs[:, 0]] | var[pairs[:, 1]]].tolist():
                self.model.addCons(pt[i] + pt[j] <= 1)
        # idle steps only at the end: safe when an idle step costs nothing (moving it changes nothing);
        # a skeleton's levels are fixed in order (an empty run sits between its actions), no rule needed
        if self._idle_is_free() and self.skeleton is None:
            for t in range(self.L - 1):
                if self.q[t] and self.q[t + 1]:
                    self.model.addCons(quicksum(self.q[t].values()) >= quicksum(self.q[t + 1].values()))
                # two runs of one compressible action in a row merge into one that costs no more
                for a in set(self.k[t]) & set(self.k[t + 1]):
                    self.model.addCons(self.q[t][a] + self.q[t + 1][a] <= 1)

    def _idle_is_free(self) -> bool:
        st = self.task.stage_cost
        if self.objective == "count" or st is None:
            return True
        n = self.task.n_state
        return bool(np.all(st.cols >= n)) and st.const == 0.0 and not np.any(st.lin)

    def _goal(self) -> None:
        task, T = self.task, self.L
        lvl = self.graph.level(T)
        box = (lvl.lower.astype(float), lvl.upper.astype(float))
        for ids, want, fmt in ((task.goal_pos, 1.0, "goal atom {}"), (task.goal_neg, 0.0, "goal (not {})")):
            for f in ids:
                v = self.p[T][f]
                if _is_var(v):
                    self.model.addCons(v == want)
                elif v != want:
                    self.infeasible_reason = self.infeasible_reason or (
                        fmt.format(task.atoms[f]) + f" cannot hold at level {T}")
        for c in task.goal_constraints:
            self._add(c, self.x[T], "goal")
        for union in task.final:
            self._union(union, self.x[T], box, 1.0, "final state")
        for cols, d in task.separations:
            for i in range(len(cols)):
                for j in range(i + 1, len(cols)):
                    self._separate(cols[i], cols[j], d)

    def _separate(self, ci: np.ndarray, cj: np.ndarray, d: float) -> None:
        """``|x_i[k] - x_j[k]| >= d`` for some dimension k: one binary per side and dimension."""
        picks, sides = [], []
        xT = self.x[self.L]
        for a, b in zip(ci, cj):
            for sign in (1.0, -1.0):
                if not (_is_var(xT[a]) or _is_var(xT[b])):
                    # apart within the validator's tolerance: a solver's plan (a greedy stage's) leaves
                    # two boxes d - 1e-7 apart, which a tighter test called too close
                    if sign * (xT[a] - xT[b]) >= d - 1e-6 * max(1.0, d):
                        return  # fixed values already apart
                    continue
                pick = self.model.addVar(vtype="B", name="sep")
                self.model.addConsIndicator(sign * (xT[b] - xT[a]) + d <= 0, pick)
                picks.append(pick)
                sides.append((pick, lambda z, a=a, b=b, sign=sign: bool(sign * (z[b] - z[a]) + d <= 1e-6)))
        if not picks:
            names = self.task.state_names
            self.infeasible_reason = self.infeasible_reason or (
                f"{names[ci[0]]} and {names[cj[0]]} are fixed closer than the separation {d:g}")
            self.permanent = True
            return
        self.model.addCons(quicksum(picks) >= 1)
        self._choices.append((1.0, xT, sides))

    def _action_cost(self, cost: Lowered, zs, box, qa) -> None:
        lo, hi = _form(cost).range(*box)
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise EncodingError("an action cost is unbounded on the graph's bounds")
        c = self.model.addVar(lb=min(lo, 0.0), name="cost")
        expr = self._affine(cost, zs) if cost.is_affine else self._convex(cost, zs)
        self.model.addCons(c >= expr - (hi - min(lo, 0.0)) * (1 - qa))
        self.model.addCons(c >= min(lo, 0.0) * qa)
        self._costs.append(c)

    def _objective(self) -> None:
        task, m = self.task, self.model
        count = quicksum(self.dur)
        if self.objective == "count":
            m.setObjective(count, "minimize")
            return
        terms = list(self._costs)
        if task.count_actions:
            terms.append(count)
        st = task.stage_cost
        if st is not None:
            n = task.n_state
            for t in range(self.L):
                zs = list(self.x[t]) + [0.0 if self.x[t + 1][i] is self.x[t][i] else self.x[t + 1][i] - self.x[t][i]
                                        for i in range(n)]
                fixed = self._constant_value(st, zs)
                if fixed is not None:
                    terms.append(fixed)
                elif st.is_affine:
                    terms.append(self._affine(st, zs))
                elif self.compression is not None:
                    terms.append(self._run_cost(zs[n:], t))
                else:
                    e = m.addVar(lb=None, name=f"stage_{t}")
                    m.addCons(self._convex(st, zs) <= e)
                    terms.append(e)
        m.setObjective(quicksum(terms), "minimize")

    # ------------------------------------------------------------------ reading back
    def size(self) -> ModelSize:
        m = self.model
        return ModelSize(m.getNBinVars(), m.getNVars() - m.getNBinVars() - m.getNIntVars(), m.getNConss())

    def read_runs(self, sol=None, up: float | None = None) -> Start:
        """States per level (L+1, n) and the levels' actions ``(level, action, controls, unit steps)``;
        ``up``: run lengths rounded up, less that tolerance (lengths made continuous, :mod:`gtpmip.solve.policy.rounding`)."""
        m = self.model
        val = (lambda v: m.getSolVal(sol, v)) if sol is not None else m.getVal
        whole = round if up is None else (lambda v: math.ceil(v - up))
        states = np.array([[val(v) if _is_var(v) else float(v) for v in xt] for xt in self.x])
        runs = []
        for t, qt in enumerate(self.q):
            for a, qa in qt.items():
                if val(qa) > 0.5:
                    k = int(whole(val(self.k[t][a]))) if a in self.k[t] else 1
                    runs.append(RunStep(t, a, np.array([val(v) for v in self.u[t][a]]), k))
        return Start(states, runs)

    def read(self, sol=None) -> tuple[np.ndarray, list[tuple[int, int, np.ndarray]]]:
        """Unit-step states (T'+1, n) and real steps (t, action, controls): runs expanded into equal steps."""
        states, runs = self.read_runs(sol)
        if self.compression is None:
            return states, [(t, a, u) for t, a, u, _ in runs]
        return expand(self.task, states[0], runs)

    def _assignment(self, states: np.ndarray, runs: list[tuple[int, int, np.ndarray, int]]):
        """(variable, value, discrete) for a known solution of this model's shape (level states, runs)."""
        taken = {(t, a): (u, k) for t, a, u, k in runs}
        for t, qt in enumerate(self.q):
            for a, qa in qt.items():
                yield qa, 1.0 if (t, a) in taken else 0.0, True
                u, k = taken.get((t, a), (None, 0))
                if a in self.k[t]:
                    yield self.k[t][a], float(k), True
                if u is not None:
                    for v, val in zip(self.u[t][a], u):
                        yield v, float(val), False
        for t, xt in enumerate(self.x):
            row = states[min(t, len(states) - 1)]  # a start with fewer levels idles at its end
            for i, v in enumerate(xt):
                if _is_var(v):
                    yield v, float(row[i]), False
        atoms = self.task.init_atoms.copy()
        by_level = {t: a for t, a, _, _ in runs}
        for t, pt in enumerate(self.p):
            for f, v in enumerate(pt):
                if _is_var(v):
                    yield v, 1.0 if atoms[f] else 0.0, True
            if t in by_level:
                act = self.task.actions[by_level[t]]
                atoms[act.delete] = False
                atoms[act.add] = True

    def set_start(self, states: np.ndarray, runs: list[tuple[int, int, np.ndarray, int]]) -> bool:
        """Give SCIP a known solution of this model's shape (level states, runs) as a partial MIP start."""
        m = self.model
        sol = m.createPartialSol()
        for v, val, _ in self._assignment(states, runs):
            m.setSolVal(sol, v, val)
        return bool(m.addSol(sol))

    def fix_discrete(self, states: np.ndarray, runs: list[tuple[int, int, np.ndarray, int]],
                     lengths: bool = True) -> None:
        """Fix every action, run-length and atom variable to a known solution (for completing it);
        ``lengths`` False leaves the run lengths free (for re-timing it, :func:`gtpmip.solve.policy.rounding.retimed`)."""
        free = set() if lengths else {id(k) for ks in self.k for k in ks.values()}
        for v, val, discrete in self._assignment(states, runs):
            if discrete and id(v) not in free:
                self.model.fixVar(v, val)

    def relax_lengths(self) -> None:
        """Make the run lengths continuous: with every binary fixed, what is left is convex."""
        for ks in self.k:
            for k in ks.values():
                self.model.chgVarType(k, "CONTINUOUS")

    def run_lengths(self) -> dict[tuple[int, int], float]:
        """The solved model's run lengths as they are (continuous once relaxed), by (level, action) of each run taken."""
        m = self.model
        return {(t, a): m.getVal(k) for t, ks in enumerate(self.k) for a, k in ks.items() if m.getVal(self.q[t][a]) > 0.5}

    def fix_choices(self, states: np.ndarray, runs: list[tuple[int, int, np.ndarray, int]]) -> None:
        """Fix every disjunction (which region a placement uses, which side separates two objects) to
        the one a known solution meets: a restriction around it (used to re-optimise a start's own
        sequence, :func:`gtpmip.solve.policy.free_order.sequence_optimised`), never a relaxation."""
        known = {id(v): val for v, val, _ in self._assignment(states, runs)}

        def value(z) -> float:
            return known.get(id(z), np.nan) if _is_var(z) else float(z)

        for on, zs, options in self._choices:
            if value(on) < 0.5:
                for pick, _ in options:
                    self.model.fixVar(pick, 0.0)
                continue
            z = np.array([value(v) for v in zs])
            held = [holds(z) for _, holds in options]
            if True not in held:
                continue  # not decided by the known values: left free
            chosen = held.index(True)
            for i, (pick, _) in enumerate(options):
                self.model.fixVar(pick, 1.0 if i == chosen else 0.0)

    def fix_outside(self, states: np.ndarray, runs: list[tuple[int, int, np.ndarray, int]], window: range,
                    free: set[int]) -> None:
        """Fix every level outside ``window`` (its action, run length and controls) and the states before
        and after them to a known solution, but the state columns ``free`` past the window: only that
        stretch of the plan is solved again, its disjunctions free (a move of :mod:`gtpmip.solve.policy.order_search`
        on a large plan, where the whole sequence's model takes seconds a move).  A restriction,
        never a relaxation."""
        outside = {id(v) for t in range(len(self.q)) if t not in window
                   for v in [*self.q[t].values(), *self.k[t].values(), *itertools.chain(*self.u[t].values())]}
        outside |= {id(v) for t, xt in enumerate(self.x) if not window.start < t < window.stop
                    for i, v in enumerate(xt) if _is_var(v) and not (t >= window.stop and i in free)}
        for v, val, _ in self._assignment(states, runs):
            if id(v) in outside:
                self.model.fixVar(v, val)

    def set_complete_start(self, values: list[float]) -> bool:
        """A complete solution, given as the values of a twin encoding's variables in creation order;
        False, and not given, where it misses this model's own tolerances (SCIP would drop it)."""
        m = self.model
        sol = m.createSol()
        for v, val in zip(m.getVars(), values):
            m.setSolVal(sol, v, val)
        if not m.checkSol(sol, printreason=False, original=True):
            m.freeSol(sol)
            return False
        return bool(m.addSol(sol))


def _region_holds(region: list[GroundConstraint], z: np.ndarray) -> bool:
    """Every constraint of a region holds on known values ``z`` (NaN where unknown: it does not)."""
    return all(not np.isnan(z[c.lowered.cols]).any() and not _violated(c.sense, c.lowered.value(z)) for c in region)


def _violated(sense: str, v: float) -> bool:
    """A constraint ``v <= 0`` or ``v == 0`` on constants fails (beyond the validator's 1e-6)."""
    return v > 1e-6 if sense == "<=" else abs(v) > 1e-6


def _fin(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None

