"""The local search over object orders (solve/policy/order_search.py): moves, renaming, and what it finds."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from gtpmip.examples.warehouse.tasks import LETTER_I, letter_task, paper_boxes, paper_task
from gtpmip.hfg.ground import ground
from gtpmip.solve import solve
from gtpmip.solve.model.compress import analyse, expand, length, start_cost, steps_cost
from gtpmip.solve.model.skeleton import symbolically_valid
from gtpmip.solve.options import Options
from gtpmip.solve.plan.plan import build_plan
from gtpmip.solve.plan.validate import validate
from gtpmip.solve.policy.context import solve_context
from gtpmip.solve.policy.free_order import sequence_model
from gtpmip.solve.policy.order_search import (
    SearchLimits,
    Sequence,
    _kept_outside,
    _moves,
    _objects,
    _Renamer,
    search_orders,
    sequence_of,
)
from gtpmip.solve.policy.starts import read_start


def _setup(problem, paper):
    """The grounded task, its compression, the paper plan as a start and its horizon."""
    task = ground(problem.ir)
    comp, _ = analyse(task)
    start, T = read_start(task, comp, paper)
    return task, comp, start, T


def _model(task, comp, T):
    """The model of one sequence at horizon T (:func:`sequence_model`), as the search asks for it."""
    ctx = solve_context(task.problem, task, Options(), comp=comp)
    return lambda along, until: sequence_model(ctx, T, along, until)


def _limits(stopped=lambda: False, deadline=None, floor=None):
    """The search's limits: no deadline (or ``deadline``), 60 s for a free-choice model."""
    return SearchLimits(lambda: deadline, stopped, 60.0, floor)


def _valid(problem, task, found, T) -> bool:
    """The found solution fits the horizon and its plan validates against the problem alone."""
    x, steps = expand(task, found[0][0], found[1])
    plan = build_plan(task, x, steps, status="feasible", objective=steps_cost(task, x, steps))
    return length(found[1]) <= T and validate(problem.ir, plan).valid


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
    brute = min(start_cost(task, model(Sequence(_order_ids(task, comp, o)), None))
                for o in itertools.permutations(["b1", "b2", "b3"]))
    found, record = search_orders(task, comp, start, model, lambda s: start_cost(task, s), _limits(), None)
    assert start_cost(task, found) <= brute * (1 + 1e-5)
    assert record.cost == pytest.approx(start_cost(task, found))
    assert record.start_cost == pytest.approx(start_cost(task, start))
    assert record.moves_tried >= 5 and record.free_choice_solves >= 1 and record.own_sequence
    assert _valid(problem, task, found, T)


def test_the_order_bound_skips_moves_it_proves_dearer_and_the_search_still_reaches_the_best(three_i):
    """With the order bound as the sequences' floor, moves into orders it bounds at the current cost or
    above are not solved; the search still ends at the brute force's cost (above), in fewer models."""
    from gtpmip.solve.bounds.order_bound import order_bound

    problem, task, comp, start, T = three_i
    model = _model(task, comp, T)
    orders = list(itertools.permutations(["b1", "b2", "b3"]))
    costs = {o: start_cost(task, model(Sequence(_order_ids(task, comp, o)), None)) for o in orders}
    brute = min(costs.values())
    bound = order_bound(task, comp)
    for o in orders:  # each order's floor is below its own optimum
        assert 0 < bound.floor_of(_order_ids(task, comp, o), T) <= costs[o] * (1 + 1e-6)
    found, record = search_orders(task, comp, start, model, lambda s: start_cost(task, s),
                                  _limits(floor=lambda actions: bound.floor_of(actions, T)), None)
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

    def model(along, until):
        got = inner(along, until)
        seen.append((along.start is None, along.below, got))
        return got

    found, _ = search_orders(task, comp, start, model, lambda s: start_cost(task, s), _limits(), None)
    moves = [(below, got) for is_move, below, got in seen if is_move]
    assert moves and all(below is not None and (got is None or start_cost(task, got) < below) for below, got in moves)
    assert all(below is None for is_move, below, _ in seen if not is_move)
    own = inner(Sequence(sequence_of(comp, found), around=found), None)
    cost = start_cost(task, own)
    assert inner(Sequence(sequence_of(comp, found), around=found, below=cost * (1 - 1e-4)), None) is None
    assert start_cost(task, inner(Sequence(sequence_of(comp, found), around=found, below=cost * (1 + 1e-4)),
                                  None)) == pytest.approx(cost, rel=1e-5)


