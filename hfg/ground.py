"""Grounding: objects substituted into action schemas, giving arrays over atom ids and state entries.

Only type-correct groundings are made, and a grounding whose *static*
preconditions (atoms of predicates no action changes, and PDDL's ``=``) are
false in the initial state is pruned while its parameters are being bound, so
a four-parameter schema never enumerates the full cross product.

Each ground action's guards, continuous effects, cost and action-conditioned
task constraints are lowered (:class:`~gtpmip.dsl.expr.Lowered`) over the vector
``z = [x, u]``: the whole state ``x`` (``n`` entries) followed by that
action's own control components ``u``.  Goal and ``always``/``final`` task
constraints are lowered over ``x``; the objective's stage cost over
``[x, delta]`` (``delta = x_{t+1} - x_t``).
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from gtpmip.dsl.errors import DslError, UnknownNameError
from gtpmip.dsl.expr import Constraint, Lowered, Param, Sym
from gtpmip.dsl.ir import EQUALITY, ActionSchema, Atom, ProblemIR


@dataclass
class GroundConstraint:
    """A lowered constraint ``value <= 0`` or ``value == 0`` with its source text for messages."""

    lowered: Lowered
    sense: str
    text: str

    def holds(self, z: np.ndarray, tol: float = 1e-6) -> bool:
        v = self.lowered.value(z)
        return v <= tol if self.sense == "<=" else abs(v) <= tol


Region = list[GroundConstraint]  # a conjunction
UnionOfRegions = list[Region]  # a disjunction of conjunctions


@dataclass
class GroundAction:
    index: int
    schema: ActionSchema
    args: tuple[str, ...]
    pre_pos: np.ndarray
    pre_neg: np.ndarray
    add: np.ndarray
    delete: np.ndarray
    control_names: list[str]
    control_lower: np.ndarray
    control_upper: np.ndarray
    guards: list[GroundConstraint]
    effects: list[tuple[int, Lowered]]
    cost: Lowered | None
    conditioned: list[UnionOfRegions]

    @property
    def name(self) -> str:
        return f"{self.schema.name}({', '.join(self.args)})" if self.args else self.schema.name

    @property
    def n_controls(self) -> int:
        return len(self.control_names)


@dataclass
class GroundTask:
    problem: ProblemIR
    atoms: list[Atom]
    atom_id: dict[Atom, int]
    static_facts: set[Atom]
    state_syms: list[Sym]
    state_names: list[str]
    state_index: dict[Sym, int]
    state_lower: np.ndarray
    state_upper: np.ndarray
    init_state: np.ndarray  # NaN where the problem gives no value
    init_atoms: np.ndarray  # bool over atoms
    goal_pos: np.ndarray
    goal_neg: np.ndarray
    goal_constraints: list[GroundConstraint]
    always: list[UnionOfRegions]
    final: list[UnionOfRegions]
    separations: list[tuple[np.ndarray, float]]  # (objects x dims) state columns, min distance
    stage_cost: Lowered | None
    count_actions: bool
    actions: list[GroundAction]
    pre_pos_mask: np.ndarray = field(repr=False)
    pre_neg_mask: np.ndarray = field(repr=False)
    add_mask: np.ndarray = field(repr=False)
    del_mask: np.ndarray = field(repr=False)
    seconds: float = 0.0

    @property
    def n_state(self) -> int:
        return len(self.state_syms)

    def atom_name(self, i: int) -> str:
        return str(self.atoms[i])

    def missing_initial_values(self) -> list[str]:
        """The state entries the problem gives no initial value (NaN in ``init_state``), by name."""
        return [self.state_names[i] for i in np.flatnonzero(np.isnan(self.init_state))]

    def summary(self) -> dict:
        """Counts that ``gtpmip check`` prints."""
        acts = self.actions
        n_guard = sum(len(a.guards) for a in acts)
        n_eff = sum(len(a.effects) for a in acts)
        n_cond = sum(len(r) for a in acts for u in a.conditioned for r in u)
        n_task = sum(len(r) for u in self.always + self.final for r in u)
        n_sep = sum(len(c) * (len(c) - 1) // 2 for c, _ in self.separations)
        per_schema: dict[str, int] = {}
        for a in acts:
            per_schema[a.schema.name] = per_schema.get(a.schema.name, 0) + 1
        return {
            "objects": len(self.problem.all_objects()),
            "atoms": len(self.atoms),
            "static_facts": len(self.static_facts),
            "actions": len(acts),
            "actions_per_schema": per_schema,
            "state_entries": self.n_state,
            "controls": sum(a.n_controls for a in acts),
            "constraints": n_guard + n_eff + n_cond + len(self.goal_constraints) + n_task + n_sep,
            "guards": n_guard,
            "effects": n_eff,
            "conditioned": n_cond,
            "goal_constraints": len(self.goal_constraints),
            "task_constraints": n_task,
            "separation_pairs": n_sep,
        }


    def describe(self) -> str:
        """The summary as text, as ``gtpmip check`` prints it."""
        s, p = self.summary(), self.problem
        per = ", ".join(f"{k} {v}" for k, v in s["actions_per_schema"].items())
        return "\n".join([
            f"domain '{p.domain.name}', problem '{p.name}' ({p.source.upper()})",
            f"  objects              {s['objects']}",
            f"  atoms                {s['atoms']} fluent ({s['static_facts']} static facts)",
            f"  grounded actions     {s['actions']}" + (f" ({per})" if per else ""),
            f"  continuous variables {s['state_entries']} state entries, {s['controls']} control components",
            f"  constraints          {s['constraints']} ({s['guards']} guards, {s['effects']} continuous "
            f"effects, {s['conditioned']} action-conditioned, {s['goal_constraints']} goal, "
            f"{s['task_constraints']} task, {s['separation_pairs']} separation pairs)",
            f"  goal                 {len(self.goal_pos)} atoms, {len(self.goal_neg)} negated atoms",
        ])


def _lower(c: Constraint, col_of) -> GroundConstraint:
    return GroundConstraint(c.expr.lower(col_of), c.sense, c.text)


def ground(problem: ProblemIR) -> GroundTask:
    """Ground a problem (see the module docstring)."""
    t0 = time.perf_counter()
    dom = problem.domain
    objects = problem.all_objects()
    state_syms, state_names, lower, upper = _state_vector(dom, objects)
    state_index = {s: i for i, s in enumerate(state_syms)}
    n = len(state_syms)
    state_col = _state_columns(problem, state_index, n)
    init_state = np.full(n, np.nan)
    for s, v in problem.init_values.items():
        init_state[state_col(s)] = v

    # an atom is fluent when some action adds or deletes its predicate; the others are static facts
    fluent_preds = {a.predicate for sch in dom.actions for a in sch.add + sch.delete}
    static_facts = {a for a in problem.init_atoms if a.predicate not in fluent_preds}
    atoms, atom_id, intern = _atom_table(problem, fluent_preds)
    goal_pos, goal_neg = _goal_atoms(problem, fluent_preds, static_facts, intern)
    actions = _ground_actions(problem, objects, fluent_preds, _static_test(static_facts), intern, state_col, n)

    goal_cons, always, final = _task_constraints(problem, state_col)
    separations = _separations(problem, state_col)
    stage = problem.objective.stage.lower(state_col) if problem.objective.stage is not None else None
    masks, init_atoms = _atom_masks(problem, actions, atom_id)
    return GroundTask(
        problem, atoms, atom_id, static_facts, state_syms, state_names, state_index,
        np.asarray(lower, dtype=float), np.asarray(upper, dtype=float), init_state, init_atoms,
        np.asarray(goal_pos, dtype=np.int64), np.asarray(goal_neg, dtype=np.int64), goal_cons, always, final,
        separations, stage, problem.objective.count_actions, actions, *masks,
        seconds=time.perf_counter() - t0)


def _state_vector(dom, objects: dict[str, str]) -> tuple[list[Sym], list[str], list[float], list[float]]:
    """The state vector ``x``: ``(syms, names, lower, upper)``, one entry per variable, object tuple and component.

    Ordered by variable, then object tuple, then component: the columns of
    every lowered expression follow this order.
    """
    state_syms: list[Sym] = []
    state_names: list[str] = []
    lower, upper = [], []
    for vdef in dom.variables.values():
        for args in _tuples(vdef.param_types, objects, dom):
            for i in range(vdef.shape):
                state_syms.append(vdef.sym(args, i))
                state_names.append(vdef.entry_name(args, i))
                lower.append(vdef.lower)
                upper.append(vdef.upper)
    return state_syms, state_names, lower, upper


def _state_columns(problem: ProblemIR, state_index: dict[Sym, int], n: int) -> Callable[[Sym], int]:
    """The column of a state entry in ``[x, delta]``: a step increment ``delta(s)`` is ``n`` after ``s``.

    A closure rather than a method: it is called once per leaf of every
    lowered expression, and free variables are the cheapest lookups.
    """

    def state_col(s: Sym) -> int:
        key = Sym(s.kind if s.kind != "delta" else "state", s.name, s.args, s.index)
        if key not in state_index:
            raise UnknownNameError(f"the state entry {s} does not exist in problem '{problem.name}'",
                                   problem.location)
        return state_index[key] + (n if s.kind == "delta" else 0)

    return state_col


def _atom_table(problem: ProblemIR, fluent_preds: set) -> tuple[list[Atom], dict[Atom, int], Callable[[Atom], int]]:
    """The fluent atoms of the initial state, numbered, and ``intern``: an atom's id, numbering it if new.

    The initial atoms come first, sorted by name, so that ids do not depend
    on the order the problem lists them in; grounding adds the rest as it
    meets them.
    """
    atoms: list[Atom] = []
    atom_id: dict[Atom, int] = {}

    def intern(a: Atom) -> int:
        if a not in atom_id:
            atom_id[a] = len(atoms)
            atoms.append(a)
        return atom_id[a]

    for a in sorted((a for a in problem.init_atoms if a.predicate in fluent_preds), key=str):
        intern(a)
    return atoms, atom_id, intern


def _goal_atoms(problem: ProblemIR, fluent_preds: set, static_facts: set[Atom],
                intern: Callable[[Atom], int]) -> tuple[list[int], list[int]]:
    """The goal's positive and negated atoms, as ids.

    A static goal atom that already holds (or a negated one that does not)
    is left out: it holds in every state.  One that cannot hold is kept as
    an atom no action adds, and ``problem.notes`` says that no plan exists.
    """
    goal_pos = [intern(a) for a in problem.goal_pos if a.predicate in fluent_preds]
    goal_neg = [intern(a) for a in problem.goal_neg if a.predicate in fluent_preds]
    for a in problem.goal_pos:
        if a.predicate not in fluent_preds and a not in static_facts:
            problem.notes.append(f"the goal {a} is a static atom that is false: no plan exists")
            goal_pos.append(intern(a))
    for a in problem.goal_neg:
        if a.predicate not in fluent_preds and a in static_facts:
            problem.notes.append(f"the goal (not {a}) negates a static atom that is true: no plan exists")
            goal_neg.append(intern(a))
    return goal_pos, goal_neg


def _static_test(static_facts: set[Atom]) -> Callable[[Atom], bool]:
    """Whether a ground static atom holds: PDDL's ``=`` by its arguments, the others in the initial state."""

    def static_true(a: Atom) -> bool:
        if a.predicate == EQUALITY:
            return a.args[0] == a.args[1]
        return a in static_facts

    return static_true


