"""The Python DSL: mistakes caught where they are made, and the same IR as the HPD files."""

from __future__ import annotations

import numpy as np
import pytest

import gtpmip
from gtpmip.dsl import Domain, any_of, delta, sum_squares
from gtpmip.dsl.errors import (
    ArityError,
    DslError,
    NonConvexError,
    ScopeError,
    ShapeError,
    TypeMismatchError,
    UnknownNameError,
)
from gtpmip.examples.warehouse.tasks import serve, task3
from gtpmip.hfg.ground import ground

from .conftest import line_of, shared_path


def _domain():
    wh = Domain("w")
    Box, Robot = wh.type("box"), wh.type("robot")
    handempty, holding = wh.predicate("handempty"), wh.predicate("holding", Box)
    robot = wh.variable("robot", shape=2)
    pose = wh.variable("pose", Box, shape=2)

    @wh.action
    def move(a):
        v = a.control("v", shape=2, lower=-1, upper=1)
        a.requires(handempty)
        a.sets(robot, robot + v)

    return wh, Box, Robot, handempty, holding, robot, pose, move


def _expect(etype, marker, fragment, action=None):
    """Assert the raised error's type, message, action and line (the line holding ``marker``)."""
    class _Check:
        def __enter__(self):
            self.ctx = pytest.raises(etype)
            self.info = self.ctx.__enter__()
            return self

        def __exit__(self, *exc):
            handled = self.ctx.__exit__(*exc)
            e = self.info.value
            assert fragment in str(e), str(e)
            assert e.location is not None and e.location.file == __file__
            assert e.location.line == line_of(__file__, marker), str(e)
            if action is not None:
                assert e.action == action and f"in action '{action}'" in str(e)
            return handled
    return _Check()


def test_wrong_arity_names_action_and_line():
    wh, Box, Robot, handempty, holding, robot, pose, move = _domain()
    with _expect(ArityError, "# E-arity", "'holding' takes 1 argument(s), got 2", "pick"):
        @wh.action
        def pick(a, b: Box):
            a.requires(holding(b, b))  # E-arity


def test_wrong_argument_type():
    wh, Box, Robot, handempty, holding, robot, pose, move = _domain()
    with _expect(TypeMismatchError, "# E-type", "argument 1 'r' has type 'robot', expected 'box'", "grab"):
        @wh.action
        def grab(a, r: Robot):
            a.causes(holding(r))  # E-type


def test_unknown_predicate_from_another_domain():
    wh, Box, *_ = _domain()
    other = Domain("other")
    alien = other.predicate("alien")
    with _expect(UnknownNameError, "# E-pred", "unknown predicate 'alien'", "act"):
        @wh.action
        def act(a):
            a.requires(alien)  # E-pred


def test_shape_mismatch():
    wh, Box, Robot, handempty, holding, robot, pose, move = _domain()
    height = wh.variable("height", Box, shape=3)
    with _expect(ShapeError, "# E-shape", "shapes 2 and 3", "lift"):
        @wh.action
        def lift(a, b: Box):
            a.requires(sum_squares(robot - height[b]) <= 1)  # E-shape


def test_control_used_outside_its_action():
    wh, Box, Robot, handempty, holding, robot, pose, move = _domain()
    with _expect(ScopeError, "# E-scope", "control 'v' of action 'move' is used", "drift"):
        @wh.action
        def drift(a):
            a.sets(robot, robot + move.v)  # E-scope


def test_nonconvex_guard_names_term_action_and_line():
    wh, Box, Robot, handempty, holding, robot, pose, move = _domain()
    with _expect(NonConvexError, "# E-convex", "the term 'robot[0]*robot[1]'", "bad"):
        @wh.action
        def bad(a):
            a.requires(robot[0] * robot[1] <= 1)  # E-convex


def test_nonaffine_effect_is_refused():
    wh, Box, Robot, handempty, holding, robot, pose, move = _domain()
    with _expect(NonConvexError, "# E-affine", "must be affine", "square"):
        @wh.action
        def square(a):
            a.sets(robot[0], robot[0] * robot[0])  # E-affine


def test_set_target_must_be_a_state_variable():
    wh, Box, Robot, handempty, holding, robot, pose, move = _domain()
    with _expect(DslError, "# E-target", "is not a state variable", "odd"):
        @wh.action
        def odd(a):
            a.sets(robot + 1, robot)  # E-target