def test_a_windowed_move_solves_only_the_stretch_its_objects_touch(three_i):
    """Swapping the last two boxes of the optimum of its own sequence: the windowed move keeps the
    plan before the stretch (up to the motion before the second box's pick) exactly, and after it the renamed
    plan's states but the swapped boxes' own; its plan is valid and never cheaper than the whole
    sequence's model with its disjunctions free (a restriction of it).  Windowed around one box
    with nothing renamed, it finds the plan it keeps again."""
    problem, task, comp, start, T = three_i
    model = _model(task, comp, T)
    best = model(Sequence(sequence_of(comp, start), around=start, start=start), None)
    rename = _Renamer(task)
    order = _objects(task, comp, best)
    pi = {order[1]: order[2], order[2]: order[1]}
    moved = rename(best, pi)
    kept, window = _kept_outside(task, comp, best, moved, set(pi))
    i, j, columns = window
    runs = sorted(best[1], key=lambda r: r[0])
    assert [task.actions[runs[r][1]].name for r in (i, i + 2)] == [f"place({order[0]})", f"pick({order[1]})"]
    assert j == len(runs) and np.array_equal(kept[0][:i + 2], best[0][:i + 2])
    names = task.state_names
    assert sorted(names[c] for c in columns) == sorted(f"pose({b})[{k}]" for b in order[1:] for k in (0, 1))
    got = model(Sequence(sequence_of(comp, moved), around=kept, window=window), None)
    whole = model(Sequence(sequence_of(comp, moved)), None)
    assert got is not None and _valid(problem, task, got, T)
    assert start_cost(task, got) >= start_cost(task, whole) * (1 - 1e-6)
    assert np.allclose(got[0][:i + 2], best[0][:i + 2], atol=1e-6)  # the plan before the stretch is kept
    rest = [c for c in range(len(names)) if c not in columns]
    assert np.allclose(got[0][j:, rest], moved[0][j:, rest], atol=1e-6)
    for b in order:
        kept, window = _kept_outside(task, comp, best, best, {b})
        again = model(Sequence(sequence_of(comp, best), around=kept, window=window), None)
        assert start_cost(task, again) == pytest.approx(start_cost(task, best), rel=1e-4)


def test_from_window_from_objects_on_each_move_is_windowed_and_nearer_moves_come_first(three_i, monkeypatch):
    """With ``WINDOW_FROM`` at three boxes, every move's model gets a window, swaps of neighbours in
    the order come before the others, and the search still returns a valid plan no dearer than its
    start (each windowed plan is a plan of the whole sequence)."""
    from gtpmip.solve.policy import order_search

    problem, task, comp, start, T = three_i
    monkeypatch.setattr(order_search, "WINDOW_FROM", 3)
    inner = _model(task, comp, T)
    seen = []

    def model(along, until):
        around = along.around
        seen.append((along.start is None, along.window, _objects(task, comp, around) if around is not None else None))
        return inner(along, until)

    found, record = search_orders(task, comp, start, model, lambda s: start_cost(task, s), _limits(), None)
    moves = [(window, objects) for is_move, window, objects in seen if is_move]
    assert record.windowed and moves and all(window is not None for window, _ in moves)
    assert all(window is None for is_move, window, _ in seen if not is_move)
    assert start_cost(task, found) <= start_cost(task, start) * (1 + 1e-9) and _valid(problem, task, found, T)
    changed = [k for k, (a, b) in enumerate(zip(_objects(task, comp, start), moves[0][1])) if a != b]
    assert len(changed) == 2 and changed[1] - changed[0] == 1  # the first move swaps two neighbours


