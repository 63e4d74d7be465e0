"""The Python modelling language: domains with decorated actions, and problems.

A domain is built by calling methods on :class:`Domain`; each ``@domain.action``
function runs once, at decoration time, against an :class:`ActionBuilder`, so
a mistake (an unknown predicate, a wrong arity or type, a shape mismatch, a
control of another action) raises a :mod:`gtpmip.dsl.errors` exception right there,
naming the action and the line of the offending call.

    wh = Domain("warehouse")
    Box = wh.type("box")
    handempty, holding = wh.predicate("handempty"), wh.predicate("holding", Box)
    robot = wh.variable("robot", shape=2)

    @wh.action
    def move(a):
        v = a.control("v", shape=2, lower=-1.5, upper=1.5)
        a.requires(handempty)
        a.sets(robot, robot + v)
"""

from __future__ import annotations

import inspect
import numbers
import sys
from typing import Callable, Iterable

import numpy as np

from .errors import (
    ArityError,
    DslError,
    Location,
    NonConvexError,
    ScopeError,
    ShapeError,
    TypeMismatchError,
    UnknownNameError,
    caller_location,
)
from .expr import Arg, Conjunction, Constraint, Expr, Param, Sym, Vec, constraints_of, convexity_violation
from .ir import (
    ActionSchema,
    Atom,
    ControlDef,
    DomainIR,
    Objective,
    PredicateDef,
    ProblemIR,
    Separation,
    TaskConstraint,
    VariableDef,
)

# --------------------------------------------------------------------------- handles


class TypeHandle:
    """An object type, used as a parameter annotation: ``def pick(a, b: Box)``."""

    def __init__(self, name: str):
        self.name = name

    def __repr__(self) -> str:
        return f"Type({self.name})"


class Literal:
    """A possibly negated atom, ``holding(b)`` or ``~handempty``."""

    def __init__(self, atom: Atom, positive: bool = True):
        self.atom, self.positive = atom, positive

    def __invert__(self) -> "Literal":
        return Literal(self.atom, not self.positive)

    def __repr__(self) -> str:
        return str(self.atom) if self.positive else f"(not {self.atom})"


class PredicateHandle(Literal):
    """A predicate; called with arguments it gives a literal, and with arity 0 it is one."""

    def __init__(self, domain: "Domain", pdef: PredicateDef):
        super().__init__(Atom(pdef.name), True)
        self._domain, self.pdef = domain, pdef

    def __call__(self, *args) -> Literal:
        return Literal(Atom(self.pdef.name, self._domain._check_args(
            f"predicate '{self.pdef.name}'", self.pdef.param_types, args)))

    def _check_nullary(self) -> None:
        if self.pdef.param_types:
            raise ArityError(f"predicate '{self.pdef.name}' takes {len(self.pdef.param_types)} "
                             f"argument(s) but was used without any", caller_location())


class LiftedVariable:
    """A continuous variable with object parameters: ``pose[b]`` is its value for ``b``."""

    def __init__(self, domain: "Domain", vdef: VariableDef):
        self._domain, self.vdef = domain, vdef

    def __getitem__(self, args):
        args = args if isinstance(args, tuple) else (args,)
        ground = self._domain._check_args(f"variable '{self.vdef.name}'", self.vdef.param_types, args)
        return _state_value(self.vdef, ground)

    def __repr__(self) -> str:
        return f"Variable({self.vdef.name})"


def _state_value(vdef: VariableDef, args: tuple[Arg, ...]):
    syms = [vdef.sym(args, i) for i in range(vdef.shape)]
    return Expr.of(syms[0]) if vdef.shape == 1 else Vec(syms)


def delta(x):
    """The step increment ``x_{t+1} - x_t`` of a state value, for objectives."""
    if isinstance(x, Vec):
        return Vec(delta(e) for e in x)
    e = Expr.of(x)
    s = _single_sym(e)
    if s is None or s.kind != "state":
        raise DslError(f"delta() takes a state variable, not {e}", caller_location())
    return Expr.of(Sym("delta", s.name, s.args, s.index, size=s.size))


