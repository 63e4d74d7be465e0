"""The expression algebra: arithmetic, lowering to arrays, and convexity checking."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gtpmip.dsl import Vec, between, norm, sum_squares
from gtpmip.dsl.errors import DegreeError, DslError, NonConvexError, ShapeError
from gtpmip.dsl.expr import Expr, Sym

from .conftest import line_of

X, Y, Z = (Expr.of(Sym("state", n)) for n in "xyz")
V = Vec([X, Y])


def env(values: dict[str, float]):
    return lambda s: values[s.name]


# ---------------------------------------------------------------- accepted convex forms


@pytest.mark.parametrize("make", [
    lambda: X ** 2 + Y ** 2 <= 1,
    lambda: sum_squares(V - [1, 2]) <= 0.25,
    lambda: (X - Y) ** 2 + 3 * X <= 4,
    lambda: X ** 2 + X * Y + Y ** 2 <= 1,  # PSD with a cross term
    lambda: norm(V) <= X + 3,  # a second-order cone
    lambda: abs(X - 1) <= 2,
    lambda: 1 >= X ** 2,
    lambda: -X ** 2 >= -1,
    lambda: 2 * X + Y == 3,
    lambda: norm(V) ** 2 <= 4,
])
def test_convex_constraints_are_accepted(make):
    c = make()
    assert c.sense in ("<=", "==")


# ---------------------------------------------------------------- refused, naming the term


@pytest.mark.parametrize("make, term", [
    (lambda: X * Y <= 1, "x*y"),
    (lambda: -X ** 2 <= 1, "-x**2"),
    (lambda: X ** 2 >= 1, "-x**2"),
    (lambda: X ** 2 - 3 * Y ** 2 <= 0, "-3*y**2"),
    (lambda: X ** 2 + 4 * X * Y + Y ** 2 <= 1, "4*x*y"),
    (lambda: norm(V) >= 1, "-norm(x, y)"),
    (lambda: -abs(X) <= 1, "-|x|"),
])
def test_nonconvex_inequalities_are_refused_by_term(make, term):
    with pytest.raises(NonConvexError) as err:
        make()
    assert f"'{term}'" in str(err.value)
    assert "not convex" in str(err.value)


def test_equality_on_a_quadratic_is_refused():
    with pytest.raises(NonConvexError, match=r"equality may not contain the nonlinear term 'x\*\*2'"):
        X ** 2 == 1  # noqa: B015


def test_equality_on_a_norm_is_refused():
    with pytest.raises(NonConvexError, match=r"equality may not contain the nonlinear term '\|x\|'"):
        abs(X) == 1  # noqa: B015


def test_degree_above_two_is_refused():
    with pytest.raises(DegreeError, match="degree above two"):
        (X * X) * Y  # noqa: B018
    with pytest.raises(DegreeError, match="non-constant"):
        X / Y  # noqa: B018
    with pytest.raises(DegreeError, match="exponents"):
        X ** 3  # noqa: B018


def test_an_operator_the_dsl_refuses_names_the_user_s_line():
    """``1 / x`` was Python's own "unsupported operand" TypeError; these are raised at the line that
    applies the operator (the HPD reader adds its file's line and column instead)."""
    cases = [(lambda: 1 / X, "division by the non-constant expression", "op-1"),  # op-1
             (lambda: [1, 2] / Vec([X, Y]), "division by the non-constant", "op-2"),  # op-2
             (lambda: 2 ** X, "an exponent must be a number", "op-3"),  # op-3
             (lambda: (X * X) * Y, "degree above two", "op-4")]  # op-4
    for make, fragment, marker in cases:
        with pytest.raises(DegreeError, match=fragment) as err:
            make()
        assert err.value.location.file == __file__
        assert err.value.location.line == line_of(__file__, f"# {marker}")


def test_norm_of_a_nonaffine_argument_is_refused():
    with pytest.raises(NonConvexError, match="not affine"):
        norm(Vec([X * X, Y]))


def test_the_refusal_points_at_the_users_line():
    with pytest.raises(NonConvexError) as err:
        X * Y <= 1  # noqa: B015  # MARK-nonconvex-line
    assert err.value.location.file == __file__
    assert err.value.location.line == line_of(__file__, "# MARK-nonconvex-line")


def test_chained_comparison_is_an_error_not_a_silent_half():
    with pytest.raises(DslError, match="between"):
        0 <= X <= 1  # noqa: B015
    lo, hi = between(0, X, 1)
    assert lo.holds(env({"x": 0.5})) and hi.holds(env({"x": 0.5}))
    assert not hi.holds(env({"x": 1.5}))


def test_vector_shapes_must_match():
    with pytest.raises(ShapeError, match="shapes 2 and 3"):
        V + Vec([X, Y, Z])  # noqa: B018
    with pytest.raises(ShapeError):
        V[2]  # noqa: B018


def test_numpy_arrays_combine_with_vectors():
    c = V == np.array([1.0, 2.0])
    assert len(c) == 2 and all(k.holds(env({"x": 1.0, "y": 2.0})) for k in c)


# ---------------------------------------------------------------- lowering agrees with evaluation

finite = st.floats(-5, 5, allow_nan=False)


@settings(max_examples=100, deadline=None)
@given(st.lists(finite, min_size=9, max_size=9), st.lists(finite, min_size=3, max_size=3))
def test_lowered_arrays_evaluate_like_the_expression(coefs, point):
    a, b, c, d, e, f, g, h, k = coefs
    expr = a * X + b * Y + c + d * X * Y + e * Y ** 2 + f * norm(Vec([X - g, Y + h, Z])) + k * abs(Z)
    cols = {"x": 4, "y": 1, "z": 7}
    low = expr.lower(lambda s: cols[s.name])
    zvec = np.zeros(8)
    for name, col in cols.items():
        zvec[col] = point["xyz".index(name)]
    expect = expr.value(env(dict(zip("xyz", point))))
    assert low.value(zvec) == pytest.approx(expect, rel=1e-9, abs=1e-9)


def test_substitute_grounds_leaves():
    e = (X - Y) ** 2
    g = e.substitute(lambda s: Expr.of(Sym("state", "y")) + 1 if s.name == "x" else None)
    assert g.value(env({"x": 0.0, "y": 3.0})) == pytest.approx(1.0)
