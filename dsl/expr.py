"""A small JuMP-style algebra: affine and convex quadratic expressions and norms.

Why its own algebra rather than cvxpy's: the same expression must be lowered
to three consumers (interval arithmetic in the graph, pyscipopt constraints,
cvxpy re-optimisation) and grounded over objects many times, so it is kept as
plain coefficient dictionaries over hashable :class:`Sym` leaves that
``substitute`` and ``lower`` turn into arrays without any re-parsing.

An :class:`Expr` is ``const + sum lin[s]*s + sum quad[s,t]*s*t + sum w*||A(..)||``
where every norm's arguments are affine.  Comparisons build
:class:`Constraint` objects in the normal form ``expr <= 0`` or ``expr == 0``
and check convexity on the spot, naming the term that breaks it.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass, field
from typing import Callable, Iterable, Sequence, Union

import numpy as np

from .errors import DegreeError, DslError, Location, NonConvexError, ShapeError, caller_location, operand_location

# --------------------------------------------------------------------------- leaves


@dataclass(frozen=True)
class Param:
    """A lifted object parameter of an action schema (``?obj``, or ``b: Box`` in the DSL)."""

    name: str
    type: str = "object"

    def __str__(self) -> str:
        return f"?{self.name}"


Arg = Union[str, Param]


@dataclass(frozen=True)
class Sym:
    """One scalar leaf: a state entry, a control component, or a state entry's step increment.

    ``kind`` is ``"state"`` (``name(args)[index]``, the value before the step),
    ``"control"`` (a decision variable of an action, a velocity or a placement
    point, whose single arg is the action's name) or ``"delta"`` (``x_{t+1} - x_t`` of a state entry, used by
    objectives).  ``label`` is only for messages (the HPD spelling ``xo``).
    """

    kind: str
    name: str
    args: tuple[Arg, ...] = ()
    index: int = 0
    label: str | None = field(default=None, compare=False)
    size: int = field(default=1, compare=False)

    def sort_key(self) -> tuple:
        return (self.kind, self.name, tuple(str(a) for a in self.args), self.index)

    def with_args(self, args: tuple[Arg, ...]) -> "Sym":
        return Sym(self.kind, self.name, args, self.index, None, self.size)

    def __str__(self) -> str:
        if self.label:
            return self.label
        base = self.name
        if self.args and self.kind != "control":  # a control's arg is its owning action
            base += "(" + ",".join(str(a) for a in self.args) + ")"
        if self.size > 1:
            base += f"[{self.index}]"
        if self.kind == "delta":
            base = f"delta({base})"
        return base


# --------------------------------------------------------------------------- expressions

def _is_number(x) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def _pair(a: Sym, b: Sym) -> tuple[Sym, Sym]:
    return (a, b) if a.sort_key() <= b.sort_key() else (b, a)


class Expr:
    """A scalar affine / quadratic / norm expression (see the module docstring)."""

    __slots__ = ("const", "lin", "quad", "norms")
    __array_ufunc__ = None  # make numpy defer to our reflected operators
    __hash__ = None  # ``==`` builds a constraint

    def __init__(self, const: float = 0.0, lin: dict | None = None, quad: dict | None = None,
                 norms: tuple = ()):
        self.const = float(const)
        self.lin: dict[Sym, float] = lin or {}
        self.quad: dict[tuple[Sym, Sym], float] = quad or {}
        self.norms: tuple[tuple[float, tuple["Expr", ...]], ...] = norms

    # ---- construction helpers
    @staticmethod
    def of(x) -> "Expr":
        if isinstance(x, Expr):
            return x
        if isinstance(x, Sym):
            return Expr(0.0, {x: 1.0})
        if _is_number(x):
            if not np.isfinite(float(x)):  # a NaN or infinity would reach SCIP as a silent wrong bound
                raise DslError(f"the number {float(x)} is not finite; constraints and values take finite "
                               f"numbers", caller_location())
            return Expr(float(x))
        if isinstance(x, Vec) and len(x) == 1:
            return x[0]
        raise DslError(f"cannot use {x!r} ({type(x).__name__}) in an expression")

    def copy(self) -> "Expr":
        return Expr(self.const, dict(self.lin), dict(self.quad), self.norms)

    # ---- inspection
    @property
    def is_constant(self) -> bool:
        return not self.lin and not self.quad and not self.norms

    @property
    def is_affine(self) -> bool:
        return not self.quad and not self.norms

    def symbols(self) -> set[Sym]:
        out = set(self.lin)
        for a, b in self.quad:
            out.update((a, b))
        for _, args in self.norms:
            for e in args:
                out |= e.symbols()
        return out

    # ---- arithmetic
    def __add__(self, other):
        if isinstance(other, Vec):
            return NotImplemented
        o = Expr.of(other)
        lin = dict(self.lin)
        for s, c in o.lin.items():
            lin[s] = lin.get(s, 0.0) + c
        quad = dict(self.quad)
        for k, c in o.quad.items():
            quad[k] = quad.get(k, 0.0) + c
        return Expr(self.const + o.const, _drop_zeros(lin), _drop_zeros(quad), self.norms + o.norms)

    __radd__ = __add__

    def __neg__(self):
        return self * -1.0

    def __pos__(self):
        return self

    def __sub__(self, other):
        if isinstance(other, Vec):
            return NotImplemented
        return self + (-Expr.of(other))

    def __rsub__(self, other):
        return Expr.of(other) - self

    def __mul__(self, other):
        if isinstance(other, Vec):
            return NotImplemented
        o = Expr.of(other)
        if o.is_constant:
            return self._scale(o.const)
        if self.is_constant:
            return o._scale(self.const)
        for e in (self, o):
            if not e.is_affine:
                raise DegreeError(f"the product ({self})*({o}) has degree above two", operand_location())
        quad: dict[tuple[Sym, Sym], float] = {}
        for s, c in self.lin.items():
            for t, d in o.lin.items():
                k = _pair(s, t)
                quad[k] = quad.get(k, 0.0) + c * d
        lin: dict[Sym, float] = {}
        for s, c in self.lin.items():
            lin[s] = lin.get(s, 0.0) + c * o.const
        for t, d in o.lin.items():
            lin[t] = lin.get(t, 0.0) + d * self.const
        return Expr(self.const * o.const, _drop_zeros(lin), _drop_zeros(quad))

    __rmul__ = __mul__

    def _scale(self, k: float) -> "Expr":
        return Expr(self.const * k, {s: c * k for s, c in self.lin.items() if c * k != 0.0},
                    {p: c * k for p, c in self.quad.items() if c * k != 0.0},
                    tuple((w * k, args) for w, args in self.norms) if k != 0.0 else ())

    def __truediv__(self, other):
        o = Expr.of(other)
        if not o.is_constant:
            raise DegreeError(f"division by the non-constant expression {o}", operand_location())
        if o.const == 0.0:
            raise DslError(f"division of {self} by zero", operand_location())
        return self._scale(1.0 / o.const)

    def __rtruediv__(self, other):  # 1 / x: refused by name, not Python's "unsupported operand" TypeError
        return Expr.of(other) / self

    def __rpow__(self, base):
        raise DegreeError(f"{base}**({self}): an exponent must be a number (0, 1 or 2)", operand_location())

    def __pow__(self, p):
        if not _is_number(p) or float(p) not in (0.0, 1.0, 2.0):
            raise DegreeError(f"({self})**{p}: only the exponents 0, 1 and 2 are supported", operand_location())
        if p == 0:
            return Expr(1.0)
        if p == 1:
            return self
        if (not self.lin and not self.quad and self.const == 0.0 and len(self.norms) == 1):
            w, args = self.norms[0]
            return sum_squares(Vec(list(args))) * (w * w)
        return self * self

    def __abs__(self):
        if not self.is_affine:
            raise DegreeError(f"|{self}|: the absolute value of a non-affine expression", operand_location())
        return Expr(0.0, norms=((1.0, (self,)),))

    # ---- comparisons build constraints
    def __le__(self, other):
        return _compare(self, other, "<=")

    def __ge__(self, other):
        return _compare(other, self, "<=")

    def __eq__(self, other):  # type: ignore[override]
        return _compare(self, other, "==")

    def __lt__(self, other):
        return self.__le__(other)

    def __gt__(self, other):
        return self.__ge__(other)

    def __bool__(self):
        raise DslError("an expression has no truth value; compare it with <=, >= or == to make a constraint")

    # ---- grounding and lowering
    def substitute(self, fn: Callable[[Sym], "Expr | Sym | float | None"]) -> "Expr":
        """Replace every leaf ``s`` by ``fn(s)`` (``None`` keeps it); degree must stay <= 2."""
        memo: dict[Sym, Expr] = {}

        def sub(s: Sym) -> Expr:
            if s not in memo:
                r = fn(s)
                memo[s] = Expr.of(s) if r is None else Expr.of(r)
            return memo[s]

        out = Expr(self.const)
        for s, c in self.lin.items():
            out = out + sub(s) * c
        for (a, b), c in self.quad.items():
            out = out + (sub(a) * sub(b)) * c
        norms = tuple((w, tuple(e.substitute(fn) for e in args)) for w, args in self.norms)
        return Expr(out.const, out.lin, out.quad, out.norms + norms)

    def value(self, env: Callable[[Sym], float]) -> float:
        """Evaluate with leaf values from ``env``."""
        v = self.const + sum(c * env(s) for s, c in self.lin.items())
        v += sum(c * env(a) * env(b) for (a, b), c in self.quad.items())
        for w, args in self.norms:
            v += w * float(np.sqrt(sum(e.value(env) ** 2 for e in args)))
        return v

    def lower(self, col_of: Callable[[Sym], int]) -> "Lowered":
        """Arrays over the global columns ``col_of(sym)`` of the leaves used (see :class:`Lowered`)."""
        syms = sorted(self.symbols(), key=Sym.sort_key)
        cols_of_sym = [col_of(s) for s in syms]
        cols = sorted(set(cols_of_sym))
        local = {c: i for i, c in enumerate(cols)}
        at = {s: local[c] for s, c in zip(syms, cols_of_sym)}
        k = len(cols)
        lin = np.zeros(k)
        for s, c in self.lin.items():
            lin[at[s]] += c
        quad = _quad_matrix(self.quad, at, k)
        norms = []
        for w, args in self.norms:
            A = np.zeros((len(args), k))
            c0 = np.zeros(len(args))
            for r, e in enumerate(args):
                c0[r] = e.const
                for s, c in e.lin.items():
                    A[r, at[s]] += c
            norms.append((w, A, c0))
        return Lowered(np.asarray(cols, dtype=np.int64), self.const, lin, quad, tuple(norms))

    # ---- printing
    def __str__(self) -> str:
        parts: list[str] = []
        for s in sorted(self.lin, key=Sym.sort_key):
            parts.append(_term(self.lin[s], str(s)))
        for (a, b) in sorted(self.quad, key=lambda p: (p[0].sort_key(), p[1].sort_key())):
            name = f"{a}**2" if a == b else f"{a}*{b}"
            parts.append(_term(self.quad[(a, b)], name))
        for w, args in self.norms:
            inner = f"|{args[0]}|" if len(args) == 1 else "norm(" + ", ".join(str(e) for e in args) + ")"
            parts.append(_term(w, inner))
        if self.const or not parts:
            parts.append(_fmt(self.const))
        text = " + ".join(parts)
        return text.replace("+ -", "- ")

    def __repr__(self) -> str:
        return f"Expr({self})"


def _fmt(c: float) -> str:
    return f"{c:g}"


def _term(c: float, name: str) -> str:
    if c == 1.0:
        return name
    if c == -1.0:
        return f"-{name}"
    return f"{_fmt(c)}*{name}"


def _quad_matrix(quad: dict, at: dict, k: int) -> np.ndarray:
    """The symmetric matrix ``Q`` with ``x' Q x`` equal to the quadratic terms (positions from ``at``)."""
    Q = np.zeros((k, k))
    for (a, b), c in quad.items():
        i, j = at[a], at[b]
        if i == j:
            Q[i, i] += c
        else:
            Q[i, j] += c / 2
            Q[j, i] += c / 2
    return Q