def _single_sym(e: Expr) -> Sym | None:
    if e.const == 0.0 and not e.quad and not e.norms and len(e.lin) == 1:
        (s, c), = e.lin.items()
        if c == 1.0:
            return s
    return None


class Union:
    """A disjunction of regions (each a conjunction of constraints): ``any_of(seg1, seg2)``."""

    def __init__(self, regions: list[list[Constraint]]):
        self.regions = regions


def any_of(*regions) -> Union:
    """At least one of the regions holds; each region is a constraint or a list of them."""
    if not regions:
        raise DslError("any_of() needs at least one region", caller_location())
    return Union([constraints_of([r]) for r in regions])


# --------------------------------------------------------------------------- domain


class Domain:
    """A planning domain written in Python; ``domain.ir`` is its intermediate representation."""

    def __init__(self, name: str):
        self.ir = DomainIR(name, location=caller_location())
        self.handles: dict[str, "ActionHandle"] = {}

    # ---- declarations
    def type(self, name: str, parent: TypeHandle | None = None) -> TypeHandle:
        if name in self.ir.types:
            raise DslError(f"type '{name}' is declared twice", caller_location())
        self.ir.types[name] = parent.name if parent else "object"
        return TypeHandle(name)

    def predicate(self, name: str, *types: TypeHandle) -> PredicateHandle:
        self._fresh(name, self.ir.predicates, "predicate")
        pdef = PredicateDef(name, tuple(self._type_name(t) for t in types))
        self.ir.predicates[name] = pdef
        return PredicateHandle(self, pdef)

    def variable(self, name: str, *types: TypeHandle, shape: int = 1,
                 lower: float = -np.inf, upper: float = np.inf):
        """A continuous state variable; with object types it is lifted (``pose[b]``)."""
        self._fresh(name, self.ir.variables, "variable")
        if not isinstance(shape, numbers.Integral) or shape < 1:
            raise ShapeError(f"variable '{name}': shape must be a positive integer, not {shape!r}",
                             caller_location())
        _check_bounds(f"variable '{name}'", np.asarray(float(lower)), np.asarray(float(upper)))
        vdef = VariableDef(name, tuple(self._type_name(t) for t in types), int(shape),
                           float(lower), float(upper))
        self.ir.variables[name] = vdef
        return LiftedVariable(self, vdef) if types else _state_value(vdef, ())

    def constant(self, name: str, type: TypeHandle | None = None) -> str:
        self.ir.constants[name] = self._type_name(type) if type else "object"
        return name

    def action(self, fn: Callable) -> "ActionHandle":
        """Decorator: ``fn(a, *params)`` declares the action against the builder ``a``."""
        if not inspect.isfunction(fn):
            raise DslError(f"action() decorates a function of the action builder, not {fn!r}", caller_location())
        name = fn.__name__
        if any(a.name == name for a in self.ir.actions):
            raise DslError(f"action '{name}' is declared twice", caller_location())
        code = fn.__code__
        location = Location(code.co_filename, code.co_firstlineno)
        sig = inspect.signature(fn)
        caller = sys._getframe(1)
        names = list(sig.parameters)
        if not names:
            raise DslError("an action function takes the action builder as its first argument",
                           location, name)
        params, positional, by_name = [], [], {}
        for pname in names[1:]:
            declared = sig.parameters[pname]
            if declared.kind in (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD):
                raise DslError(f"parameter '{pname}': an action's parameters are its objects, one name each "
                               "(not *args or **kwargs)", location, name)
            ann = declared.annotation
            if isinstance(ann, str):  # postponed annotations: resolve where the action is defined
                ann = caller.f_locals.get(ann, fn.__globals__.get(ann, ann))
            if declared.default is not inspect.Parameter.empty:
                if isinstance(ann, TypeHandle):
                    raise TypeMismatchError(f"parameter '{pname}' is an object of type '{ann.name}' and takes no "
                                            "default value", location, name)
                # a Python value of the action (``step=1.0``, or a loop's ``w=w``): it keeps its default
                continue
            if ann is inspect.Parameter.empty:
                tname = "object"
            elif isinstance(ann, TypeHandle):
                tname = ann.name
            else:
                raise TypeMismatchError(f"parameter '{pname}' is annotated with {ann!r}, "
                                        f"not a type of domain '{self.ir.name}'", location, name)
            param = Param(pname, tname)
            params.append(param)
            if declared.kind is inspect.Parameter.KEYWORD_ONLY:
                by_name[pname] = param
            else:
                positional.append(param)
        builder = ActionBuilder(self, name, tuple(params), location)
        try:
            fn(builder, *positional, **by_name)
        except DslError as err:
            raise err.at(action=name)
        handle = ActionHandle(builder.schema)
        self.ir.actions.append(builder.schema)
        self.handles[name] = handle
        return handle

    def problem(self, name: str) -> "Problem":
        return Problem(self, name)

    # ---- checks shared by predicates and variables
    def _fresh(self, name: str, table: dict, what: str) -> None:
        if name in table:
            raise DslError(f"{what} '{name}' is declared twice", caller_location())

    def _type_name(self, t) -> str:
        if not isinstance(t, TypeHandle) or t.name not in self.ir.types:
            raise TypeMismatchError(f"{t!r} is not a type of domain '{self.ir.name}'", caller_location())
        return t.name

    def _check_args(self, what: str, types: tuple[str, ...], args: tuple) -> tuple[Arg, ...]:
        if len(args) != len(types):
            raise ArityError(f"{what} takes {len(types)} argument(s), got {len(args)}", caller_location())
        out: list[Arg] = []
        for i, (a, t) in enumerate(zip(args, types)):
            if isinstance(a, Param):
                if not self.ir.is_subtype(a.type, t):
                    raise TypeMismatchError(f"{what}: argument {i + 1} '{a.name}' has type '{a.type}', "
                                            f"expected '{t}'", caller_location())
            elif not isinstance(a, str):
                raise TypeMismatchError(f"{what}: argument {i + 1} is {a!r}, not an object or parameter",
                                        caller_location())
            out.append(a)
        return tuple(out)