def test_chained_comparison_in_an_action():
    wh, Box, Robot, handempty, holding, robot, pose, move = _domain()
    with _expect(DslError, "# E-chain", "between(a, x, b)", "chain"):
        @wh.action
        def chain(a):
            a.requires(0 <= robot[0] <= 1)  # E-chain


def test_goal_on_an_unknown_variable():
    wh, Box, *_ = _domain()
    other = Domain("other")
    alien = other.variable("alien")
    p = wh.problem("p")
    with _expect(UnknownNameError, "# E-goalvar", "unknown variable 'alien'"):
        p.goal(alien == 1)  # E-goalvar


def test_unknown_object_in_a_problem():
    wh, Box, Robot, handempty, holding, robot, pose, move = _domain()
    p = wh.problem("p")
    p.objects(Box, "b1")
    with _expect(UnknownNameError, "# E-obj", "unknown object 'b9'"):
        p.init(pose["b9"] == [0, 0])  # E-obj


def test_object_of_the_wrong_type_in_a_problem():
    wh, Box, Robot, handempty, holding, robot, pose, move = _domain()
    p = wh.problem("p")
    p.objects(Robot, "r1")
    with _expect(TypeMismatchError, "# E-objtype", "object 'r1' has type 'robot', expected 'box'"):
        p.goal(holding("r1"))  # E-objtype


def test_control_in_a_goal():
    wh, Box, Robot, handempty, holding, robot, pose, move = _domain()
    p = wh.problem("p")
    with _expect(ScopeError, "# E-goalctl", "may only use state variables"):
        p.goal(move.v[0] == 1)  # E-goalctl


def test_init_must_be_an_assignment():
    wh, Box, Robot, handempty, holding, robot, pose, move = _domain()
    p = wh.problem("p")
    with _expect(DslError, "# E-init", "is not of the form 'variable == value'"):
        p.init(robot[0] <= 1)  # E-init


def test_a_variable_given_two_initial_values_is_refused_where_the_second_is():
    """The last one silently won; the same value twice is harmless and kept."""
    wh, Box, Robot, handempty, holding, robot, pose, move = _domain()
    p = wh.problem("p")
    p.init(handempty, robot == [0, 0], robot[1] == 0)  # the same value again
    with _expect(DslError, "# E-init2", "init: robot[0] is given 3 here and 0 before (at "):
        p.init(robot == [3, 3])  # E-init2
    assert p.ir.init_values == {s: 0.0 for s in p.ir.init_values} and len(p.ir.init_values) == 2


@pytest.mark.parametrize("value", [float("nan"), float("inf"), -np.inf])
def test_a_value_that_is_not_finite_is_refused_where_it_is_written(value):
    """An infinite initial value once ended in an AssertionError inside the encoder, a NaN in
    'no initial value'."""
    wh, Box, Robot, handempty, holding, robot, pose, move = _domain()
    p = wh.problem("p")
    with _expect(DslError, "# E-init-nan", f"the number {value} is not finite"):
        p.init(robot == [value, 0.0])  # E-init-nan
    with _expect(DslError, "# E-goal-nan", "is not finite"):
        p.goal(robot[0] <= value)  # E-goal-nan


def test_nan_bounds_are_refused_and_infinite_ones_mean_unbounded():
    wh, Box, Robot, handempty, holding, robot, pose, move = _domain()
    with _expect(DslError, "# E-var-nan", "variable 'z': a bound is NaN"):
        wh.variable("z", lower=float("nan"))  # E-var-nan
    with _expect(DslError, "# E-var-order", "variable 'y': lower bound above upper bound"):
        wh.variable("y", lower=1.0, upper=0.0)  # E-var-order
    with _expect(DslError, "# E-ctl-nan", "control 'u': a bound is NaN"):
        @wh.action
        def push(a):
            a.control("u", shape=2, lower=[0.0, float("nan")], upper=1.0)  # E-ctl-nan
    assert wh.variable("x", lower=-np.inf, upper=np.inf) is not None


def test_a_control_of_no_entries_or_a_negative_shape_is_refused():
    """shape=0 was accepted silently, shape=-1 ended in numpy's own ValueError."""
    wh, Box, Robot, handempty, holding, robot, pose, move = _domain()
    for shape in (0, -1):
        with _expect(ShapeError, "# E-ctl-shape", f"control 'u': shape must be a positive integer, not {shape}"):
            @wh.action
            def push(a):
                a.control("u", shape=shape)  # E-ctl-shape