def _drop_zeros(d: dict) -> dict:
    return {k: v for k, v in d.items() if v != 0.0}


@dataclass
class Lowered:
    """An expression as arrays over the global columns ``cols`` it uses.

    Its value at a global vector ``z`` is, with ``x = z[cols]``:
    ``const + lin @ x + x @ quad @ x + sum(w * ||A @ x + c||)``.
    """

    cols: np.ndarray
    const: float
    lin: np.ndarray
    quad: np.ndarray
    norms: tuple[tuple[float, np.ndarray, np.ndarray], ...]

    def value(self, z: np.ndarray) -> float:
        x = np.asarray(z, dtype=float)[self.cols]
        v = self.const + float(self.lin @ x) + float(x @ self.quad @ x)
        for w, A, c in self.norms:
            v += w * float(np.linalg.norm(A @ x + c))
        return v

    @property
    def is_affine(self) -> bool:
        return not self.norms and not np.any(self.quad)


# --------------------------------------------------------------------------- vectors


class Vec:
    """A fixed-length vector of scalar expressions with elementwise arithmetic."""

    __array_ufunc__ = None
    __hash__ = None

    def __init__(self, items: Iterable):
        self.items: list[Expr] = [Expr.of(x) for x in items]

    def __len__(self) -> int:
        return len(self.items)

    @property
    def shape(self) -> int:
        return len(self.items)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return Vec(self.items[i])
        if not isinstance(i, numbers.Integral) or not -len(self) <= i < len(self):
            raise ShapeError(f"index {i!r} out of range for a vector of shape {len(self)}",
                             caller_location())
        return self.items[i]

    def __iter__(self):
        return iter(self.items)

    def _zip(self, other, op: str) -> list[tuple[Expr, Expr]]:
        if isinstance(other, Vec):
            if len(other) != len(self):
                raise ShapeError(f"shapes {len(self)} and {len(other)} do not match in '{op}'",
                                 caller_location())
            return list(zip(self.items, other.items))
        if isinstance(other, (list, tuple, np.ndarray)):
            return self._zip(Vec(list(np.asarray(other, dtype=object).ravel())), op)
        o = Expr.of(other)
        return [(a, o) for a in self.items]

    def __add__(self, other):
        return Vec(a + b for a, b in self._zip(other, "+"))

    __radd__ = __add__

    def __sub__(self, other):
        return Vec(a - b for a, b in self._zip(other, "-"))

    def __rsub__(self, other):
        return Vec(b - a for a, b in self._zip(other, "-"))

    def __mul__(self, other):
        return Vec(a * b for a, b in self._zip(other, "*"))

    __rmul__ = __mul__

    def __truediv__(self, other):
        return Vec(a / b for a, b in self._zip(other, "/"))

    def __rtruediv__(self, other):
        return Vec(b / a for a, b in self._zip(other, "/"))

    def __neg__(self):
        return Vec(-a for a in self.items)

    def __matmul__(self, other):
        return sum((a * b for a, b in self._zip(other, "@")), Expr())

    __rmatmul__ = __matmul__

    def sum(self) -> Expr:
        return sum(self.items, Expr())

    def __le__(self, other):
        return Conjunction(_compare(a, b, "<=") for a, b in self._zip(other, "<="))

    def __ge__(self, other):
        return Conjunction(_compare(b, a, "<=") for a, b in self._zip(other, ">="))

    def __eq__(self, other):  # type: ignore[override]
        return Conjunction(_compare(a, b, "==") for a, b in self._zip(other, "=="))

    __lt__ = __le__
    __gt__ = __ge__

    def __bool__(self):
        raise DslError("a vector has no truth value; compare it with <=, >= or == to make constraints")

    def __str__(self) -> str:
        return "[" + ", ".join(str(e) for e in self.items) + "]"

    __repr__ = __str__