class ActionHandle:
    """What ``@domain.action`` returns: the schema, and its controls by name (``place.g``)."""

    def __init__(self, schema: ActionSchema):
        self.schema = schema

    @property
    def name(self) -> str:
        return self.schema.name

    def __getattr__(self, control: str):
        for c in self.schema.controls:
            if c.name == control:
                syms = [self.schema.control_sym(control, i) for i in range(c.shape)]
                return Expr.of(syms[0]) if c.shape == 1 else Vec(syms)
        raise UnknownNameError(f"action '{self.schema.name}' has no control '{control}'", caller_location())


class ActionBuilder:
    """The ``a`` of an action function: declares controls, requirements and effects."""

    def __init__(self, domain: Domain, name: str, params: tuple[Param, ...], location: Location):
        self._domain = domain
        self.schema = ActionSchema(name, params, location=location)

    def control(self, name: str, shape: int = 1, lower=-np.inf, upper=np.inf):
        """A decision variable of this action (velocity, placement point) with box bounds."""
        if any(c.name == name for c in self.schema.controls):
            raise DslError(f"control '{name}' is declared twice", caller_location())
        if not isinstance(shape, numbers.Integral) or isinstance(shape, bool) or shape < 1:
            raise ShapeError(f"control '{name}': shape must be a positive integer, not {shape!r}",
                             caller_location())
        lo = np.broadcast_to(np.asarray(lower, dtype=float), (shape,)).copy()
        hi = np.broadcast_to(np.asarray(upper, dtype=float), (shape,)).copy()
        _check_bounds(f"control '{name}'", lo, hi)
        self.schema.controls.append(ControlDef(name, int(shape), lo, hi))
        syms = [self.schema.control_sym(name, i) for i in range(shape)]
        return Expr.of(syms[0]) if shape == 1 else Vec(syms)

    def requires(self, *items) -> None:
        """Preconditions: literals (symbolic) and constraints (guards on the state before)."""
        for it in _flatten(items):
            if isinstance(it, PredicateHandle):
                it._check_nullary()
            if isinstance(it, Literal):
                self._check_atom(it.atom)
                (self.schema.pre_pos if it.positive else self.schema.pre_neg).append(it.atom)
            elif isinstance(it, Constraint):
                self._check_leaves(it.expr, str(it))
                self.schema.guards.append(it)
            elif isinstance(it, Union):
                raise DslError("a guard cannot be a union of regions; use separate actions, or "
                               "a task constraint conditioned on the action", caller_location())
            else:
                raise DslError(f"requires() takes literals and constraints, not {it!r}", caller_location())

    def causes(self, *literals) -> None:
        """Symbolic effects: a literal is added, a negated literal deleted."""
        for it in _flatten(literals):
            if isinstance(it, PredicateHandle):
                it._check_nullary()
            if not isinstance(it, Literal):
                raise DslError(f"causes() takes literals, not {it!r}; continuous effects use sets()",
                               caller_location())
            self._check_atom(it.atom)
            (self.schema.add if it.positive else self.schema.delete).append(it.atom)

    def sets(self, target, value) -> None:
        """Continuous effect: after the step, ``target`` equals ``value`` (affine in state before and controls)."""
        tgt = target.items if isinstance(target, Vec) else [Expr.of(target)]
        val = value.items if isinstance(value, Vec) else [Expr.of(value)]
        if len(val) == 1 and len(tgt) > 1:
            val = val * len(tgt)
        if len(tgt) != len(val):
            raise ShapeError(f"sets(): target has shape {len(tgt)} but value has shape {len(val)}",
                             caller_location())
        done = {s for s, _ in self.schema.effects}
        for t, v in zip(tgt, val):
            s = _single_sym(t)
            if s is None or s.kind != "state":
                raise DslError(f"sets(): the target {t} is not a state variable", caller_location())
            if s in done:
                raise DslError(f"sets(): {s} is set twice", caller_location())
            if not v.is_affine:
                raise NonConvexError(f"sets(): the new value of {s}, {v}, must be affine", caller_location())
            self._check_leaves(v, f"{s} := {v}")
            self.schema.effects.append((s, v))
            done.add(s)

    def cost(self, expr) -> None:
        """A convex cost paid each time the action is taken (state before and controls)."""
        e = Expr.of(expr)
        why = convexity_violation(e)
        if why:
            raise NonConvexError(f"cost '{e}' is not convex: {why}", caller_location())
        self._check_leaves(e, str(e))
        self.schema.cost = e if self.schema.cost is None else self.schema.cost + e

    # ---- checks
    def _check_atom(self, atom: Atom) -> None:
        if atom.predicate not in self._domain.ir.predicates:
            raise UnknownNameError(f"unknown predicate '{atom.predicate}' (not declared in domain "
                                   f"'{self._domain.ir.name}')", caller_location())
        for a in atom.args:
            if isinstance(a, Param) and a not in self.schema.params:
                raise ScopeError(f"parameter '{a.name}' belongs to another action", caller_location())

    def _check_leaves(self, e: Expr, what: str) -> None:
        for s in e.symbols():
            if s.kind == "control" and s.args != (self.schema.name,):
                raise ScopeError(f"control '{s.name}' of action '{s.args[0]}' is used in '{what}'",
                                 caller_location())
            if s.kind == "control" and not any(c.name == s.name for c in self.schema.controls):
                raise ScopeError(f"control '{s.name}' is not declared", caller_location())
            if s.kind == "delta":
                raise ScopeError(f"delta() belongs in objectives, not in '{what}'", caller_location())
            for a in s.args:
                if isinstance(a, Param) and a not in self.schema.params:
                    raise ScopeError(f"parameter '{a.name}' of another action is used in '{what}'",
                                     caller_location())