def _ground_actions(problem: ProblemIR, objects: dict[str, str], fluent_preds: set,
                    static_true: Callable[[Atom], bool], intern: Callable[[Atom], int],
                    state_col: Callable[[Sym], int], n: int) -> list[GroundAction]:
    """Every schema's groundings whose static preconditions hold, numbered in schema order.

    ``n`` is the size of the state vector: an action's own controls are
    the columns after it in ``z = [x, u]``.
    """
    dom = problem.domain
    conditioned = {}  # the action-conditioned task constraints, by schema
    for tc in problem.task_constraints:
        if tc.when == "action":
            conditioned.setdefault(tc.action, []).append(tc)
    actions: list[GroundAction] = []
    for schema in dom.actions:
        static_pos = [a for a in schema.pre_pos if a.predicate not in fluent_preds]
        static_neg = [a for a in schema.pre_neg if a.predicate not in fluent_preds]
        for binding in _bindings(schema, objects, dom, static_pos, static_neg, static_true):
            actions.append(_ground_action(len(actions), schema, binding, fluent_preds, intern,
                                          state_col, n, conditioned.get(schema.name, [])))
    return actions


def _task_constraints(problem: ProblemIR, state_col: Callable[[Sym], int]) -> tuple[list, list, list]:
    """The goal constraints and the 'always' and 'final' unions, lowered over ``x``.

    Returns ``(goal constraints, always, final)``.  A control in them is an
    error: no action's controls exist outside that action.
    """
    def x_col(s: Sym) -> int:
        if s.kind == "control":
            raise DslError(f"control '{s.name}' is used outside its action", problem.location)
        return state_col(s)

    goal_cons = [_lower(c, x_col) for c in problem.goal_constraints]
    always = [[[_lower(c, x_col) for c in reg] for reg in tc.regions]
              for tc in problem.task_constraints if tc.when == "always"]
    final = [[[_lower(c, x_col) for c in reg] for reg in tc.regions]
             for tc in problem.task_constraints if tc.when == "final"]
    return goal_cons, always, final


