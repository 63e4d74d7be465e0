"""The local search over object orders (solve/order_search.py): moves, renaming, and what it finds."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from examples.warehouse.tasks import LETTER_I, letter_task, paper_boxes, paper_task
from hfg.ground import ground
from solve import solve
from solve.answer import start_cost, steps_cost
from solve.compress import analyse, expand, length
from solve.free_order import _sequence_model
from solve.options import Options
from solve.order_search import _moves, _objects, _Renamer, search_orders, sequence_of
from solve.plan import build_plan
from solve.skeleton import symbolically_valid
from solve.starts import read_start
from solve.validate import validate


def _setup(problem, paper):
    """The grounded task, its compression, the paper plan as a start and its horizon."""
    task = ground(problem.ir)
    comp, _ = analyse(task)
    start, T = read_start(task, comp, paper)
    return task, comp, start, T


def _model(task, comp, T):
    return lambda actions, around, first, until, below=None: _sequence_model(
        task, comp, "problem", Options(), {}, T, [], actions, around, first, until, below=below)


def _order_ids(task, comp, order):
    names = {a.name: a.index for a in task.actions}
    return [names[f"{s}({b})"] for b in order for s in ("pick", "place")]


@pytest.fixture(scope="module")
def three_i():
    """Three boxes onto the letter I (task 3's first three), from paper mode's plan."""
    problem = letter_task("i3", paper_boxes(3), LETTER_I)
    paper = solve(letter_task("i3", paper_boxes(3), LETTER_I, fixed_slots=True), order="fixed")
    return (problem, *_setup(problem, paper))


def test_moves_are_every_swap_and_every_longer_move_each_a_new_order():
    order = ["a", "b", "c", "d"]
    seen = []
    for pi in _moves(order):
        assert set(pi) == set(pi.values()) and all(pi[o] != o for o in pi)  # a permutation moving each key
        seen.append(tuple(pi.get(o, o) for o in order))
    assert len(seen) == len(set(seen)) == 6 + (12 - 6)  # 6 swaps; 12 ordered pairs less the 6 next to each other
    assert tuple(order) not in seen
    three = [tuple(pi.get(o, o) for o in "xyz") for pi in _moves(list("xyz"))]
    assert sorted(three + [tuple("xyz")]) == sorted(itertools.permutations("xyz"))  # three objects: all orders


def test_renaming_swaps_roles_and_twice_gives_the_solution_back(three_i):
    problem, task, comp, start, T = three_i
    rename = _Renamer(task)
    pi = {"b1": "b3", "b3": "b1"}
    moved = rename(start, pi)
    col = {n: i for i, n in enumerate(task.state_names)}
    assert np.allclose(moved[0][:, col["pose(b3)[0]"]], start[0][:, col["pose(b1)[0]"]])
    assert [task.actions[a].name for a in sequence_of(comp, moved)][:2] == ["pick(b3)", "place(b3)"]
    assert _objects(task, comp, moved) == ["b3", "b2", "b1"]
    back = rename(moved, pi)
    assert np.array_equal(back[0], start[0]) and [r[1] for r in back[1]] == [r[1] for r in start[1]]
    assert rename(start, {"b1": "nobody", "nobody": "b1"}) is None  # no such actions or state entries


def test_symbolic_validity_follows_preconditions_and_goal(three_i):
    _, task, comp, start, _ = three_i
    seq = sequence_of(comp, start)
    assert symbolically_valid(task, seq)
    assert not symbolically_valid(task, seq[1:])  # a place before its pick
    assert not symbolically_valid(task, seq[:-2])  # a box never laid


def test_the_search_reaches_the_best_order_by_brute_force_and_returns_a_valid_plan(three_i):
    """Three boxes: each of the 6 orders' sequence model with free disjunctions, solved to optimality,
    is the brute force; the search (from paper mode's plan) reaches the cheapest of them."""
    problem, task, comp, start, T = three_i
    model = _model(task, comp, T)
    brute = min(start_cost(task, model(_order_ids(task, comp, o), None, None, None))
                for o in itertools.permutations(["b1", "b2", "b3"]))
    found, record = search_orders(task, comp, start, model, lambda s: start_cost(task, s), None, lambda: False, 60.0)
    assert start_cost(task, found) <= brute * (1 + 1e-5)
    assert record.cost == pytest.approx(start_cost(task, found))
    assert record.start_cost == pytest.approx(start_cost(task, start))
    assert record.moves_tried >= 5 and record.free_choice_solves >= 1 and record.own_sequence
    x, steps = expand(task, found[0][0], found[1])
    plan = build_plan(task, x, steps, status="feasible", objective=steps_cost(task, x, steps))
    assert length(found[1]) <= T and validate(problem.ir, plan).valid


def test_the_order_bound_skips_moves_it_proves_dearer_and_the_search_still_reaches_the_best(three_i):
    """With the order bound as the sequences' floor, moves into orders it bounds at the current cost or
    above are not solved; the search still ends at the brute force's cost (above), in fewer models."""
    from solve.order_bound import order_bound

    problem, task, comp, start, T = three_i
    model = _model(task, comp, T)
    orders = list(itertools.permutations(["b1", "b2", "b3"]))
    costs = {o: start_cost(task, model(_order_ids(task, comp, o), None, None, None)) for o in orders}
    brute = min(costs.values())
    bound = order_bound(task, comp)
    for o in orders:  # each order's floor is below its own optimum
        assert 0 < bound.floor_of(_order_ids(task, comp, o), T) <= costs[o] * (1 + 1e-6)
    found, record = search_orders(task, comp, start, model, lambda s: start_cost(task, s), None, lambda: False, 60.0,
                                  lambda actions: bound.floor_of(actions, T))
    assert start_cost(task, found) <= brute * (1 + 1e-5) and record.moves_bounded >= 1
    assert bound.floor_of(_order_ids(task, comp, ["b1", "b2"]), T) == 0.0  # a box never handled: no bound


def test_a_move_looks_only_for_plans_cheaper_than_the_current_one(three_i):
    """Each move's model has the current cost as its objective limit: SCIP prunes every node above
    it, and a move that cannot improve ends with no plan (30 boxes of task 2: a move proven so in
    9.7 s, where without the limit it ran 16.5 s to its deadline with none).  The start's own
    sequence and the free-choice models have no limit.  Below a sequence's optimum its model has no
    plan; above it, the optimum."""
    _, task, comp, start, T = three_i
    inner = _model(task, comp, T)
    seen = []

    def model(actions, around, first, until, below=None):
        got = inner(actions, around, first, until, below)
        seen.append((first is None, below, got))
        return got

    found, _ = search_orders(task, comp, start, model, lambda s: start_cost(task, s), None, lambda: False, 60.0)
    moves = [(below, got) for is_move, below, got in seen if is_move]
    assert moves and all(below is not None and (got is None or start_cost(task, got) < below) for below, got in moves)
    assert all(below is None for is_move, below, _ in seen if not is_move)
    own = inner(sequence_of(comp, found), found, None, None)
    cost = start_cost(task, own)
    assert inner(sequence_of(comp, found), found, None, None, cost * (1 - 1e-4)) is None
    assert start_cost(task, inner(sequence_of(comp, found), found, None, None, cost * (1 + 1e-4))) == pytest.approx(
        cost, rel=1e-5)


def test_a_stopped_search_returns_its_start_untouched(three_i):
    _, task, comp, start, T = three_i
    found, record = search_orders(task, comp, start, _model(task, comp, T), lambda s: start_cost(task, s), None,
                                  lambda: True, 60.0)
    assert found is start and record.moves_tried == 0 and record.cost == record.start_cost
    assert not record.own_sequence  # so the solver re-optimises the start's own sequence itself


def test_free_order_solve_records_the_search_and_can_turn_it_off():
    """Four boxes of task 2 from paper mode's plan: the searched start is cheaper than paper mode's
    plan, the plan is valid, and ``order_search=False`` leaves the record out."""
    paper = solve(paper_task(2, boxes=4, fixed_slots=True), order="fixed")
    on = solve(paper_task(2, boxes=4), start=paper, time_limit=20)
    record = on.checks["order_search"]
    assert on.valid and record["cost"] < record["start_cost"] == pytest.approx(paper.objective, rel=1e-6)
    assert on.objective <= record["cost"] * (1 + 1e-6) and sorted(record["order"]) == ["b1", "b2", "b3", "b4"]
    off = solve(paper_task(2, boxes=4), start=paper, time_limit=5, order_search=False)
    assert off.valid and "order_search" not in off.checks


def test_a_full_model_that_stops_with_a_plan_dearer_than_its_start_returns_the_start():
    """SCIP at its limit with a worse plan than the MIP start it was given (nine boxes of task 2 did):
    the start is the answer, validated, with SCIP's bound and a message saying so."""
    from solve.scip_run import Run
    from solve.solver import _answer

    problem = letter_task("i2", paper_boxes(2), LETTER_I)
    paper = solve(letter_task("i2", paper_boxes(2), LETTER_I, fixed_slots=True), order="fixed")
    task, comp, start, T = _setup(problem, paper)
    cost = start_cost(task, start)
    for status, objective in (("time_limit", cost * 1.1), ("time_limit", None), ("feasible", cost * 1.1)):
        run = Run(None, status, objective, cost * 0.5, 1.0, 0.0, {})
        plan = _answer(task, problem.ir, Options(), start, run, T, "test", {}, 0.0)
        assert plan.valid and plan.objective == pytest.approx(cost) and plan.bound == pytest.approx(cost * 0.5)
        assert plan.status == status and "the start plan is returned" in plan.message
        assert ("dearer than its start" in plan.message) == (objective is not None)