def test_a_windowed_move_that_did_not_improve_is_not_solved_again_on_the_same_stretch(three_i, monkeypatch):
    """Windowed moves (``WINDOW_FROM`` at three boxes) on a stand-in model whose second and fifth move
    "improve" the plan by changing its first run alone: after the second, the swap of the last two
    boxes (whose stretch starts at the first box's place) fails; after the fifth it is not solved
    again, as its stretch is unchanged, while every move whose stretch holds the first run is."""
    from gtpmip.solve.policy import order_search

    _, task, comp, start, T = three_i
    monkeypatch.setattr(order_search, "WINDOW_FROM", 3)
    costs = {id(start): 100.0}
    solved = []

    def model(along, until):
        if along.window is None:
            return None  # the own sequence's and the free choices' models find nothing cheaper
        solved.append(tuple(along.actions))
        if len(solved) not in (2, 5):
            return None
        states, runs = current[0]
        runs = sorted(runs, key=lambda r: r[0])
        level, a, U, k = runs[0]
        better = (states, [(level, a, U + 0.01, k), *runs[1:]])
        costs[id(better)] = costs[id(current[0])] - 1.0
        current[0] = better
        return better

    current = [start]
    found, record = search_orders(task, comp, start, model, lambda s: costs[id(s)], _limits(), None)
    order = _objects(task, comp, start)
    last_two = tuple(_order_ids(task, comp, [order[0], order[2], order[1]]))
    assert record.windowed and record.improvements == 2 and costs[id(found)] == 98.0
    assert record.moves_known == 1 and solved.index(last_two) == 1 and solved.count(last_two) == 2
    assert len(solved) == 2 + 3 + 4  # three passes over the five moves: two cut short by their improvement, the last less one


def test_a_windowed_search_gets_the_larger_share_of_the_time_left(three_i, monkeypatch):
    """The search's deadline is ``Budget.ORDER`` of the time left, and ``Budget.WINDOWED_ORDER`` where
    its moves are windowed (the models after it gave 19 and 30 boxes no plan and no bound)."""
    import time

    from gtpmip.solve.backend.scip_run import Incumbent
    from gtpmip.solve.policy import free_order, order_search
    from gtpmip.solve.policy.context import Budget

    _, task, comp, start, T = three_i
    got = {}

    def search(task, comp, starts, solve_sequence, cost, limits):
        got["share"] = (limits.deadline_of() - time.perf_counter()) / (deadline - time.perf_counter())
        return starts[0], order_search.SearchRecord(1.0, 1.0)

    monkeypatch.setattr(free_order, "search_from_each", search)
    ctx = solve_context(task.problem, task, Options(), comp=comp)
    for window_from, share in ((4, ctx.budget.ORDER), (3, ctx.budget.WINDOWED_ORDER)):
        monkeypatch.setattr(order_search, "WINDOW_FROM", window_from)
        deadline = time.perf_counter() + 1000.0
        ctx.budget = Budget(deadline)
        free_order._order_searched(ctx, T, start, Incumbent(start_cost(task, start), ctx.stop), None)
        assert got.pop("share") == pytest.approx(share, abs=1e-3)
    assert Budget.WINDOWED_ORDER > Budget.ORDER


def test_the_search_goes_on_from_each_start_while_time_is_left_and_keeps_the_cheapest(monkeypatch):
    """Two starts: the second search runs where the first ends before its deadline, the cheaper
    plan of the two comes back with its own record and the other's in ``others``; where the first
    search ends at its deadline the second is not run."""
    from gtpmip.solve.policy import order_search

    ends = {"a": 120.0, "b": 110.0, "c": 130.0}
    ran = []

    def search(task, comp, start, *args):
        ran.append(start)
        return start + "'", order_search.SearchRecord(ends[start] + 10, ends[start])

    monkeypatch.setattr(order_search, "search_orders", search)
    for starts, kept, other in ((["a", "b"], "b'", 120.0), (["a", "c"], "a'", 130.0)):
        ran.clear()
        found, record = order_search.search_from_each(None, None, starts, None, len, _limits())
        assert ran == starts and found == kept and [r["cost"] for r in record.others] == [other]
    ran.clear()
    found, record = order_search.search_from_each(None, None, ["a", "b"], None, len, _limits(deadline=0.0))
    assert ran == ["a"] and found == "a'" and record.others == []


