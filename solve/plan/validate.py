"""The independent plan validator: re-execute a plan's JSON against the problem alone.

Why a separate re-execution rather than trusting the solver: the MICP works
on a graph's pruned levels, big-M constants and solver tolerances, any of
which can be wrong.  The validator grounds the problem itself
(:func:`gtpmip.hfg.ground.ground`), never looks at a model or graph, and checks the
semantics of DESIGN.md step by step from the plan's actions and parameters:
the next state is *computed* from the effects (the plan's ``before`` /
``after`` only have to agree with it), so a plan cannot pass by quoting a
state it never reaches.

Every error is one line ``<where>: <kind> <what and by how much>`` with
``<where>`` ``step 3 pick(b1)``, ``level 4``, ``final state``,
``initial state`` or ``plan``, and ``<kind>`` one of :data:`KINDS`.

The helpers :func:`read_steps`, :func:`simulate` and :func:`objective_value`
are shared with :mod:`gtpmip.solve.plan.polish`, so both read plans and price
trajectories the same way.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gtpmip.dsl.errors import DslError
from gtpmip.dsl.expr import Lowered
from gtpmip.dsl.ir import ProblemIR
from gtpmip.hfg.ground import GroundAction, GroundConstraint, GroundTask, UnionOfRegions, ground
from gtpmip.logs import logger
from gtpmip.solve.status import Status

from .plan import Plan, PlanFormatError, find_action, params_vector, state_vector

log = logger(__name__)

KINDS = ("format", "initial", "precondition", "bounds", "guard", "conditioned", "dynamics", "frame",
         "always", "final", "goal", "separation", "objective")
STATUSES = tuple(Status)
PRICED = ("optimal", "feasible", "time_limit")  # statuses whose objective is checked
OBJECTIVE_RTOL = 1e-6


@dataclass
class Validation:
    """The verdict on a plan: ``errors`` (one line each) with their ``kinds`` in the same order,
    the ``objective`` recomputed from the re-executed trajectory, and that trajectory ``states``
    ((T+1, n); None when the plan could not be read)."""

    valid: bool
    errors: list[str] = field(default_factory=list)
    objective: float | None = None
    kinds: list[str] = field(default_factory=list)
    states: np.ndarray | None = field(default=None, repr=False)


@dataclass
class ReadStep:
    """One step of a plan as read from its JSON, with the plan's claimed states as vectors."""

    t: int
    action: GroundAction
    u: np.ndarray
    before: np.ndarray
    after: np.ndarray

    @property
    def where(self) -> str:
        return f"step {self.t} {self.action.name}"


@dataclass
class ReadPlan:
    horizon: int
    status: str
    objective: float | None
    initial: np.ndarray
    steps: list[ReadStep]
    final: np.ndarray | None


# --------------------------------------------------------------------------- reading


def read_steps(task: GroundTask, plan: Plan | dict) -> tuple[ReadPlan | None, list[str]]:
    """Parse a plan against a grounded task: (the reading, format errors); the reading is None on errors."""
    d = plan.to_dict() if isinstance(plan, Plan) else plan
    errors: list[str] = []
    if not isinstance(d, dict):
        return None, [f"plan: format the plan is a {type(d).__name__}, not a JSON object"]
    for key in ("status", "horizon", "initial_state", "steps"):
        if key not in d:
            errors.append(f"plan: format the field '{key}' is missing")
    if errors:
        return None, errors
    status, horizon, objective = d["status"], d["horizon"], d.get("objective")
    if status not in STATUSES:
        errors.append(f"plan: format status '{status}' is not one of {', '.join(STATUSES)}")
    if not _is_int(horizon) or horizon < 0:
        errors.append(f"plan: format horizon {horizon!r} is not a non-negative integer")
    if objective is not None and not _is_number(objective):
        errors.append(f"plan: format objective {objective!r} is not a number")
    initial = _state(task, d["initial_state"], "initial_state", errors)
    final = _state(task, d["final_state"], "final_state", errors) if d.get("final_state") is not None else None
    steps: list[ReadStep] = []
    if not isinstance(d["steps"], list):
        errors.append("plan: format 'steps' is not a list")
        return None, errors
    last_t = -1
    for k, s in enumerate(d["steps"]):
        step = _read_step(task, k, s, errors)
        if step is None:
            continue
        if step.t <= last_t:
            errors.append(f"{step.where}: format steps are not in strictly increasing t "
                          f"(t {step.t} after t {last_t})")
        if _is_int(horizon) and not 0 <= step.t < horizon:
            errors.append(f"{step.where}: format t {step.t} is outside [0, horizon {horizon})")
        last_t = max(last_t, step.t)
        steps.append(step)
    if errors:
        return None, errors
    return ReadPlan(int(horizon), status, None if objective is None else float(objective), initial, steps,
                    final), []