def test_an_unnamed_object_and_a_decorated_non_function_are_refused():
    wh, Box, Robot, handempty, holding, robot, pose, move = _domain()
    p = wh.problem("p")
    with _expect(DslError, "# E-obj-name", "objects(): a name is a non-empty string, not 5"):
        p.objects(Box, "b1", 5)  # E-obj-name
    with _expect(DslError, "# E-act-fn", "action() decorates a function of the action builder, not 5"):
        wh.action(5)  # E-act-fn


def test_nonconvex_objective():
    wh, Box, Robot, handempty, holding, robot, pose, move = _domain()
    p = wh.problem("p")
    with _expect(NonConvexError, "# E-obj-convex", "objective"):
        p.minimize(-sum_squares(delta(robot)))  # E-obj-convex


def test_unknown_control_of_an_action():
    wh, Box, Robot, handempty, holding, robot, pose, move = _domain()
    with _expect(UnknownNameError, "# E-ctl", "action 'move' has no control 'w'"):
        move.w  # noqa: B018  # E-ctl


def test_task_constraint_with_a_foreign_control():
    wh, Box, Robot, handempty, holding, robot, pose, move = _domain()
    p = wh.problem("p")
    with _expect(ScopeError, "# E-taskctl", "not conditioned on that action"):
        p.always(any_of(move.v[0] <= 0.5))  # E-taskctl


def test_a_valid_dsl_problem_builds_the_ir():
    wh, Box, Robot, handempty, holding, robot, pose, move = _domain()
    p = wh.problem("p")
    boxes = p.objects(Box, "b1", "b2")
    p.init(handempty, robot == [0, 0], pose["b1"] == [1, 1], pose["b2"] == [2, 2])
    p.goal(robot == [3, 0])
    p.when(move, any_of([move.v[0] <= 0.5], [move.v[1] <= 0.5]))
    p.separate(pose, boxes, 0.5)
    p.minimize(sum_squares(delta(robot)))
    task = ground(p.ir)
    assert task.summary()["actions"] == 1
    assert task.state_names == ["robot[0]", "robot[1]", "pose(b1)[0]", "pose(b1)[1]", "pose(b2)[0]",
                                "pose(b2)[1]"]
    np.testing.assert_allclose(task.init_state, [0, 0, 1, 1, 2, 2])
    assert len(task.actions[0].conditioned[0]) == 2  # a union of two regions


# ---------------------------------------------------------------- the same IR as the HPD files


def _canon(lowered, names):
    """A lowered expression as name-keyed, rounded coefficients (independent of column order)."""
    cols = [names[c] for c in lowered.cols]
    lin = {n: round(v, 9) for n, v in zip(cols, lowered.lin) if v}
    quad = {}
    for i, a in enumerate(cols):
        for j, b in enumerate(cols):
            if lowered.quad[i, j]:
                key = tuple(sorted((a, b)))
                quad[key] = round(quad.get(key, 0.0) + lowered.quad[i, j], 9)
    norms = sorted(str(sorted((cols[k], round(A[r, k], 9)) for r in range(A.shape[0])
                              for k in range(A.shape[1]) if A[r, k])) for _, A, _ in lowered.norms)
    return (round(lowered.const, 9), tuple(sorted(lin.items())), tuple(sorted(quad.items())), tuple(norms))


def _describe(task, rename):
    """Everything grounding produced, with DSL names mapped onto HPD names."""
    st = [rename(n) for n in task.state_names]
    out = {
        "atoms": sorted(map(str, task.atoms)),
        "init_atoms": sorted(str(task.atoms[i]) for i in np.flatnonzero(task.init_atoms)),
        "goal": sorted(str(task.atoms[i]) for i in task.goal_pos),
        "state": sorted(st),
        "init": sorted(zip(st, task.init_state.round(9))),
        "goal_constraints": sorted((c.sense, _canon(c.lowered, st)) for c in task.goal_constraints),
        "separations": sorted((tuple(tuple(st[c] for c in row) for row in cols), d)
                              for cols, d in task.separations),
        "stage": _canon(task.stage_cost, st + [f"delta({n})" for n in st]),
        "always": len(task.always), "final": len(task.final),
        "actions": {},
    }
    for a in task.actions:
        names = st + [rename(f"{a.schema.name}.{c}") for c in a.control_names]
        out["actions"][a.name] = {
            "pre": (sorted(str(task.atoms[i]) for i in a.pre_pos), sorted(str(task.atoms[i]) for i in a.pre_neg)),
            "eff": (sorted(str(task.atoms[i]) for i in a.add), sorted(str(task.atoms[i]) for i in a.delete)),
            "controls": sorted(zip(names[len(st):], a.control_lower, a.control_upper)),
            "guards": sorted((g.sense, _canon(g.lowered, names)) for g in a.guards),
            "effects": sorted((st[c], _canon(e, names)) for c, e in a.effects),
            "conditioned": sorted(str(sorted((g.sense, _canon(g.lowered, names)) for r in u for g in r))
                                  for u in a.conditioned),
        }
    return out