def _separations(problem: ProblemIR, state_col: Callable[[Sym], int]) -> list[tuple[np.ndarray, float]]:
    """Each separation as (objects x dims) state columns and its minimum distance."""
    dom = problem.domain
    separations = []
    for sep in problem.separations:
        cols = []
        for o in sep.objects:
            row = []
            for vname in sep.variables:
                vdef = dom.variables[vname]
                row.extend(state_col(vdef.sym((o,), i)) for i in range(vdef.shape))
            cols.append(row)
        dims = sum(dom.variables[vname].shape for vname in sep.variables)  # (0, dims) with no objects: no pairs
        separations.append((np.asarray(cols, dtype=np.int64).reshape(len(cols), dims), sep.min_distance))
    return separations


def _atom_masks(problem: ProblemIR, actions: list[GroundAction],
                atom_id: dict[Atom, int]) -> tuple[list[np.ndarray], np.ndarray]:
    """The (actions x atoms) bool masks of pre_pos, pre_neg, add and delete, and the initial atoms.

    Dense masks beside the actions' id lists, for whole-array use (:mod:`gtpmip.hfg.pack` packs them
    into bit words).
    """
    A, m = len(actions), len(atom_id)
    masks = [np.zeros((A, m), dtype=bool) for _ in range(4)]
    for a in actions:
        for mask, ids in zip(masks, (a.pre_pos, a.pre_neg, a.add, a.delete)):
            mask[a.index, ids] = True
    init_atoms = np.zeros(m, dtype=bool)
    init_atoms[[atom_id[a] for a in problem.init_atoms if a in atom_id]] = True
    return masks, init_atoms