def _check_bounds(what: str, lo: np.ndarray, hi: np.ndarray) -> None:
    """Box bounds a user gave: infinite means unbounded, NaN means nothing and is refused."""
    if np.any(np.isnan(lo)) or np.any(np.isnan(hi)):
        raise DslError(f"{what}: a bound is NaN (an infinite one means unbounded)", caller_location())
    if np.any(lo > hi):
        raise DslError(f"{what}: lower bound above upper bound", caller_location())


def _flatten(items: Iterable) -> list:
    out: list = []
    for it in items:
        if isinstance(it, (list, tuple)) and not isinstance(it, Conjunction):
            out.extend(_flatten(it))
        elif isinstance(it, Conjunction):
            out.extend(it)
        else:
            out.append(it)
    return out


# --------------------------------------------------------------------------- problem


class Problem:
    """A problem over a :class:`Domain`: objects, initial state, goal, task constraints, objective."""

    def __init__(self, domain: Domain, name: str):
        self.domain = domain
        self.ir = ProblemIR(name, domain.ir, location=caller_location())
        self._init_at: dict = {}  # Sym -> where init() gave its value, to name a second, different one

    def solve(self, **options):
        """Plan this problem and return a validated :class:`gtpmip.Plan` (see :func:`gtpmip.solve`)."""
        from gtpmip.solve import solve  # the solver (SCIP, JAX, cvxpy) loads only when a problem is solved

        return solve(self, **options)

    def objects(self, type: TypeHandle, *names: str) -> list[str]:
        tname = self.domain._type_name(type)
        for n in names:
            if not isinstance(n, str) or not n:
                raise DslError(f"objects(): a name is a non-empty string, not {n!r}", caller_location())
            if n in self.ir.all_objects():
                raise DslError(f"object '{n}' is declared twice", caller_location())
            self.ir.objects[n] = tname
        return list(names)

    def init(self, *items) -> None:
        """Initial atoms (literals) and initial values (``robot == [0.1, 0.1]``)."""
        for it in _flatten(items):
            if isinstance(it, PredicateHandle):
                it._check_nullary()
            if isinstance(it, Literal):
                if not it.positive:
                    raise DslError(f"init: {it} is negated; initial atoms not listed are false",
                                   caller_location())
                self.ir.init_atoms.add(self._ground_atom(it.atom))
            elif isinstance(it, Constraint):
                s, value = self._assignment(it)
                if s in self.ir.init_values and self.ir.init_values[s] != value:
                    # the last one silently won: robot == [0, 0] and then robot == [3, 3] started at (3, 3)
                    before = self.ir.init_values[s] + 0.0  # + 0.0: -0 reads as 0
                    raise DslError(f"init: {s} is given {value + 0.0:g} here and {before:g} before (at "
                                   f"{self._init_at[s]}); a variable has one initial value", caller_location())
                self.ir.init_values[s] = value
                self._init_at.setdefault(s, caller_location())
            else:
                raise DslError(f"init() takes literals and 'variable == value', not {it!r}", caller_location())

    def goal(self, *items) -> None:
        """Goal literals and goal constraints on the final state."""
        for it in _flatten(items):
            if isinstance(it, PredicateHandle):
                it._check_nullary()
            if isinstance(it, Literal):
                (self.ir.goal_pos if it.positive else self.ir.goal_neg).append(self._ground_atom(it.atom))
            elif isinstance(it, Constraint):
                self._check_state_only(it.expr, str(it))
                self.ir.goal_constraints.append(it)
            else:
                raise DslError(f"goal() takes literals and constraints, not {it!r}", caller_location())

    def always(self, *items) -> None:
        """A task constraint that holds at every level (a union via ``any_of``)."""
        self._task("always", None, items)

    def final(self, *items) -> None:
        """A task constraint on the final state."""
        self._task("final", None, items)

    def when(self, action: ActionHandle, *items) -> None:
        """A task constraint that holds whenever ``action`` is taken (over its controls and the state before)."""
        if not isinstance(action, ActionHandle) or action.schema not in self.domain.ir.actions:
            raise UnknownNameError(f"when(): {action!r} is not an action of domain '{self.domain.ir.name}'",
                                   caller_location())
        self._task("action", action.name, items)

    def separate(self, variable: LiftedVariable, objects: Iterable[str], min_distance: float) -> None:
        """Pairwise separation of the objects' final values of ``variable`` (infinity norm)."""
        if not isinstance(variable, LiftedVariable) or len(variable.vdef.param_types) != 1:
            raise DslError("separate() takes a variable with one object parameter, such as pose",
                           caller_location())
        objs = tuple(objects)
        for o in objs:
            self.domain._check_args(f"variable '{variable.vdef.name}'", variable.vdef.param_types, (o,))
            self._check_object(o, variable.vdef.param_types[0])
        if min_distance <= 0:
            raise DslError(f"separate(): the distance must be positive, not {min_distance}", caller_location())
        self.ir.separations.append(Separation((variable.vdef.name,), objs, float(min_distance),
                                              caller_location()))

    def minimize(self, expr) -> None:
        """The stage cost summed over steps: convex in ``delta(...)`` and state values.  A second call
        replaces the objective, as JuMP's ``@objective`` does."""
        e = Expr.of(expr)
        why = convexity_violation(e)
        if why:
            raise NonConvexError(f"objective '{e}' is not convex: {why}", caller_location())
        for s in e.symbols():
            if s.kind == "control":
                raise ScopeError(f"objective: control '{s.name}' belongs in its action's cost()",
                                 caller_location())
            self._check_ground_sym(s)
        self.ir.objective = Objective(stage=e, count_actions=False)

    # ---- helpers
    def _task(self, when: str, action: str | None, items) -> None:
        regions: list[list[Constraint]] = []
        for it in _flatten(items):
            if isinstance(it, Union):
                regions_here = it.regions
            elif isinstance(it, Constraint):
                regions_here = [[it]]
            else:
                raise DslError(f"task constraints take constraints or any_of(...), not {it!r}",
                               caller_location())
            for reg in regions_here:
                for c in reg:
                    self._check_task_leaves(c, action)
            if isinstance(it, Union):
                self.ir.task_constraints.append(TaskConstraint(when, it.regions, action, caller_location()))
            else:
                regions.append([it])
        for reg in regions:
            self.ir.task_constraints.append(TaskConstraint(when, [reg], action, caller_location()))

    def _check_task_leaves(self, c: Constraint, action: str | None) -> None:
        for s in c.expr.symbols():
            if s.kind == "control":
                if action is None or s.args != (action,):
                    raise ScopeError(f"control '{s.name}' of action '{s.args[0]}' is used in a task "
                                     f"constraint not conditioned on that action: '{c}'", caller_location())
            else:
                self._check_ground_sym(s)

    def _check_state_only(self, e: Expr, what: str) -> None:
        for s in e.symbols():
            if s.kind != "state":
                raise ScopeError(f"'{what}' may only use state variables, not {s}", caller_location())
            self._check_ground_sym(s)

    def _check_ground_sym(self, s: Sym) -> None:
        vdef = self.domain.ir.variables.get(s.name)
        if vdef is None:
            raise UnknownNameError(f"unknown variable '{s.name}'", caller_location())
        for a, t in zip(s.args, vdef.param_types):
            if isinstance(a, Param):
                raise ScopeError(f"the action parameter '{a.name}' is used in a problem", caller_location())
            self._check_object(a, t)

    def _check_object(self, name: str, type_name: str) -> None:
        objs = self.ir.all_objects()
        if name not in objs:
            raise UnknownNameError(f"unknown object '{name}'", caller_location())
        if not self.domain.ir.is_subtype(objs[name], type_name):
            raise TypeMismatchError(f"object '{name}' has type '{objs[name]}', expected '{type_name}'",
                                    caller_location())

    def _ground_atom(self, atom: Atom) -> Atom:
        pdef = self.domain.ir.predicates.get(atom.predicate)
        if pdef is None:
            raise UnknownNameError(f"unknown predicate '{atom.predicate}' (not declared in domain "
                                   f"'{self.domain.ir.name}')", caller_location())
        for a, t in zip(atom.args, pdef.param_types):
            if isinstance(a, Param):
                raise ScopeError(f"the action parameter '{a.name}' is used in a problem", caller_location())
            self._check_object(a, t)
        return atom

    def _assignment(self, c: Constraint) -> tuple[Sym, float]:
        e = c.expr
        if c.sense == "==" and len(e.lin) == 1 and e.is_affine:
            (s, k), = e.lin.items()
            if s.kind == "state":
                self._check_ground_sym(s)
                return s, -e.const / k
        raise DslError(f"init: '{c}' is not of the form 'variable == value'", caller_location())