def _read_step(task: GroundTask, k: int, s: Any, errors: list[str]) -> ReadStep | None:
    where = f"step #{k}"
    if not isinstance(s, dict):
        errors.append(f"{where}: format a step must be a JSON object, not {type(s).__name__}")
        return None
    missing = [f for f in ("t", "action", "args", "params", "before", "after") if f not in s]
    if missing:
        errors.append(f"{where}: format the field(s) {', '.join(missing)} are missing")
        return None
    if not _is_int(s["t"]):
        errors.append(f"{where}: format t {s['t']!r} is not an integer")
        return None
    args = s["args"]
    if not isinstance(args, list) or not all(isinstance(a, str) for a in args) or not isinstance(s["action"], str):
        errors.append(f"step {s['t']}: format action {s['action']!r} with args {args!r} is not a name "
                      f"and a list of object names")
        return None
    try:
        action = find_action(task, s["action"], args)
    except DslError:
        errors.append(f"step {s['t']} {s['action']}({', '.join(args)}): format the problem has no such action")
        return None
    where = f"step {s['t']} {action.name}"
    try:
        if not isinstance(s["params"], dict):
            raise PlanFormatError("params is not a JSON object")
        u = _finite(params_vector(action, s["params"], "params"), "params")
    except (DslError, TypeError, ValueError) as err:
        errors.append(f"{where}: format {err}")
        return None
    before = _state(task, s["before"], "before", errors, where)
    after = _state(task, s["after"], "after", errors, where)
    if before is None or after is None:
        return None
    return ReadStep(int(s["t"]), action, u, before, after)


def _state(task: GroundTask, d: Any, what: str, errors: list[str], where: str = "plan") -> np.ndarray | None:
    try:
        if not isinstance(d, dict):
            raise PlanFormatError(f"{what} is not a JSON object")
        return _finite(state_vector(task, d, what), what)
    except (DslError, TypeError, ValueError) as err:
        errors.append(f"{where}: format {err}")
        return None


def _finite(v: np.ndarray, what: str) -> np.ndarray:
    """Refuse NaN and infinities: every comparison with NaN is false, so it would pass every check."""
    if not np.all(np.isfinite(v)):
        raise PlanFormatError(f"{what}: a value is not a finite number")
    return v


def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.number)) and not isinstance(v, bool) and np.isfinite(v)


# --------------------------------------------------------------------------- execution