def sum_squares(v) -> Expr:
    """``||v||^2`` of a vector (or ``e**2`` of a scalar) of affine expressions."""
    items = v.items if isinstance(v, Vec) else [Expr.of(v)]
    return sum((e * e for e in items), Expr())


def norm(v) -> Expr:
    """The Euclidean norm of a vector of affine expressions: a second-order cone."""
    items = v.items if isinstance(v, Vec) else [Expr.of(v)]
    for e in items:
        if not e.is_affine:
            raise NonConvexError(f"norm({', '.join(map(str, items))}): the argument {e} is not affine",
                                 caller_location())
    return Expr(0.0, norms=((1.0, tuple(items)),))


# --------------------------------------------------------------------------- constraints


class Constraint:
    """``expr <= 0`` (convex) or ``expr == 0`` (affine), checked when made."""

    __slots__ = ("expr", "sense", "location", "text")

    def __init__(self, expr: Expr, sense: str, location: Location | None = None, text: str | None = None):
        if sense not in ("<=", "=="):
            raise ValueError(sense)
        self.expr = expr
        self.sense = sense
        self.location = location
        self.text = text or f"{expr} {sense} 0"
        check_convex(self)

    def substitute(self, fn) -> "Constraint":
        c = Constraint.__new__(Constraint)
        c.expr, c.sense, c.location, c.text = self.expr.substitute(fn), self.sense, self.location, self.text
        return c

    def holds(self, env: Callable[[Sym], float], tol: float = 1e-6) -> bool:
        v = self.expr.value(env)
        return v <= tol if self.sense == "<=" else abs(v) <= tol

    def __bool__(self):
        raise DslError(
            "a constraint has no truth value (a chained comparison such as 'a <= x <= b' "
            "needs between(a, x, b), and 'and' needs a list)", self.location)

    def __str__(self) -> str:
        return self.text

    def __repr__(self) -> str:
        return f"Constraint({self.text})"


