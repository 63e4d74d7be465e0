"""The convex polish of a fixed sequence, and the brute-force reference built on it.

Hand-computable cases first (a point robot moving from a to b with a
velocity bound: one step costs ||b - a||^2, k equal steps ||b - a||^2 / k),
then disjunction choices, infeasible sequences, and brute force on random
problems whose plans must pass the independent validator.
"""

from __future__ import annotations

import numpy as np
import pytest

import gtpmip
from gtpmip.dsl import Domain, any_of, delta, sum_squares
from gtpmip.dsl.errors import DslError
from gtpmip.examples.warehouse.tasks import serve
from gtpmip.hfg.ground import ground
from gtpmip.solve.plan.plan import build_plan
from gtpmip.solve.plan.polish import disjunctions, polish, polish_plan
from gtpmip.solve.plan.validate import validate

from .brute import brute_force, idle_is_free, shortest_symbolic
from .conftest import shared_path
from .generators import random_hybrid, random_symbolic

A, B = np.array([0.5, -1.0]), np.array([1.7, 0.6])  # ||B - A||^2 = 1.44 + 2.56 = 4


def _line(vmax: float = 2.0, goal=B, extra=None):
    """A point robot that moves by a bounded v per step from A, to reach ``goal``."""
    d = Domain("line")
    robot = d.variable("robot", shape=2)

    @d.action
    def move(a):
        v = a.control("v", shape=2, lower=-vmax, upper=vmax)
        a.sets(robot, robot + v)

    p = d.problem("line")
    p.init(robot == list(A))
    if goal is not None:
        p.goal(robot == list(goal))
    p.minimize(sum_squares(delta(robot)))
    if extra is not None:
        extra(p, robot)
    return p, ground(p.ir)


def test_one_move_costs_the_squared_distance():
    _, task = _line()
    res = polish(task, 1, [(0, 0)])
    assert res.status == "optimal"
    assert res.objective == pytest.approx(4.0, rel=1e-6)
    np.testing.assert_allclose(res.controls[0], B - A, atol=1e-6)
    np.testing.assert_allclose(res.states[-1], B, atol=1e-6)


@pytest.mark.parametrize("k", [2, 3, 4])
def test_k_moves_split_the_distance(k):
    _, task = _line()
    res = polish(task, k, [(t, 0) for t in range(k)])
    assert res.objective == pytest.approx(4.0 / k, rel=1e-6)
    for u in res.controls.values():
        np.testing.assert_allclose(u, (B - A) / k, atol=1e-5)


def test_idle_steps_keep_the_state_and_cost_nothing():
    _, task = _line()
    res = polish(task, 3, [(1, 0)])
    assert res.objective == pytest.approx(4.0, rel=1e-6)
    np.testing.assert_allclose(res.states[0], res.states[1])
    np.testing.assert_allclose(res.states[2], res.states[3])


def test_unreachable_in_one_step_is_infeasible():
    _, task = _line(vmax=1.0)  # B - A = (1.2, 1.6): needs two steps
    assert polish(task, 1, [(0, 0)]).status == "infeasible"
    assert polish(task, 2, [(0, 0), (1, 0)]).objective == pytest.approx(2.0, rel=1e-6)
    best, seq, _ = brute_force(task, 3)
    assert best == pytest.approx(4.0 / 3, rel=1e-6) and seq == [(0, 0), (1, 0), (2, 0)]


def test_final_union_choices_are_enumerated_or_fixed():
    def extra(p, robot):
        p.final(any_of(robot[0] >= 2.5, robot[0] <= -2.5))

    _, task = _line(vmax=5.0, goal=None, extra=extra)
    assert disjunctions(task, 1, [(0, 0)]) == {("final", 0): [0, 1]}
    best = polish(task, 1, [(0, 0)])
    assert best.choices == {("final", 0): 0} and best.objective == pytest.approx(4.0, rel=1e-6)
    other = polish(task, 1, [(0, 0)], choices={("final", 0): 1})
    assert other.objective == pytest.approx(9.0, rel=1e-6)
    assert other.states[-1][0] == pytest.approx(-2.5, abs=1e-6)
    with pytest.raises(DslError, match="no disjunction"):
        polish(task, 1, [(0, 0)], choices={("final", 3): 0})