def _dsl_to_hpd(name: str) -> str:
    table = {"robot[0]": "xr", "robot[1]": "yr", "move.v[0]": "vx", "move.v[1]": "vy",
             "move_holding.v[0]": "vx", "move_holding.v[1]": "vy", "place.g[0]": "xg", "place.g[1]": "yg"}
    if name in table:
        return table[name]
    if name.startswith("pose("):
        obj, idx = name[5:].split(")[")
        return ("x" if idx == "0]" else "y") + obj
    return name


def _hpd_names(name: str) -> str:
    return name.split(".", 1)[1] if "." in name else name


@pytest.mark.parametrize("task, make", [("task3", task3), ("serve", serve)])
def test_dsl_example_gives_the_same_ir_as_the_hpd_file(task, make):
    d = shared_path("hpd", "paper", task, "domain.hpd")
    hpd = _describe(ground(gtpmip.load(str(d), str(d).replace("domain", "problem"))), _hpd_names)
    mine = _describe(ground(make().ir), _dsl_to_hpd)
    assert mine.keys() == hpd.keys()
    for key in mine:
        assert mine[key] == hpd[key], key


def _stepper(step_bound: float):
    """A robot on a line whose move's bound is an action function's default argument (``step=...``), and
    one ``reach`` action per waypoint made in a loop that binds its index as ``k=k``."""
    d = Domain("stepper")
    robot = d.variable("robot")

    @d.action
    def move(a, step=step_bound):
        v = a.control("v", lower=-step, upper=step)
        a.sets(robot, robot + v)

    reached = []
    for k in range(2):
        flag = d.predicate(f"reached{k}")
        reached.append(flag)

        def reach(a, k=k, flag=flag):
            a.requires(robot == 2.0 * (k + 1))
            a.causes(flag)
        reach.__name__ = f"reach{k}"
        d.action(reach)
    p = d.problem("line")
    p.init(robot == 0.0)
    p.goal(*reached)
    return d, p


def test_a_default_argument_of_an_action_function_is_a_python_value_not_an_object_parameter():
    """``def move(a, step=1.0)`` was taken as an object parameter (``TypeError: bad operand type for unary
    -: 'Param'``), and a loop's ``k=k`` the same way: they keep their values; the plan uses them."""
    d, p = _stepper(1.0)
    assert [(s.name, s.params) for s in d.ir.actions] == [("move", ()), ("reach0", ()), ("reach1", ())]
    plan = p.solve(time_limit=60)
    assert plan.status == "optimal" and plan.valid
    moves = [s for s in plan.steps if s.action == "move"]
    assert len(moves) == 4  # four unit moves reach 4.0: the default bound 1.0 holds
    assert [s.action for s in plan.steps if s.action != "move"] == ["reach0", "reach1"]


def test_an_object_parameter_with_a_default_or_a_star_parameter_is_refused_at_the_users_line():
    d = Domain("bad")
    Box = d.type("box")
    with pytest.raises(TypeMismatchError, match=r"parameter 'b' is an object of type 'box' and takes no default"):
        @d.action
        def pick(a, b: Box = None):
            pass
    with pytest.raises(DslError, match=r"parameter 'boxes': an action's parameters are its objects"):
        @d.action
        def pick_all(a, *boxes):
            pass


def test_a_missing_initial_value_is_refused_at_the_problems_line_before_anything_is_built():
    """A battery no ``init`` gives a value was found by the encoder, seconds into the solve, as
    ``no initial value for battery`` with no line; it is refused first, at the problem's line."""
    d = Domain("battery")
    robot = d.variable("robot")
    battery = d.variable("battery", lower=0, upper=10)

    @d.action
    def move(a):
        v = a.control("v", lower=-1, upper=1)
        a.sets(robot, robot + v)
        a.sets(battery, battery - 1)

    p = d.problem("p")  # E-no-init
    p.init(robot == 0.0)
    p.goal(robot == 2.0)
    with _expect(DslError, "# E-no-init", "problem 'p': no initial value for battery; give each one in init()"):
        p.solve(time_limit=30)