class Conjunction(tuple):
    """Several constraints that must all hold (what a vector comparison gives)."""

    def __new__(cls, items: Iterable[Constraint]):
        return super().__new__(cls, tuple(items))

    def __bool__(self):
        raise DslError("a vector constraint has no truth value; pass it to requires/always/goal as it is",
                       caller_location())


def _compare(lhs, rhs, sense: str) -> Constraint:
    if isinstance(lhs, Vec):
        return lhs.__le__(rhs) if sense == "<=" else lhs.__eq__(rhs)
    if isinstance(rhs, Vec):
        return rhs.__ge__(lhs) if sense == "<=" else rhs.__eq__(lhs)
    a, b = Expr.of(lhs), Expr.of(rhs)
    text = f"{a} {sense} {b}"
    return Constraint(a - b, sense, caller_location(), text)


def between(lower, e, upper) -> Conjunction:
    """``lower <= e <= upper`` as two constraints (Python's chained comparison cannot build them)."""
    if isinstance(e, Vec):
        return Conjunction(list(e >= lower) + list(e <= upper))
    return Conjunction([Expr.of(e) >= lower, Expr.of(e) <= upper])


def check_convex(c: Constraint) -> None:
    """Refuse a non-convex constraint with a message naming the offending term."""
    e = c.expr
    if c.sense == "==":
        if not e.is_affine:
            bad = _first_nonlinear_term(e)
            raise NonConvexError(f"constraint '{c.text}' is not convex: an equality may not contain "
                                 f"the nonlinear term '{bad}'", c.location)
        return
    bad = convexity_violation(e)
    if bad is not None:
        raise NonConvexError(f"constraint '{c.text}' is not convex: {bad}", c.location)