def test_always_union_holds_at_every_level():
    def extra(p, robot):  # a wall at x in (1, 1.5) for y > -0.5: pass below it, or stay left
        p.always(any_of(robot[0] <= 1.0, robot[0] >= 1.5, robot[1] <= -0.5))

    _, task = _line(goal=[2.0, -1.0], extra=extra)
    res = polish(task, 2, [(0, 0), (1, 0)])
    assert res.status == "optimal"
    assert len([k for k in res.choices if k[0] == "always"]) == 3
    free = polish(_line(goal=[2.0, -1.0])[1], 2, [(0, 0), (1, 0)])
    assert res.objective == pytest.approx(free.objective, rel=1e-6)  # the straight line stays below


def test_infeasible_sequences_report_infeasible():
    task = ground(serve().ir)
    index = {a.name: a.index for a in task.actions}
    # pick b1 without moving to it first: out of reach
    seq = list(enumerate(index[s] for s in ["pick(b1)", "move_holding(b1)", "place(b1)"]))
    res = polish(task, len(seq), seq)
    assert res.status == "infeasible" and res.objective is None and res.states is None


def test_polish_plan_agrees_with_the_plan_it_reads():
    task = ground(serve().ir)
    index = {a.name: a.index for a in task.actions}
    names = ["move", "pick(b1)", "move_holding(b1)", "place(b1)", "move", "pick(b2)", "move_holding(b2)",
             "place(b2)", "move"]
    seq = list(enumerate(index[s] for s in names))
    res = polish(task, len(seq), seq)
    plan = build_plan(task, res.states, res.steps(seq), status="optimal", objective=res.objective)
    again = polish_plan(task, plan)
    assert again.status == "optimal" and again.choices == res.choices
    assert again.objective == pytest.approx(res.objective, rel=1e-6)
    assert polish_plan(serve().ir, plan.to_dict()).objective == pytest.approx(res.objective, rel=1e-6)
    with pytest.raises(DslError, match="cannot be read"):
        polish_plan(task, {"steps": []})


def test_brute_force_refuses_a_stage_cost_on_the_state():
    assert idle_is_free(_line()[1])
    _, task = _line(extra=lambda p, robot: p.minimize(sum_squares(delta(robot)) + sum_squares(robot)))
    assert not idle_is_free(task)  # an idle step would cost ||robot||^2: idles cannot all go last
    with pytest.raises(ValueError, match="idle"):
        brute_force(task, 1)


@pytest.mark.parametrize("seed", [2, 3, 10, 19, 28])
def test_brute_force_plans_validate(seed):
    problem = random_hybrid(seed)
    task = ground(problem.ir)
    best, seq, _ = brute_force(task, 6)
    assert best is not None and seq
    res = polish(task, len(seq), seq)
    assert res.objective == pytest.approx(best, rel=1e-6)
    plan = build_plan(task, res.states, res.steps(seq), status="optimal", objective=best)
    v = validate(problem.ir, plan)
    assert v.valid, v.errors
    assert v.objective == pytest.approx(best, rel=1e-9)


@pytest.mark.parametrize("seed", range(8))
def test_brute_force_on_symbolic_problems_is_the_shortest_plan(seed):
    task = ground(random_symbolic(seed).ir)
    length = shortest_symbolic(task, 6)
    best, seq, _ = brute_force(task, 6)
    if length is None:
        assert best is None
    else:
        assert best == length == len(seq)


def test_shortest_symbolic_blocks_4_0():
    folder = shared_path("benchmarks", "pddl", "blocks")
    task = ground(gtpmip.load(str(folder / "domain.pddl"), str(folder / "probBLOCKS-4-0.pddl")))
    assert shortest_symbolic(task, 8) == 6
    assert shortest_symbolic(task, 5) is None