def next_state(action: GroundAction, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``x_{t+1}``: the action's effects evaluated on ``[x, u]``; entries not set keep their value."""
    z = np.concatenate([x, u])
    out = x.copy()
    for col, eff in action.effects:
        out[col] = eff.value(z)
    return out


def simulate(x0: np.ndarray, horizon: int, steps: list[tuple[int, GroundAction, np.ndarray]]) -> np.ndarray:
    """The (T+1, n) trajectory of ``steps`` (t, action, controls) from ``x0``; other steps are idle."""
    states = np.empty((horizon + 1, len(x0)))
    states[0] = x0
    by_t = {t: (a, u) for t, a, u in steps}
    for t in range(horizon):
        a_u = by_t.get(t)
        states[t + 1] = next_state(a_u[0], states[t], a_u[1]) if a_u else states[t]
    return states


def objective_value(task: GroundTask, states: np.ndarray,
                    steps: list[tuple[int, GroundAction, np.ndarray]]) -> float:
    """The plan objective of DESIGN.md: stage cost over every step (idle ones too), action costs, action count."""
    total = 0.0
    if task.stage_cost is not None:
        for t in range(len(states) - 1):
            total += task.stage_cost.value(np.concatenate([states[t], states[t + 1] - states[t]]))
    for t, a, u in steps:
        if a.cost is not None:
            total += a.cost.value(np.concatenate([states[t], u]))
        if task.count_actions:
            total += 1.0
    return total


def violation(c: GroundConstraint, z: np.ndarray) -> float:
    """How far ``z`` is from satisfying ``c`` (0 when it holds exactly)."""
    v = c.lowered.value(z)
    return max(v, 0.0) if c.sense == "<=" else abs(v)


def union_violation(union: UnionOfRegions, z: np.ndarray) -> tuple[float, int]:
    """(the least violation of any region, that region): a union holds when some region holds."""
    amounts = [max((violation(c, z) for c in region), default=0.0) for region in union]
    best = int(np.argmin(amounts))
    return amounts[best], best


def _scale(low: Lowered, z: np.ndarray) -> float:
    """The size of an expression's terms at ``z``: tolerances are relative to it, as a solver's are."""
    x = np.asarray(z, dtype=float)[low.cols]
    s = abs(low.const) + float(np.abs(low.lin * x).sum()) + float(np.abs(x) @ np.abs(low.quad) @ np.abs(x))
    s += sum(abs(w) * float(np.linalg.norm(A @ x + c)) for w, A, c in low.norms)
    return max(1.0, s)


# --------------------------------------------------------------------------- checking


def validate(problem: ProblemIR, plan: Plan | dict, tol: float = 1e-6) -> Validation:
    """Re-execute ``plan`` (a :class:`Plan` or its JSON dict) against ``problem`` and list every violation."""
    return validate_task(ground(problem), plan, tol)


def validate_task(task: GroundTask, plan: Plan | dict, tol: float = 1e-6) -> Validation:
    """:func:`validate` on an already grounded problem (grounding is deterministic, so the same result)."""
    read, errors = read_steps(task, plan)
    if read is None:
        return Validation(False, errors, None, ["format"] * len(errors))
    return validate_read(task, read, tol)


def validate_read(task: GroundTask, read: ReadPlan, tol: float = 1e-6) -> Validation:
    """:func:`validate_task` on a plan already read (:func:`read_steps`), for a caller that uses the reading too."""
    check = _Checker(task, tol)
    states, objective = check.run(read)
    log.debug("validated %s: %d error(s)", task.problem.name, len(check.errors))
    return Validation(not check.errors, check.errors, objective, check.kinds, states)


class _Checker:
    def __init__(self, task: GroundTask, tol: float):
        self.task, self.tol = task, tol
        self.errors: list[str] = []
        self.kinds: list[str] = []
        self.drifted = False

    def error(self, where: str, kind: str, what: str) -> None:
        assert kind in KINDS, kind
        self.errors.append(f"{where}: {kind} {what}")
        self.kinds.append(kind)

    def close(self, a: float, b: float) -> bool:
        return abs(a - b) <= self.tol * max(1.0, abs(b))

    def run(self, read: ReadPlan) -> tuple[np.ndarray, float]:
        task = self.task
        known = ~np.isnan(task.init_state)
        for i in np.flatnonzero(known & ~np.isclose(read.initial, task.init_state, rtol=self.tol, atol=self.tol)):
            self.error("initial state", "initial", f"'{task.state_names[i]}' is {read.initial[i] + 0.0:.6g}, "
                       f"the problem gives {task.init_state[i] + 0.0:.6g}")  # + 0.0: -0 reads as 0
        x0 = np.where(known, task.init_state, read.initial)
        steps = [(s.t, s.action, s.u) for s in read.steps]
        states = simulate(x0, read.horizon, steps)
        atoms = task.init_atoms.copy()
        claimed = read.initial  # the plan's own idea of the current state
        for s in read.steps:
            self.step(s, states[s.t], atoms, claimed)
            self.drift(s.where, s.after, states[s.t + 1])
            atoms[s.action.delete] = False
            atoms[s.action.add] = True
            claimed = s.after
        for t in range(read.horizon + 1):
            self.level(t, states[t])
        self.final(states[-1], atoms)
        if read.final is not None:
            for i in np.flatnonzero([not self.close(a, b) for a, b in zip(read.final, claimed)]):
                self.error("final state", "frame", f"final_state: '{task.state_names[i]}' is "
                           f"{read.final[i]:.6g} but the last step left it at {claimed[i]:.6g}")
        objective = objective_value(task, states, steps)
        if read.status in PRICED and read.objective is not None and \
                abs(read.objective - objective) > OBJECTIVE_RTOL * max(1.0, abs(objective)):
            self.error("plan", "objective", f"the plan reports {read.objective:.9g}, re-execution gives "
                       f"{objective:.9g} (off by {abs(read.objective - objective):.3g})")
        return states, objective

    def step(self, s: ReadStep, x: np.ndarray, atoms: np.ndarray, claimed: np.ndarray) -> None:
        """Symbolic and continuous conditions on the re-executed state ``x``, and the plan's own
        states: ``before`` against the state the plan left (``claimed``), ``after`` against the
        action's effects applied to that state.  Each broken equation is so reported once, where
        it breaks, not at every later step it shifts."""
        task, a, where = self.task, s.action, s.where
        for i in a.pre_pos[~atoms[a.pre_pos]]:
            self.error(where, "precondition", f"{task.atom_name(i)} does not hold")
        for i in a.pre_neg[atoms[a.pre_neg]]:
            self.error(where, "precondition", f"(not {task.atom_name(i)}) does not hold: the atom is true")
        for k, name in enumerate(a.control_names):
            over = max(a.control_lower[k] - s.u[k], s.u[k] - a.control_upper[k])
            if over > self.tol * max(1.0, abs(s.u[k])):
                self.error(where, "bounds", f"{name} = {s.u[k]:.6g} is outside [{a.control_lower[k]:g}, "
                           f"{a.control_upper[k]:g}] by {over:.3g}")
        z = np.concatenate([x, s.u])
        for g in a.guards:
            self.constraint(where, "guard", g, z)
        for union in a.conditioned:
            self.union(where, "conditioned", union, z)
        set_cols = {col for col, _ in a.effects}
        expected = next_state(a, claimed, s.u)  # ``before`` only repeats the previous state: checked, not used
        for i in range(task.n_state):
            name = task.state_names[i]
            if not self.close(s.before[i], claimed[i]):
                self.error(where, "frame", f"before: '{name}' is {s.before[i]:.6g} but the previous step "
                           f"left it at {claimed[i]:.6g} (idle steps keep the state)")
            if not self.close(s.after[i], expected[i]):
                if i in set_cols:
                    self.error(where, "dynamics", f"after: '{name}' is {s.after[i]:.6g}, the effect gives "
                               f"{expected[i]:.6g} (off by {abs(s.after[i] - expected[i]):.3g})")
                else:
                    self.error(where, "frame", f"after: '{name}' is {s.after[i]:.6g} but {a.name} does not "
                               f"set it (it stays {expected[i]:.6g})")

    def drift(self, where: str, claimed: np.ndarray, x: np.ndarray) -> None:
        """Report once where the plan's states leave the re-executed ones, unless an error above explains it
        (small deviations within tolerance at each step can still add up)."""
        if self.drifted or any(k in ("initial", "dynamics", "frame") for k in self.kinds):
            return
        bad = [i for i in range(len(x)) if not self.close(claimed[i], x[i])]
        if bad:
            self.drifted = True
            i = bad[0]
            self.error(where, "dynamics", f"after: '{self.task.state_names[i]}' is {claimed[i]:.6g}, "
                       f"re-execution from the initial state gives {x[i]:.6g}")

    def level(self, t: int, x: np.ndarray) -> None:
        task = self.task
        over = np.maximum(task.state_lower - x, x - task.state_upper)
        for i in np.flatnonzero(over > self.tol * np.maximum(1.0, np.abs(x))):
            self.error(f"level {t}", "bounds", f"'{task.state_names[i]}' = {x[i]:.6g} is outside "
                       f"[{task.state_lower[i]:g}, {task.state_upper[i]:g}] by {over[i]:.3g}")
        for union in task.always:
            self.union(f"level {t}", "always", union, x)

    def final(self, x: np.ndarray, atoms: np.ndarray) -> None:
        task, where = self.task, "final state"
        for union in task.final:
            self.union(where, "final", union, x)
        for i in task.goal_pos[~atoms[task.goal_pos]]:
            self.error(where, "goal", f"{task.atom_name(i)} does not hold")
        for i in task.goal_neg[atoms[task.goal_neg]]:
            self.error(where, "goal", f"(not {task.atom_name(i)}) does not hold: the atom is true")
        for g in task.goal_constraints:
            self.constraint(where, "goal", g, x)
        for (cols, dist), sep in zip(task.separations, task.problem.separations):
            objs = sep.objects
            for i in range(len(cols)):
                for j in range(i + 1, len(cols)):
                    gap = float(np.max(np.abs(x[cols[i]] - x[cols[j]])))
                    if gap < dist - self.tol * max(1.0, dist):
                        self.error(where, "separation", f"'{objs[i]}' and '{objs[j]}' are {gap:.6g} apart "
                                   f"(infinity norm), less than {dist:g} by {dist - gap:.3g}")

    def constraint(self, where: str, kind: str, c: GroundConstraint, z: np.ndarray) -> None:
        v = violation(c, z)
        if v > self.tol * _scale(c.lowered, z):
            self.error(where, kind, f"'{c.text}' violated by {v:.3g}")

    def union(self, where: str, kind: str, union: UnionOfRegions, z: np.ndarray) -> None:
        amount, best = union_violation(union, z)
        region = union[best]
        worst = max(region, key=lambda c: violation(c, z))
        if amount > self.tol * _scale(worst.lowered, z):
            what = "" if len(union) == 1 else f"none of {len(union)} regions holds; the nearest (#{best + 1}) has "
            self.error(where, kind, f"{what}'{worst.text}' violated by {amount:.3g}")