def convexity_violation(e: Expr) -> str | None:
    """Why ``e`` is not a convex function (naming the term), or None when it is."""
    for w, args in e.norms:
        if w < 0:
            inner = f"|{args[0]}|" if len(args) == 1 else "norm(" + ", ".join(map(str, args)) + ")"
            return f"the term '{_term(w, inner)}' is concave (a norm with a negative coefficient)"
    if not e.quad:
        return None
    syms = sorted({s for p in e.quad for s in p}, key=Sym.sort_key)
    at = {s: i for i, s in enumerate(syms)}
    Q = _quad_matrix(e.quad, at, len(syms))
    scale = max(1.0, float(np.abs(Q).max()))
    if np.linalg.eigvalsh(Q).min() >= -1e-9 * scale:
        return None
    for s in syms:
        if Q[at[s], at[s]] < 0:
            return f"the term '{_term(Q[at[s], at[s]], f'{s}**2')}' is concave"
    for i, s in enumerate(syms):
        for j in range(i + 1, len(syms)):
            if Q[i, i] * Q[j, j] < Q[i, j] ** 2 - 1e-12 * scale:
                t = syms[j]
                return f"the term '{_term(2 * Q[i, j], f'{s}*{t}')}' makes the quadratic form indefinite"
    return "its quadratic part is not positive semidefinite"


def _first_nonlinear_term(e: Expr) -> str:
    if e.quad:
        (a, b), c = next(iter(e.quad.items()))
        return _term(c, f"{a}**2" if a == b else f"{a}*{b}")
    w, args = e.norms[0]
    return _term(w, f"|{args[0]}|" if len(args) == 1 else "norm(...)")


def constraints_of(items: Sequence) -> list[Constraint]:
    """Flatten constraints, conjunctions and lists of them."""
    out: list[Constraint] = []
    for it in items:
        if isinstance(it, Constraint):
            out.append(it)
        elif isinstance(it, (Conjunction, list, tuple)):
            out.extend(constraints_of(it))
        else:
            raise DslError(f"expected a constraint, got {it!r}", caller_location())
    return out