def _tuples(types, objects: dict[str, str], dom) -> list[tuple[str, ...]]:
    pools = [[o for o, t in objects.items() if dom.is_subtype(t, ty)] for ty in types]
    return list(itertools.product(*pools))


def _bindings(schema: ActionSchema, objects, dom, static_pos, static_neg, static_true):
    """Type-correct parameter bindings whose static preconditions hold, by backtracking."""
    params = schema.params
    pools = [[o for o, t in objects.items() if dom.is_subtype(t, p.type)] for p in params]
    order = {p: i for i, p in enumerate(params)}

    def depth(atom: Atom) -> int:  # the parameter index after which the atom is fully bound
        return max((order[a] for a in atom.args if isinstance(a, Param)), default=-1)

    checks: list[list[tuple[Atom, bool]]] = [[] for _ in range(len(params) + 1)]
    for atom in static_pos:
        checks[depth(atom) + 1].append((atom, True))
    for atom in static_neg:
        checks[depth(atom) + 1].append((atom, False))
    if any(static_true(a.ground({})) != want for a, want in checks[0]):
        return
    binding: dict[Param, str] = {}

    def rec(i: int):
        if i == len(params):
            yield dict(binding)
            return
        for o in pools[i]:
            binding[params[i]] = o
            if all(static_true(a.ground(binding)) == want for a, want in checks[i + 1]):
                yield from rec(i + 1)
        binding.pop(params[i], None)

    yield from rec(0)


def _ground_action(index, schema: ActionSchema, binding, fluent_preds, intern, state_col, n,
                   conditioned) -> GroundAction:
    args = tuple(binding[p] for p in schema.params)
    names, lo, hi = [], [], []
    local: dict[tuple[str, int], int] = {}
    for c in schema.controls:
        for i in range(c.shape):
            local[(c.name, i)] = n + len(names)
            names.append(f"{c.name}[{i}]" if c.shape > 1 else c.name)
            lo.append(c.lower[i])
            hi.append(c.upper[i])

    def bind(s: Sym) -> Sym | None:
        if any(isinstance(a, Param) for a in s.args):
            return s.with_args(tuple(binding[a] if isinstance(a, Param) else a for a in s.args))
        return None

    def col(s: Sym) -> int:
        if s.kind == "control":
            if s.args != (schema.name,) or (s.name, s.index) not in local:
                raise DslError(f"control '{s.name}' is not a control of this action", schema.location,
                               schema.name)
            return local[(s.name, s.index)]
        return state_col(s)

    def ids(atoms) -> np.ndarray:
        return np.asarray(sorted({intern(a.ground(binding)) for a in atoms if a.predicate in fluent_preds}),
                          dtype=np.int64)

    guards = [_lower(g.substitute(bind), col) for g in schema.guards]
    effects = [(state_col(bind(s) or s), e.substitute(bind).lower(col)) for s, e in schema.effects]
    cost = schema.cost.substitute(bind).lower(col) if schema.cost is not None else None
    cond = [[[_lower(c.substitute(bind), col) for c in reg] for reg in tc.regions] for tc in conditioned]
    return GroundAction(index, schema, args, ids(schema.pre_pos), ids(schema.pre_neg), ids(schema.add),
                        ids(schema.delete), names, np.asarray(lo, dtype=float), np.asarray(hi, dtype=float),
                        guards, effects, cost, cond)
