"""The HPD / STRIPS PDDL reader: domain and problem files to the IR.

Plain PDDL is read with the requirements ``:strips``, ``:typing``,
``:negative-preconditions`` and ``:equality``; anything else is refused by
name.  HPD adds continuous fields whose meaning (see ``docs/hpd.md``) depends
on both files, so :func:`load` reads the pair together:

* **state variables**: names written by a ``:dynamics`` or
  ``:continuous_effect`` (``xr``, ``yr``), and the object coordinates
  ``x<obj>``, ``y<obj>`` that an action with one object parameter writes as
  ``xo, yo`` (or ``x0, y0``);
* **controls**: other names in a ``:dynamics`` right-hand side (``vx``), with
  bounds from the problem's ``<name>min`` / ``<name>max`` (or ``[-v, v]`` from
  an initial value ``v`` when those are absent);
* **continuous action parameters**: other names in an action's guard or
  continuous effect (``xg``, ``yg``): chosen freely each time it is taken;
* **constants**: every other name given a value in ``:continuous_inits``.

Strict comparisons ``<`` and ``>`` are read as ``<=`` and ``>=`` (the closure
of the region, which is what an optimiser can attain).
"""

from __future__ import annotations

import os

import numpy as np

from .errors import ArityError, DslError, Location, ParseError, TypeMismatchError, UnknownNameError, UnsupportedError
from .expr import Constraint, Expr, Param, Sym
from .infix import _Parser, evaluate, names_in, parse_formula, tokenize
from .infix import constraints as formula_constraints
from .ir import (
    EQUALITY,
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
from .sexpr import SList, Source, Token, parse

SUPPORTED_REQUIREMENTS = {":strips", ":typing", ":negative-preconditions", ":equality"}
_UNSUPPORTED_FORMULAS = {"or": "disjunctive preconditions ('or')", "imply": "implications ('imply')",
                         "exists": "existential quantifiers ('exists')",
                         "forall": "universal quantifiers ('forall')",
                         "when": "conditional effects ('when')", "increase": "numeric effects ('increase')",
                         "decrease": "numeric effects ('decrease')", "assign": "numeric effects ('assign')"}
_ACTION_FIELDS = (":parameters", ":precondition", ":effect", ":continuous_precondition", ":dynamics",
                  ":continuous_effect")
_PLACEHOLDERS = {"xo": "x", "x0": "x", "yo": "y", "y0": "y"}
TIME = "t"


# --------------------------------------------------------------------------- small helpers


def _read(path: str) -> Source:
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as err:
        raise DslError(f"cannot read '{path}': {err.strerror}") from None
    try:
        return Source(path, data.decode("utf-8"))
    except UnicodeDecodeError as err:
        line_start = data.rfind(b"\n", 0, err.start) + 1
        where = Location(path, data.count(b"\n", 0, err.start) + 1, err.start - line_start + 1)
        raise ParseError(f"the file is not UTF-8 text (byte 0x{data[err.start]:02x})", where) from None


def _expect_list(node, what: str, parent) -> SList:
    if not isinstance(node, SList):
        loc = node.location if node is not None else parent.source.location(parent.end - 1)
        found = f"'{node.text}'" if isinstance(node, Token) else "')'"
        raise ParseError(f"expected {what} but found {found}", loc)
    return node


def _expect_token(node, what: str, parent) -> Token:
    if not isinstance(node, Token):
        loc = node.location if node is not None else parent.source.location(parent.end - 1)
        raise ParseError(f"expected {what} but found {'a list' if node is not None else ')'}", loc)
    return node


def _typed_list(node: SList, variables: bool) -> list[tuple[Token, str]]:
    """``a b - t c`` (or ``?a ?b - t``) as (token, type) pairs; untyped names are ``object``."""
    out: list[tuple[Token, str]] = []
    pending: list[Token] = []
    items = node.items
    i = 0
    while i < len(items):
        tok = _expect_token(items[i], "a name", node)
        if tok.text == "-":
            if i + 1 >= len(items):
                raise ParseError("expected a type name after '-'", tok.location)
            t = items[i + 1]
            if isinstance(t, SList) and t.head() == "either":
                raise UnsupportedError("union types ('either') are not supported", t.location)
            t = _expect_token(t, "a type name", node)
            out.extend((p, t.text) for p in pending)
            pending = []
            i += 2
            continue
        if variables != tok.text.startswith("?"):
            want = "a parameter such as '?x'" if variables else "a name without '?'"
            raise ParseError(f"expected {want} but found '{tok.text}'", tok.location)
        pending.append(tok)
        i += 1
    out.extend((p, "object") for p in pending)
    return out


def _declare(seen: dict[str, Location], name: str, where: Location, what: str, verb: str = "declared") -> None:
    """Refuse a second declaration of one name, as the Python DSL does: PDDL gives no meaning to it
    (a second action or predicate of that name would silently replace the first)."""
    first = seen.get(name)
    if first is not None:
        raise DslError(f"{what} '{name}' is {verb} twice (first at {first})", where)
    seen[name] = where


def _sections(top: SList, kind: str) -> tuple[Token, list[SList]]:
    if top.head() != "define":
        raise ParseError("expected '(define' at the start of the file", top.location)
    header = _expect_list(top.items[1] if len(top.items) > 1 else None, f"'({kind} NAME)'", top)
    if header.head() != kind or len(header.items) != 2:
        other = "problem" if kind == "domain" else "domain"
        if header.head() == other:
            raise ParseError(f"expected a {kind} file but this is a {other} file", header.location)
        raise ParseError(f"expected '({kind} NAME)'", header.location)
    name = _expect_token(header.items[1], f"a {kind} name", header)
    sections = [_expect_list(s, "a section such as '(:predicates ...)'", top) for s in top.items[2:]]
    return name, sections


def _check_requirements(sec: SList) -> None:
    for item in sec.items[1:]:
        tok = _expect_token(item, "a requirement", sec)
        if tok.text not in SUPPORTED_REQUIREMENTS:
            raise UnsupportedError(f"requirement '{tok.text}' is not supported (supported: "
                                   f"{', '.join(sorted(SUPPORTED_REQUIREMENTS))})", tok.location)


# --------------------------------------------------------------------------- domain


class _RawAction:
    """An action as read, before HPD math is interpreted (that needs the problem's values)."""

    def __init__(self, name: Token):
        self.name = name
        self.params: list[tuple[Token, str]] = []
        self.math: dict[str, SList] = {}
        self.schema: ActionSchema | None = None


class _DomainReader:
    def __init__(self, source: Source):
        self.source = source
        self.ir = DomainIR("")
        self.raw_actions: list[_RawAction] = []
        self.declared: dict[str, dict[str, Location]] = {"type": {}, "predicate": {}, "action": {}, "object": {}}

    def read(self) -> None:
        top = parse(self.source)
        name, sections = _sections(top, "domain")
        self.ir.name = name.text
        self.ir.location = name.location
        for sec in sections:
            head = sec.head()
            if head == ":requirements":
                _check_requirements(sec)
            elif head == ":types":
                for tok, parent in _typed_list(SList(sec.items[1:], sec.start, sec.end, sec.source), False):
                    _declare(self.declared["type"], tok.text, tok.location, "type")
                    self.ir.types[tok.text] = parent
                    self.ir.types.setdefault(parent, "object" if parent != "object" else None)
            elif head == ":constants":
                for tok, t in _typed_list(SList(sec.items[1:], sec.start, sec.end, sec.source), False):
                    _declare(self.declared["object"], tok.text, tok.location, "constant")
                    self.ir.constants[tok.text] = t
            elif head == ":predicates":
                for p in sec.items[1:]:
                    p = _expect_list(p, "a predicate declaration such as '(on ?x ?y)'", sec)
                    pname = _expect_token(p.items[0] if p.items else None, "a predicate name", p)
                    _declare(self.declared["predicate"], pname.text, pname.location, "predicate")
                    params = _typed_list(SList(p.items[1:], p.start, p.end, p.source), True)
                    self.ir.predicates[pname.text] = PredicateDef(pname.text, tuple(t for _, t in params))
            elif head == ":action":
                self._action(sec)
            elif head in (":functions", ":derived", ":durative-action", ":process", ":event"):
                raise UnsupportedError(f"'{head}' is not supported", sec.location)
            else:
                raise ParseError(f"unknown domain section '{head}'", sec.location)
        for t, parent in self.ir.types.items():
            if parent is not None and parent not in self.ir.types:
                raise UnknownNameError(f"type '{t}' has the undeclared parent type '{parent}'",
                                       self.ir.location)

    def _action(self, sec: SList) -> None:
        raw = _RawAction(_expect_token(sec.items[1] if len(sec.items) > 1 else None, "an action name", sec))
        _declare(self.declared["action"], raw.name.text, raw.name.location, "action")
        schema = ActionSchema(raw.name.text, location=raw.name.location)
        fields: dict[str, object] = {}
        given: dict[str, Location] = {}
        items = sec.items[2:]
        for i in range(0, len(items), 2):
            key = _expect_token(items[i], "an action field such as ':precondition'", sec)
            if key.text not in _ACTION_FIELDS:
                raise ParseError(f"unknown action field '{key.text}' (expected one of "
                                 f"{', '.join(_ACTION_FIELDS)})", key.location)
            if i + 1 >= len(items):
                raise ParseError(f"expected a value after '{key.text}'", key.location)
            _declare(given, key.text, key.location, f"in action '{schema.name}', the field", "given")
            fields[key.text] = items[i + 1]
        if ":parameters" in fields:
            plist = _expect_list(fields[":parameters"], "a parameter list", sec)
            raw.params = _typed_list(plist, True)
            named: dict[str, Location] = {}
            for tok, t in raw.params:
                _declare(named, tok.text, tok.location, f"in action '{schema.name}', the parameter")
                if t not in self.ir.types:
                    raise UnknownNameError(f"unknown type '{t}'", tok.location, schema.name)
        schema.params = tuple(Param(tok.text[1:], t) for tok, t in raw.params)
        try:
            if ":precondition" in fields:
                for atom, positive in self._literals(fields[":precondition"], schema, "precondition"):
                    (schema.pre_pos if positive else schema.pre_neg).append(atom)
            if ":effect" in fields:
                for atom, positive in self._literals(fields[":effect"], schema, "effect"):
                    if atom.predicate == EQUALITY:
                        raise ParseError("'=' cannot be an effect", fields[":effect"].location)
                    (schema.add if positive else schema.delete).append(atom)
        except DslError as err:
            raise err.at(action=schema.name)
        for key in (":continuous_precondition", ":dynamics", ":continuous_effect"):
            if key in fields:
                node = _expect_list(fields[key], f"'(math ...)' or '()' after {key}", sec)
                if node.items:
                    if node.head() != "math":
                        raise ParseError(f"expected '(math ...)' after {key}", node.location, schema.name)
                    raw.math[key] = node
        raw.schema = schema
        self.raw_actions.append(raw)
        self.ir.actions.append(schema)

    def _literals(self, node, schema: ActionSchema, what: str, objects: dict[str, str] | None = None):
        node = _expect_list(node, f"a {what}", None)
        if not node.items:
            return
        head = node.head()
        if head == "and":
            for sub in node.items[1:]:
                yield from self._literals(sub, schema, what, objects)
            return
        if head in _UNSUPPORTED_FORMULAS:
            raise UnsupportedError(f"{_UNSUPPORTED_FORMULAS[head]} are not supported", node.location)
        if head == "not":
            if len(node.items) != 2:
                raise ParseError("expected exactly one atom inside 'not'", node.location)
            inner = _expect_list(node.items[1], "an atom inside 'not'", node)
            yield self._atom(inner, schema, objects), False
            return
        yield self._atom(node, schema, objects), True

    def _atom(self, node: SList, schema: ActionSchema | None, objects: dict[str, str] | None = None) -> Atom:
        """A (lifted or ground) atom, checked against the predicate's arity and types."""
        head = _expect_token(node.items[0] if node.items else None, "a predicate name", node)
        if head.text in _UNSUPPORTED_FORMULAS:
            raise UnsupportedError(f"{_UNSUPPORTED_FORMULAS[head.text]} are not supported", node.location)
        if head.text == EQUALITY:
            types: tuple[str, ...] = ("object", "object")
        else:
            pdef = self.ir.predicates.get(head.text)
            if pdef is None:
                raise UnknownNameError(f"unknown predicate '{head.text}'", head.location)
            types = pdef.param_types
        args = node.items[1:]
        if len(args) != len(types):
            raise ArityError(f"predicate '{head.text}' takes {len(types)} argument(s), got {len(args)}",
                             node.location)
        out: list = []
        for i, (a, t) in enumerate(zip(args, types)):
            tok = _expect_token(a, "an argument", node)
            if tok.text.startswith("?"):
                param = next((p for p in (schema.params if schema else ()) if p.name == tok.text[1:]), None)
                if param is None:
                    raise UnknownNameError(f"unknown parameter '{tok.text}'", tok.location)
                arg, atype = param, param.type
            else:
                known = {**self.ir.constants, **(objects or {})}
                if tok.text not in known:
                    raise UnknownNameError(f"unknown object '{tok.text}'", tok.location)
                arg, atype = tok.text, known[tok.text]
            if not self.ir.is_subtype(atype, t):
                raise TypeMismatchError(f"argument {i + 1} of '{head.text}' has type '{atype}', "
                                        f"expected '{t}'", tok.location)
            out.append(arg)
        return Atom(head.text, tuple(out))


# --------------------------------------------------------------------------- problem and HPD math


class _Names:
    """What each HPD name means for one domain/problem pair (see the module docstring)."""

    def __init__(self, domain: _DomainReader, objects: dict[str, str], inits: dict[str, tuple[float, Location]]):
        self.domain, self.objects, self.inits = domain, objects, inits
        self.scalar_state: set[str] = set()
        self.coords: set[str] = set()  # lifted coordinate variables: 'x', 'y'
        self.controls: dict[str, dict[str, str]] = {}  # action -> name -> "control" | "param"
        for raw in domain.raw_actions:
            self.controls[raw.schema.name] = {}
            for key in (":dynamics", ":continuous_effect"):
                for item, node in self._items(raw, key):
                    lhs = self._lhs(node, item)
                    if lhs in _PLACEHOLDERS:
                        self.coords.add(_PLACEHOLDERS[lhs])
                    else:
                        self.scalar_state.add(lhs)
        for raw in domain.raw_actions:
            table = self.controls[raw.schema.name]
            for item, node in self._items(raw, ":dynamics"):
                for name, _ in names_in(node["rhs"]):
                    if name != TIME and not self.is_state(name):
                        table[name] = "control"
            for key in (":continuous_precondition", ":continuous_effect"):
                for item, node in self._items(raw, key):
                    for name, _ in names_in(node["all"]):
                        if not self.is_state(name) and name not in table:
                            table[name] = "param"

    def _items(self, raw: _RawAction, key: str):
        node = raw.math.get(key)
        if node is None:
            return
        for item in node.items[1:]:
            item = _expect_list(item, "a parenthesised formula", node)
            tree = parse_formula(item.inner_text(), item.start + 1, item.source)
            yield item, {"all": tree, "rhs": _rhs(tree, item)}

    def _lhs(self, node, item: SList) -> str:
        cmp = node["all"][1][0]
        lhs = cmp[1][0]
        if len(node["all"][1]) != 1 or cmp[2] != ["=="] or lhs[0] != "name":
            raise ParseError("expected 'name == expression' in a dynamics or continuous effect",
                             item.location)
        return lhs[1]

    def is_state(self, name: str) -> bool:
        return name in self.scalar_state or (name in _PLACEHOLDERS and _PLACEHOLDERS[name] in self.coords)

    def coordinate(self, name: str) -> tuple[str, str] | None:
        """``xb3`` -> ('x', 'b3') when 'x' is a coordinate variable and 'b3' an object."""
        for c in self.coords:
            if name.startswith(c) and name[len(c):] in self.objects:
                return c, name[len(c):]
        return None

    def constant(self, name: str) -> float | None:
        if name in self.inits and not self.is_state(name) and self.coordinate(name) is None:
            if not any(name in t for t in self.controls.values()):
                return self.inits[name][0]
        return None


def _rhs(tree, item: SList):
    cmp = tree[1][0]
    return cmp[1][-1] if cmp[0] == "cmp" else ("num", 0.0, item.start)


class _ProblemReader:
    def __init__(self, domain: _DomainReader, source: Source):
        self.domain, self.source = domain, source

    def read(self) -> ProblemIR:
        d = self.domain
        top = parse(self.source)
        name, sections = _sections(top, "problem")
        problem = ProblemIR(name.text, d.ir, location=name.location, source="pddl")
        math: dict[str, SList] = {}
        goal_node = None
        init_items: list = []
        objects_seen = dict(d.declared["object"])  # the domain's constants are objects too
        for sec in sections:
            head = sec.head()
            if head == ":domain":
                dn = _expect_token(sec.items[1] if len(sec.items) > 1 else None, "a domain name", sec)
                if dn.text != d.ir.name:
                    raise DslError(f"the problem is for domain '{dn.text}' but the domain file defines "
                                   f"'{d.ir.name}'", dn.location)
            elif head == ":requirements":
                _check_requirements(sec)
            elif head == ":objects":
                for tok, t in _typed_list(SList(sec.items[1:], sec.start, sec.end, sec.source), False):
                    if t not in d.ir.types:
                        raise UnknownNameError(f"unknown type '{t}'", tok.location)
                    _declare(objects_seen, tok.text, tok.location, "object")
                    problem.objects[tok.text] = t
            elif head == ":init":
                init_items = sec.items[1:]
            elif head == ":goal":
                goal_node = sec
            elif head in (":continuous_inits", ":continuous_goals", ":external_constraints",
                          ":objective_function"):
                if len(sec.items) > 1:
                    node = _expect_list(sec.items[1], "'(math ...)'", sec)
                    if node.items and node.head() != "math":
                        raise ParseError(f"expected '(math ...)' in {head}", node.location)
                    if node.items:
                        math[head] = node
            elif head in (":metric", ":constraints", ":timed-initial-literals"):
                raise UnsupportedError(f"'{head}' is not supported", sec.location)
            else:
                raise ParseError(f"unknown problem section '{head}'", sec.location)
        objects = problem.all_objects()
        for item in init_items:
            node = _expect_list(item, "an initial atom", None)
            if node.head() == "=":
                raise UnsupportedError("numeric fluents ('=' in :init) are not supported", node.location)
            atom = d._atom(node, None, objects)
            problem.init_atoms.add(atom)
        if goal_node is not None and len(goal_node.items) > 1:
            for atom, positive in d._literals(goal_node.items[1], ActionSchema("goal"), "goal", objects):
                if any(isinstance(a, Param) for a in atom.args):
                    raise ParseError("a goal cannot use parameters", goal_node.location)
                (problem.goal_pos if positive else problem.goal_neg).append(atom)
        if math or any(r.math for r in d.raw_actions):
            problem.source = "hpd"
            _HpdMath(d, problem, math).apply()
        return problem


class _HpdMath:
    """Interprets the continuous fields of an HPD domain/problem pair into the IR."""

    def __init__(self, domain: _DomainReader, problem: ProblemIR, math: dict[str, SList]):
        self.d, self.p, self.math = domain, problem, math
        inits: dict[str, tuple[float, Location]] = {}
        given: dict[str, Location] = {}
        for item in self._items(":continuous_inits"):
            tree = parse_formula(item.inner_text(), item.start + 1, item.source)
            cmp = tree[1]
            ok = (len(cmp) == 1 and cmp[0][2] == ["=="] and cmp[0][1][0][0] == "name")
            value = None
            if ok:
                try:
                    value = evaluate(cmp[0][1][1], lambda n, o: _unknown(n, o, item.source), item.source)
                except DslError:
                    value = None
            if value is None or not value.is_constant:
                raise ParseError("expected 'name == number' in :continuous_inits", item.location)
            name = cmp[0][1][0][1]
            _declare(given, name, item.location, "the initial value of", "given")
            inits[name] = (value.const, item.location)
        self.inits = inits
        self.names = _Names(domain, problem.all_objects(), inits)

    def _items(self, key: str) -> list[SList]:
        node = self.math.get(key)
        if node is None:
            return []
        return [_expect_list(i, "a parenthesised formula", node) for i in node.items[1:]]

    # ---- name resolution
    def _state_sym(self, name: str, param: Param | None) -> Sym | None:
        n = self.names
        if name in n.scalar_state:
            return self.p.domain.variables[name].sym(())
        if name in _PLACEHOLDERS and _PLACEHOLDERS[name] in n.coords:
            coord = _PLACEHOLDERS[name]
            if param is not None:
                return Sym("state", coord, (param,), 0, label=name)
            if len(self.p.objects) == 1:  # problem level: the only object's position
                return Sym("state", coord, (next(iter(self.p.objects)),), 0)
            return None
        c = n.coordinate(name)
        if c is not None:
            return Sym("state", c[0], (c[1],), 0)
        return None

    def _resolver(self, schema: ActionSchema | None, source: Source, allow_controls: bool = True,
                  allow_time: bool = False, unknown=None):
        n = self.names
        param = schema.params[0] if schema is not None and len(schema.params) == 1 else None

        def resolve(name: str, offset: int):
            if allow_time and name == TIME:
                return Sym("control", TIME, ("",))
            s = self._state_sym(name, param)
            if s is not None:
                return s
            if name in _PLACEHOLDERS and _PLACEHOLDERS[name] in n.coords:
                if schema is not None:
                    raise DslError(f"'{name}' names the position of the action's object, but action "
                                   f"'{schema.name}' has {len(schema.params)} parameters",
                                   source.location(offset))
                raise DslError(f"'{name}' is ambiguous in a problem with {len(self.p.objects)} objects: "
                               f"name the object ('{_PLACEHOLDERS[name]}<object>')", source.location(offset))
            if schema is not None and allow_controls and name in n.controls.get(schema.name, {}):
                return schema.control_sym(name)
            if allow_controls and schema is None:
                for act, table in n.controls.items():
                    if name in table:
                        return self.p.domain.action(act).control_sym(name)
            value = n.constant(name)
            if value is not None:
                return value
            if unknown is not None:
                return unknown(name, offset)
            raise UnknownNameError(f"unknown name '{name}'", source.location(offset), schema.name if schema else None)

        return resolve

    # ---- the pieces
    def apply(self) -> None:
        n, dom = self.names, self.p.domain
        for name in sorted(n.scalar_state):
            dom.variables[name] = VariableDef(name, (), 1, style="hpd")
        for coord in sorted(n.coords):
            dom.variables[coord] = VariableDef(coord, ("object",), 1, style="hpd")
        for raw in self.d.raw_actions:
            self._action(raw)
        self._inits()
        for item in self._items(":continuous_goals"):
            tree = parse_formula(item.inner_text(), item.start + 1, item.source)
            self.p.goal_constraints.extend(
                formula_constraints(tree, self._resolver(None, item.source, allow_controls=False), item.source))
        self._external()
        self._objective()
        if "bdelta" in self.inits and n.coords == {"x", "y"}:
            self.p.separations.append(Separation(("x", "y"), tuple(self.p.objects), self.inits["bdelta"][0],
                                                 self.inits["bdelta"][1]))
        self._unread_values()
        self._unbounded_parameters()

    def _action(self, raw: _RawAction) -> None:
        schema = raw.schema
        assert schema is not None
        table = self.names.controls[schema.name]
        for cname, kind in table.items():
            lo, hi = self._bounds(cname) if kind == "control" else (-np.inf, np.inf)
            schema.controls.append(ControlDef(cname, 1, np.array([lo]), np.array([hi])))
        try:
            res = self._resolver(schema, self.d.source)
            for item, node in self.names._items(raw, ":continuous_precondition"):
                schema.guards.extend(formula_constraints(node["all"], res, item.source))
            dyn: dict[Sym, Expr] = {}
            for item, node in self.names._items(raw, ":dynamics"):
                target = Expr.of(res(self.names._lhs(node, item), item.start)).lin
                (s, _), = target.items()
                rate = self._rate(node["rhs"], schema, item)
                dyn[s] = Expr.of(s) + rate
            after = lambda s: dyn.get(s)  # noqa: E731 - effects read the state after the dynamics
            effects = dict(dyn)
            for item, node in self.names._items(raw, ":continuous_effect"):
                (s, _), = Expr.of(res(self.names._lhs(node, item), item.start)).lin.items()
                value = evaluate(node["rhs"], res, item.source).substitute(after)
                if not value.is_affine:
                    raise DslError(f"the continuous effect on {s} is not affine", item.location)
                effects[s] = value
            schema.effects = list(effects.items())
        except DslError as err:
            raise err.at(action=schema.name)

    def _unread_values(self) -> None:
        """A note naming the values in ``:continuous_inits`` that nothing reads: a misspelt state
        variable (``xrr==0.1``) leaves its value here and the variable without one."""
        nodes = [node for raw in self.d.raw_actions for node in raw.math.values()]
        nodes += [node for key, node in self.math.items() if key != ":continuous_inits"]
        read = {t.text for node in nodes for item in node.items[1:] if isinstance(item, SList)
                for t in tokenize(item.inner_text(), item.start + 1, item.source) if t.kind == "name"}
        tables = self.names.controls.values()
        read |= {b for table in tables for c, kind in table.items() if kind == "control" for b in _bound_names(c)}
        if self.p.separations:
            read.add("bdelta")
        unread = [name for name in self.inits if name not in read and self._state_sym(name, None) is None
                  and not any(name in table for table in tables)]
        if unread:
            self._note("no formula reads the values given to " + ", ".join(unread))

    def _unbounded_parameters(self) -> None:
        """A note for each action parameter that no guard and no ``:external_constraints`` item names:
        the action may set a state to any value (a misspelt ``xg`` in an effect does this)."""
        for schema in self.p.domain.actions:
            named = {s.name for c in schema.guards for s in c.expr.symbols() if s.kind == "control"}
            named |= {s.name for tc in self.p.task_constraints if tc.action == schema.name
                      for region in tc.regions for c in region for s in c.expr.symbols() if s.kind == "control"}
            free = [c for c, kind in self.names.controls[schema.name].items() if kind == "param" and c not in named]
            if free:
                self._note(f"{schema.location}: in action '{schema.name}', no guard and no :external_constraints "
                           f"item names the parameter {', '.join(repr(c) for c in free)}, so its effects may set "
                           f"any value")

    def _rate(self, rhs, schema: ActionSchema, item: SList) -> Expr:
        """``xr == vx*t`` is one step of ``xr' = xr + vx``: the coefficient of ``t`` at ``t = 1``."""
        values = []
        for t in (0.0, 1.0, 2.0):
            base = self._resolver(schema, item.source)
            values.append(evaluate(rhs, lambda n, o, b=base, t=t: t if n == TIME else b(n, o), item.source))
        zero, one, two = values
        linear = (two - one * 2.0)
        if not (zero.is_constant and zero.const == 0.0 and linear.is_constant and abs(linear.const) < 1e-12):
            raise DslError("a dynamics right-hand side must be a rate times t, such as 'vx*t'", item.location)
        return one

    def _note(self, text: str) -> None:
        if text not in self.p.notes:
            self.p.notes.append(text)

    def _bounds(self, cname: str) -> tuple[float, float]:
        lo, hi = (self.inits.get(b) for b in _bound_names(cname))
        if lo is not None or hi is not None:
            return (lo[0] if lo else -np.inf), (hi[0] if hi else np.inf)
        if cname in self.inits:
            v = abs(self.inits[cname][0])
            self._note(f"control '{cname}' is bounded by [-{v:g}, {v:g}] from its initial value")
            return -v, v
        self._note(f"control '{cname}' has no bounds ({cname}min/{cname}max not given)")
        return -np.inf, np.inf

    def _inits(self) -> None:
        n = self.names
        for name, (value, loc) in self.inits.items():
            s = self._state_sym(name, None)
            if s is not None:
                self.p.init_values[s] = value
            elif any(name in t and t[name] == "param" for t in n.controls.values()):
                self.p.notes.append(f"the initial value of the action parameter '{name}' is ignored")
        missing = []
        for vdef in self.p.domain.variables.values():
            for args in ([()] if not vdef.param_types else [(o,) for o in self.p.all_objects()]):
                if vdef.sym(args) not in self.p.init_values:
                    missing.append(vdef.base_name(args))
        if missing:
            self.p.notes.append("no initial value for " + ", ".join(missing))

    def _external(self) -> None:
        per_action: dict[str, list[list[Constraint]]] = {}
        locations: dict[str, Location] = {}
        for item in self._items(":external_constraints"):
            tree = parse_formula(item.inner_text(), item.start + 1, item.source)
            unknown: list[str] = []
            known: list[str] = []
            res = self._resolver(None, item.source, unknown=lambda n, o: unknown.append(n) or 0.0)
            for name, off in names_in(tree):
                before = len(unknown)
                res(name, off)
                if len(unknown) == before:
                    known.append(name)
            if unknown and not [k for k in known if self.names.constant(k) is None]:
                self.p.notes.append(f"{item.location}: the item ({item.inner_text()}) names no variable "
                                    f"of the problem and constrains nothing")
                continue
            if unknown:
                off = next(o for nm, o in names_in(tree) if nm == unknown[0])
                raise UnknownNameError(f"unknown name '{unknown[0]}'", item.source.location(off))
            cons = formula_constraints(tree, self._resolver(None, item.source), item.source)
            owners = {s.args[0] for c in cons for s in c.expr.symbols() if s.kind == "control"}
            if len(owners) > 1:
                raise DslError(f"the item mixes parameters of actions {sorted(owners)}", item.location)
            if owners:
                act = owners.pop()
                per_action.setdefault(act, []).append(cons)
                locations.setdefault(act, item.location)
            else:
                self.p.task_constraints.append(TaskConstraint("always", [cons], None, item.location))
        for act, regions in per_action.items():
            self.p.task_constraints.append(TaskConstraint("action", regions, act, locations[act]))

    def _objective(self) -> None:
        items = self._items(":objective_function")
        if not items:
            return
        stage = Expr()
        for item in items:
            toks = tokenize(item.inner_text(), item.start + 1, item.source)
            parser = _Parser(toks, item.source)
            tree = parser.sum()
            if parser.peek().kind != "end":
                raise parser.error("an operator or the end of the objective")
            base = self._resolver(None, item.source, allow_controls=False)

            def to_delta(name: str, offset: int, base=base):
                s = base(name, offset)
                if isinstance(s, Sym) and s.kind == "state":
                    return Sym("delta", s.name, s.args, s.index, label=f"delta({name})")
                return s

            try:
                stage = stage + evaluate(tree, to_delta, item.source)
            except DslError as err:
                raise err.at(item.location)
        from .expr import convexity_violation

        why = convexity_violation(stage)
        if why:
            raise DslError(f"the objective is not convex: {why}", items[0].location)
        self.p.objective = Objective(stage=stage, count_actions=False)


def _bound_names(control: str) -> tuple[str, str]:
    """The constants that bound a control: ``vxmin``, ``vxmax`` for ``vx``."""
    return control + "min", control + "max"


def _unknown(name: str, offset: int, source: Source):
    raise UnknownNameError(f"'{name}' is not a number", source.location(offset))


# --------------------------------------------------------------------------- entry points


def load(domain_path: str, problem_path: str) -> ProblemIR:
    """Read a domain/problem pair (HPD or STRIPS PDDL) into a :class:`~gtpmip.dsl.ir.ProblemIR`."""
    dreader = _DomainReader(_read(domain_path))
    dreader.read()
    problem = _ProblemReader(dreader, _read(problem_path)).read()
    problem.notes[:0] = [f"read {os.path.basename(domain_path)} and {os.path.basename(problem_path)}"]
    return problem