def test_a_free_solve_from_a_plan_searches_from_it_and_from_the_re_timed_cheapest_next_plan():
    """Three boxes of the I from paper mode's plan: the re-timed cheapest-next plan is the cheaper
    start, its search ends at a local optimum well before its share of 60 s, so the search goes on
    from paper mode's plan; both are recorded and the answer is no dearer than either."""
    paper = solve(letter_task("i3", paper_boxes(3), LETTER_I, fixed_slots=True), order="fixed")
    plan = solve(letter_task("i3", paper_boxes(3), LETTER_I), start=paper, time_limit=60)
    record = plan.checks["order_search"]
    searches = [record, *record["others"]]
    assert plan.valid and len(searches) == 2
    retimed, given = sorted(r["start_cost"] for r in searches)
    assert retimed < paper.objective and given == pytest.approx(paper.objective, rel=1e-6)
    assert plan.objective <= min(r["cost"] for r in searches) * (1 + 1e-6)


def test_a_stopped_search_returns_its_start_untouched(three_i):
    _, task, comp, start, T = three_i
    found, record = search_orders(task, comp, start, _model(task, comp, T), lambda s: start_cost(task, s),
                                  _limits(stopped=lambda: True), None)
    assert found is start and record.moves_tried == 0 and record.cost == record.start_cost
    assert not record.own_sequence  # so the solver re-optimises the start's own sequence itself


def test_free_order_solve_records_the_search_and_can_turn_it_off():
    """Four boxes of task 2 from paper mode's plan: one search starts from it (the other, if it ran,
    from the re-timed cheapest-next plan), the searched start is cheaper than paper mode's plan,
    the plan is valid, and ``order_search=False`` leaves the record out."""
    paper = solve(paper_task(2, boxes=4, fixed_slots=True), order="fixed")
    on = solve(paper_task(2, boxes=4), start=paper, time_limit=20)
    record = on.checks["order_search"]
    from_paper = [r for r in (record, *record["others"]) if r["start_cost"] == pytest.approx(paper.objective, rel=1e-6)]
    assert on.valid and len(from_paper) == 1 and record["cost"] < paper.objective
    assert on.objective <= record["cost"] * (1 + 1e-6) and sorted(record["order"]) == ["b1", "b2", "b3", "b4"]
    off = solve(paper_task(2, boxes=4), start=paper, time_limit=5, order_search=False)
    assert off.valid and "order_search" not in off.checks


def test_a_full_model_that_stops_with_a_plan_dearer_than_its_start_returns_the_start():
    """SCIP at its limit with a worse plan than the MIP start it was given (nine boxes of task 2 did):
    the start is the answer, validated, with SCIP's bound and a message saying so."""
    from gtpmip.solve.policy.answer import model_or_start
    from gtpmip.solve.policy.models import Run
    from gtpmip.solve.status import Status

    problem = letter_task("i2", paper_boxes(2), LETTER_I)
    paper = solve(letter_task("i2", paper_boxes(2), LETTER_I, fixed_slots=True), order="fixed")
    task, comp, start, T = _setup(problem, paper)
    cost = start_cost(task, start)
    ctx = solve_context(problem.ir, task, Options(), comp=comp)
    for status, objective in ((Status.TIME_LIMIT, cost * 1.1), (Status.TIME_LIMIT, None),
                              (Status.FEASIBLE, cost * 1.1)):
        run = Run(None, status, objective, cost * 0.5, 1.0, 0.0, {})
        plan = model_or_start(ctx, start, run, T, "test")
        assert plan.valid and plan.objective == pytest.approx(cost) and plan.bound == pytest.approx(cost * 0.5)
        assert plan.status == status and "the start plan is returned" in plan.message
        assert ("dearer than its start" in plan.message) == (objective is not None)
