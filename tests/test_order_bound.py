"""The bound over orders with the objects kept apart (solve/bounds/order_bound.py): the search is exact on its
relaxation, the relaxation is below every order's optimum and the brute force, and it refuses tasks
where its argument does not hold."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from gtpmip.dsl import any_of, delta, sum_squares
from gtpmip.examples.warehouse.domain import REACH, warehouse
from gtpmip.examples.warehouse.tasks import LETTER_I, letter_task, paper_boxes, paper_task, segment
from gtpmip.hfg.ground import ground
from gtpmip.solve import solve
from gtpmip.solve.bounds import order_bound as ob
from gtpmip.solve.bounds.chains import SLACK, least_cost
from gtpmip.solve.bounds.order_bound import (
    OrderBound,
    Transitions,
    _apart,
    _child_bounds,
    _leaving,
    _moved,
    _node_bound,
    _Search,
    _searched,
    order_bound,
    transitions,
)
from gtpmip.solve.bounds.path_bound import path_bound
from gtpmip.solve.model.compress import analyse, start_cost
from gtpmip.solve.model.skeleton import schema_skeletons
from gtpmip.solve.options import Options
from gtpmip.solve.policy import models
from gtpmip.solve.policy.context import solve_context
from gtpmip.solve.policy.free_order import sequence_model
from gtpmip.solve.policy.models import ModelSpec
from gtpmip.solve.policy.order_search import Sequence
from gtpmip.solve.policy.starts import read_start

from .brute import brute_force
from .generators import random_hybrid

# the first seeds with two boxes apart, compressed motion and a plan (seed 34 has none)
TWO_BOX_SEEDS = [9, 22, 30, 42, 45]


def _random_costs(rng, n: int, cells: int):
    W = rng.uniform(1.0, 10.0, size=(n, n + 1, cells))
    W[rng.random(W.shape) < 0.2] = math.inf  # impossible transitions
    W[np.arange(n), np.arange(n)] = math.inf
    return rng.uniform(0.0, 5.0, size=n), W


@pytest.mark.parametrize("seed", range(6))
def test_best_first_search_finds_the_least_order_and_bounds_never_drop_below_a_parent(seed):
    """Random transition costs: the search's answer is the least over all orders of the complete
    order's bound (brute force over the permutations), for each number of shared cells; a child's
    bound is never below its parent's (what makes the first complete order the least)."""
    rng = np.random.default_rng(seed)
    n, cells = int(rng.integers(3, 6)), int(rng.integers(4, 9))
    first, W = _random_costs(rng, n, cells)
    searches = _searched(Transitions(list(range(n)), first, W), None, None, None)
    for free, search in enumerate(searches):
        brute = min(_node_bound(first, W, order, free) for order in itertools.permutations(range(n)))
        least = search.bound
        assert search.complete and least == pytest.approx(brute, rel=1e-12) if math.isfinite(brute) else least == brute
        partial, bounds = _Search(first, W, free), []  # stopped anywhere, a search's bound is below the least
        while partial.open:
            bounds.append(partial.bound)
            partial.expand(int(rng.integers(1, 4)))
        assert all(b <= least + 1e-12 for b in bounds) and bounds == sorted(bounds)
        for order in itertools.permutations(range(n)):
            for k in range(1, n):
                assert _node_bound(first, W, order[:k + 1], free) >= _node_bound(first, W, order[:k], free) - 1e-9


def _bound_by_definition(first, W, prefix, free) -> float:
    """A prefix's bound as the module's docstring defines it, row by row: the reference for the rows
    the search builds for all children at once."""
    n, cells = len(first), W.shape[2]
    rest = [j for j in range(n) if j not in prefix]
    known = [W[a, b] for a, b in zip(prefix, prefix[1:])]

    def assigned(rows):  # brute force over the cells, distinct but for `free` rows
        best = math.inf
        for cols in itertools.product(range(cells), repeat=len(rows)):
            shared = len(cols) - len(set(cols))
            if shared <= free:
                best = min(best, sum(r[c] for r, c in zip(rows, cols)))
        return best
    if not rest:
        return first[prefix[0]] + assigned(known + [W[prefix[-1], n]])
    out = [W[prefix[-1], rest].min(axis=0)] + [W[a, [j for j in rest if j != a] + [n]].min(axis=0) for a in rest]
    into = [W[[i for i in [prefix[-1]] + rest if i != b], b].min(axis=0) for b in rest] + [W[rest, n].min(axis=0)]
    return first[prefix[0]] + max(assigned(known + out), assigned(known + into))


@pytest.mark.parametrize("seed", range(3))
def test_a_node_s_children_built_together_have_each_its_own_bound(seed):
    """Random transition costs, with impossible ones: the bounds of a node's children, built
    together and with the rows left over shared between searches, are each child's bound by the
    definition (a brute force over the cells for the assignments)."""
    rng = np.random.default_rng(200 + seed)
    n, cells = 4, 3 + seed
    first, W = _random_costs(rng, n, cells)
    tails: dict = {}
    for free in range(3):
        for k in range(n):
            for prefix in itertools.permutations(range(n), k):
                built = _child_bounds(first, W, prefix, free, tails=tails)
                assert [j for j, _ in built] == [j for j in range(n) if j not in prefix]
                for j, b in built:
                    want = _bound_by_definition(first, W, prefix + (j,), free)
                    assert b == pytest.approx(want, rel=1e-12) if math.isfinite(want) else b == want
    assert len(tails) == 2 ** n - n - 1  # one per set of two or more landmarks left


@pytest.mark.parametrize("seed", range(4))
def test_the_first_orders_left_are_those_whose_bound_is_below_the_cost(seed, monkeypatch):
    """Random transition costs: the orders a model is restricted to are exactly those whose own bound
    (the complete order's, over the moving steps left) is below the cost, as landmark actions; none
    where no order is cut, or more are left than a model may take."""
    rng = np.random.default_rng(100 + seed)
    n, cells = 4, 6
    first, W = _random_costs(rng, n, cells)
    group = [10 + 3 * i for i in range(n)]  # ground actions, not indices
    found = OrderBound([0.0] * (n + 1), n, cells, 0, True, 0.0, Transitions(group, first, W))
    T = 30
    for L in (2 * n, 2 * n + 2):
        bounds = {o: (1 - SLACK) * _node_bound(first, W, o, (L - 2 * n) // 2) ** 2 / (T - L)
                  for o in itertools.permutations(range(n))}
        for cost in sorted(set(bounds.values()))[::5] + [math.inf]:
            below = {tuple(group[i] for i in o) for o, b in bounds.items() if b < cost}
            got = found.first_orders(L, T, cost)
            assert got is None if len(below) == len(bounds) else set(got) == below and len(got) == len(below)
    assert found.first_orders(2 * n - 1, T, 1e9) == []  # no plan takes fewer than 2n non-motion actions
    fourth = sorted(bounds.values())[3]  # three orders are below it (at L = 2n + 2)
    assert len(found.first_orders(2 * n + 2, T, fourth)) == 3
    monkeypatch.setattr(ob, "MAX_FIRST_ORDERS", 2)
    assert found.first_orders(2 * n + 2, T, fourth) is None


@pytest.mark.parametrize("seed", [22, 42])
def test_a_model_over_one_order_takes_its_landmarks_first_in_that_order(seed):
    """Two boxes with a separation: the schema skeleton's model restricted to each order of first
    picks has a plan that takes them in that order, and the cheaper of the two is the optimum of the
    model over both."""
    problem = random_hybrid(seed)
    T = solve(problem, max_levels=8, backend="numpy").horizon
    task = ground(problem.ir)
    comp, _ = analyse(task)
    group = transitions(task, comp).group
    sk = min(schema_skeletons(task, comp, "free", T).items())[1]
    ctx = solve_context(problem.ir, task, Options(), comp=comp)
    graph = ctx.compressed_graph(T)

    def model(orders):
        run = models.run(ctx, ModelSpec(task, graph, T, "problem", comp, len(sk.levels), sk.levels,
                                        first_orders=orders), None)
        assert run.status == "optimal"
        _, steps = run.enc.read()
        return run.objective, tuple(sorted(group, key=lambda a: min(t for t, b, _ in steps if b == a)))
    each = [model([order]) for order in itertools.permutations(group)]
    assert [taken for _, taken in each] == list(itertools.permutations(group))
    both, _ = model(None)
    assert min(cost for cost, _ in each) == pytest.approx(both, rel=1e-6)


def test_a_cell_holds_one_object_but_two_neighbours_need_not_be_apart():
    """Fewer cells than objects: no order places them (inf); sharing lets them all in."""
    first = np.zeros(3)
    W = np.ones((3, 4, 2))
    W[np.arange(3), np.arange(3)] = math.inf
    none, shared = _searched(Transitions([0, 1, 2], first, W), None, None, None)[:2]
    assert none.bound == math.inf and shared.bound == pytest.approx(3.0) and none.complete and shared.complete


def test_under_a_deadline_the_turns_go_to_the_search_that_holds_the_bound_down(monkeypatch):
    """Each turn goes to the search whose term (the larger of the path bound's at its L and its own
    cost) is least: where the path bound already lies above every term of r = 0, its search waits,
    though it is the first and the least in length."""
    rng = np.random.default_rng(3)
    n, T = 5, 40
    first, W = _random_costs(rng, n, 8)
    clock = itertools.count()
    monkeypatch.setattr(ob.time, "perf_counter", lambda: float(next(clock)))
    searches = _searched(Transitions(list(range(n)), first, W), 2.0, T, lambda L: 1e6 if L == 2 * n else 0.0)
    assert searches[0].nodes == n  # never expanded
    assert sum(s.nodes > n for s in searches[1:]) >= 1
    assert _searched(Transitions(list(range(n)), first, W), math.inf, T, lambda L: 0.0)[0].complete


@pytest.mark.parametrize("seed", TWO_BOX_SEEDS)
def test_order_bound_is_below_the_brute_force_optimum(seed):
    """Random two-box pick-and-place problems with a separation, at their smallest horizon: where the
    argument holds, the floor with the order bound is below the optimum over all plans."""
    problem = random_hybrid(seed)
    T = solve(problem, max_levels=8, backend="numpy").horizon
    task = ground(problem.ir)
    comp, _ = analyse(task)
    assert task.separations and comp is not None
    found = order_bound(task, comp)
    assert found is not None and found.objects == 2
    least = min(found.floor_at(L, T) for L in range(T + 1))  # pick and place leave the robot where it is
    best = brute_force(task, T).objective
    assert best is not None and 0.0 < least <= best * (1 + 1e-9), (found, best)
    floor = path_bound(task, comp, T)
    if floor is not None:
        floor.orders = found
        assert floor.floor <= best * (1 + 1e-9)


@pytest.fixture(scope="module")
def three_i():
    problem = letter_task("i3", paper_boxes(3), LETTER_I)
    paper = solve(letter_task("i3", paper_boxes(3), LETTER_I, fixed_slots=True), order="fixed")
    task = ground(problem.ir)
    comp, _ = analyse(task)
    start, T = read_start(task, comp, paper)
    return task, comp, start, T


def test_each_order_of_three_boxes_costs_at_least_its_bound(three_i):
    """Brute force by orders: each of the 6 orders' model (its disjunctions free, solved to optimality)
    costs at least the order's own bound over ``T - 6`` moving steps, and the least over them at
    least the order bound at 6 non-motion actions."""
    task, comp, _, T = three_i
    found = transitions(task, comp)
    names = [task.actions[a].name for a in found.group]
    assert names == ["pick(b1)", "pick(b2)", "pick(b3)"]
    ids = {a.name: a.index for a in task.actions}
    ctx = solve_context(task.problem, task, Options(), comp=comp)
    costs = []
    for order in itertools.permutations(range(3)):
        seq = [ids[f"{s}(b{i + 1})"] for i in order for s in ("pick", "place")]
        plan = sequence_model(ctx, T, Sequence(seq), None)
        costs.append(start_cost(task, plan))
        assert (1 - SLACK) * found.least_over(list(order)) ** 2 / (T - 6) <= costs[-1] * (1 + 1e-6)
    assert order_bound(task, comp).floor_at(6, T) <= min(costs) * (1 + 1e-6)


@pytest.mark.parametrize("seed", range(6))
def test_the_legs_apart_are_below_every_order_and_every_choice_of_distinct_cells(seed):
    """Random legs: :func:`_apart` is below the least, over every order and every injective choice of
    first placements, of the start's leg, each landmark's leg out to its cell and the next one's leg
    in from it, and the leg home (brute force); sharing cells never raises it."""
    rng = np.random.default_rng(200 + seed)
    n, cells = int(rng.integers(3, 5)), int(rng.integers(4, 7))
    out, into = rng.uniform(1.0, 10.0, size=(n, cells)), rng.uniform(1.0, 10.0, size=(n, cells))
    out[rng.random(out.shape) < 0.15] = math.inf
    first, home = rng.uniform(0.0, 5.0, size=n), float(rng.uniform(0.0, 3.0))
    legs = Transitions(list(range(n)), first, None, out, into, home)
    brute = min(first[order[0]] + sum(out[i, c] for i, c in zip(order, placed))
                + sum(into[j, c] for j, c in zip(order[1:], placed)) + home
                for order in itertools.permutations(range(n)) for placed in itertools.permutations(range(cells), n))
    apart = [_apart(legs, r) for r in range(n + 1)]
    assert apart[0] <= brute * (1 + 1e-12) and apart[0] > first.min() + home
    assert all(b <= a + 1e-12 for a, b in zip(apart, apart[1:]))
    assert _apart(Transitions(list(range(n)), first, None), 0) == 0.0  # no legs: no bound


@pytest.mark.parametrize("seed", range(4))
def test_a_re_handled_object_s_legs_out_are_the_least_over_its_cells_in_turn(seed):
    """Random legs out and hops between cells: :func:`_moved` gives, for each object and final cell,
    the least over every sequence of cells (brute force, up to ``m`` of them) of the leg out to the
    first and each hop priced ``p`` more; the objects of one kind share the hops."""
    rng = np.random.default_rng(300 + seed)
    n, m, price = 3, 4, float(rng.uniform(0.1, 2.0))
    out, hop = rng.uniform(1.0, 10.0, size=(n, m)), rng.uniform(0.0, 6.0, size=(m, m))
    hop[rng.random(hop.shape) < 0.3] = math.inf
    got_price, M = _moved(out, [([0, 2], hop), ([1], hop.T)], price)
    assert got_price == price
    for i, H in ((0, hop), (1, hop.T), (2, hop)):
        for f in range(m):
            best = min(out[i, cs[0]] + sum(H[a, b] + price for a, b in zip(cs, cs[1:]))
                       for h in range(1, m + 1) for cs in itertools.product(range(m), repeat=h) if cs[-1] == f)
            assert M[i, f] == pytest.approx(best, rel=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_the_legs_out_with_re_handles_are_below_every_choice_of_cells_in_turn(seed):
    """Random legs out and cheap hops: for up to two re-handles in all, :func:`_leaving` is below the
    least, over each object's cells in turn (its first placement, then one per re-handle; final cells
    distinct), of the leg out to the first and the hops (brute force), and it falls as re-handles
    are allowed, where hops are cheaper than the detours they save."""
    rng = np.random.default_rng(400 + seed)
    n, m = 3, 4
    out, hop = rng.uniform(1.0, 10.0, size=(n, m)), rng.uniform(0.0, 1.0, size=(m, m))
    out[:, 0] = 0.5  # every object's nearest cell is the same one: without re-handles two must go further
    moved = tuple(_moved(out, [([0, 1, 2], hop)], price) for price in ob.HOP_PRICES)
    legs = Transitions(list(range(n)), np.zeros(n), None, out, np.zeros((n, m)), 0.0, moved)
    paths = [(cs, out[i, cs[0]] + sum(hop[a, b] for a, b in zip(cs, cs[1:])))
             for i in range(n) for h in range(1, 4) for cs in itertools.product(range(m), repeat=h)]
    each = [[(cs, c) for cs, c in paths[i * len(paths) // n:(i + 1) * len(paths) // n]] for i in range(n)]
    for r in range(3):
        brute = min(sum(c for _, c in choice) for choice in itertools.product(*each)
                    if sum(len(cs) - 1 for cs, _ in choice) <= r and len({cs[-1] for cs, _ in choice}) == n)
        assert _leaving(legs, r) <= brute * (1 + 1e-12)
    assert _leaving(legs, 2) < _leaving(legs, 0)


def test_plans_that_handle_a_box_twice_cost_at_least_the_legs_apart(three_i):
    """Three boxes on the letter I, every order of first picks with one box picked and set down again
    at any later point (36 sequences; the 17 with a plan of the horizon solved to optimality): each
    costs at least the legs apart with one re-handle over the ``T - 8`` moving steps, and its order's
    own bound; after the three, two more re-handles (one box twice, or two boxes; at horizon T + 10,
    where they fit) cost at least the legs apart with two over the moving steps left."""
    task, comp, _, T = three_i
    found = transitions(task, comp)
    assert found.out is None and found.unpriced is not None  # priced only when a search does not end
    found.price_legs(None)
    assert found.out is not None
    ids = {a.name: a.index for a in task.actions}
    ctx = solve_context(task.problem, task, Options(), comp=comp)
    floor = least_cost(_apart(found, 1), T - 8)
    costs = []
    for order in itertools.permutations(range(3)):
        names = [f"{s}(b{i + 1})" for i in order for s in ("pick", "place")]
        for k, i in enumerate(order):
            for gap in range(k + 1, 4):  # again after the first placement of the box in position ``gap - 1``
                seq = names[:2 * gap] + [f"pick(b{i + 1})", f"place(b{i + 1})"] + names[2 * gap:]
                plan = sequence_model(ctx, T, Sequence([ids[x] for x in seq]), None)
                if plan is None:  # no plan of the horizon takes this sequence
                    continue
                cost = start_cost(task, plan)
                costs.append(cost)
                assert floor <= cost * (1 + 1e-6)
                assert least_cost(found.least_over(list(order), 1), T - 8) <= cost * (1 + 1e-6)
    assert len(costs) >= 15, costs
    longer = T + 10  # (no such plan fits T)
    twice = least_cost(_apart(found, 2), longer - 10)  # one box re-handled twice, or two boxes once each
    costs = []
    for first, second in itertools.product(range(3), repeat=2):
        names = [f"{s}(b{i + 1})" for i in range(3) for s in ("pick", "place")]
        again = [f"{s}(b{j + 1})" for j in (first, second) for s in ("pick", "place")]
        plan = sequence_model(ctx, longer, Sequence([ids[x] for x in names + again]), None)
        if plan is not None:
            costs.append(start_cost(task, plan))
            assert twice <= costs[-1] * (1 + 1e-6)
    assert len(costs) == 9, costs


def test_the_legs_apart_are_priced_only_where_a_search_does_not_end(three_i, monkeypatch):
    """Three boxes on the I: the searches end, so the legs are not priced; made to stop first (no
    trial nodes), the searches price them, once, and go on to the same lengths (the searches are
    above them: 43.85 against 40.10 at r = 0 on three boxes of task 2, for instance)."""
    task, comp, _, T = three_i
    ended = order_bound(task, comp, None, T)
    assert ended.complete and ended.costs.out is None and ended.costs.apart(0) == 0.0
    calls = []
    legs = ob._legs
    monkeypatch.setattr(ob, "_legs", lambda *a: calls.append(1) or legs(*a))
    monkeypatch.setattr(ob, "TRIAL_NODES", 0)
    priced = order_bound(task, comp, None, T)
    assert calls == [1] and priced.complete and priced.costs.out is not None
    assert 0.0 < priced.costs.apart(0) < priced.lengths[0]
    assert priced.lengths == pytest.approx(ended.lengths, rel=1e-12)


def test_under_a_deadline_the_legs_are_priced_within_the_trial_s_share_of_it(monkeypatch):
    """Searches that cannot end by the deadline: the trial stops at its share of the time, not at its
    nodes, so the legs are priced before the deadline (asked with it) and count in the turns after."""
    rng = np.random.default_rng(5)
    n, cells, T = 7, 9, 40
    first, W = _random_costs(rng, n, cells)
    out, into = rng.uniform(20.0, 30.0, size=(n, cells)), rng.uniform(20.0, 30.0, size=(n, cells))
    asked = []
    found = Transitions(list(range(n)), first, W, unpriced=lambda deadline: asked.append(deadline) or
                        (out, into, 1.0, ()))
    clock = itertools.count()
    monkeypatch.setattr(ob.time, "perf_counter", lambda: float(next(clock)))
    searches = _searched(found, 12.0, T, None)
    assert asked == [12.0] and found.unpriced is None and found.apart(0) > 0.0
    assert sum(s.nodes for s in searches) < ob.TRIAL_NODES  # (they end soon after, given the time)
    assert found.apart(0) > max(s.bound for s in searches)  # the legs hold the bound here


def test_past_the_search_s_objects_the_legs_apart_still_bound_nineteen_boxes():
    """Nineteen boxes of task 2 (past ``MAX_OBJECTS`` and the exact walk's budget): no search, the
    lengths are the legs apart's, a quarter above the path bound's length (230.8 against 184.9), and
    the floor over every number of non-motion actions rises from 169.9 to 214.3; no order is left out
    of a model."""
    task = ground(paper_task(2, boxes=19).ir)
    comp, _ = analyse(task)
    T = 239
    floor = path_bound(task, comp, T)
    assert 169.0 < floor.floor < 171.0
    found = order_bound(task, comp)
    assert found.objects == 19 and found.nodes == 0 and not found.complete and found.costs.W is None
    assert found.lengths[0] > 1.2 * floor.length
    assert all(a >= b - 1e-9 for a, b in zip(found.lengths, found.lengths[1:]))
    assert found.first_orders(40, T, 1e9) is None
    floor.orders = found
    assert 213.0 < floor.floor < 216.0


def test_the_bound_keeps_the_boxes_apart_and_grows_past_the_path_bound():
    """Six boxes of task 2 at horizon 70: the path bound is 95.5; keeping the boxes in distinct cells
    raises the least over every number of non-motion actions to above 105 (the best plan known costs
    111.66).  At most r boxes re-handled, the lengths never grow with r; with every box free of the
    others, the bound is the order's path alone, still above the path bound's length."""
    task = ground(paper_task(2, boxes=6).ir)
    comp, _ = analyse(task)
    floor = path_bound(task, comp, 70)
    assert 95.0 < floor.floor < 96.0
    found = order_bound(task, comp)
    assert found.objects == 6 and found.complete
    assert all(a >= b - 1e-9 for a, b in zip(found.lengths, found.lengths[1:]))
    assert found.lengths[-1] >= floor.length * (1 - 1e-6)
    assert found.floor_at(11, 70) == math.inf  # no plan takes fewer than 12 non-motion actions
    floor.orders = found
    assert 105.0 < floor.floor < 111.66 and floor.name == "path and order bounds"
    assert floor.floor_with(20) >= floor.floor and floor.floor_with(22) >= 111.66


def _variant(extra):
    """Two boxes onto the letter I with one more action (``extra(warehouse)``)."""
    wh = warehouse()
    extra(wh)
    return letter_task("i2", paper_boxes(2), LETTER_I, wh=wh)


def test_a_box_moved_without_the_pivot_voids_the_argument():
    """A ``nudge`` that shifts a box within reach of the robot, hands empty, writes the box's pose without
    picking it (a handler that neither deletes nor adds the pivot): there is no order bound; nor
    without a separation."""
    def nudge(wh):
        Box = wh.Box  # noqa: F841 (the annotation below names it)

        @wh.domain.action
        def nudge(a, b: Box):
            g = a.control("g", shape=2)
            a.requires(wh.handempty, sum_squares(wh.robot - wh.pose[b]) <= REACH ** 2)
            a.causes(wh.handempty)
            a.sets(wh.pose[b], g)

    task = ground(_variant(nudge).ir)
    comp, _ = analyse(task)
    assert order_bound(task, comp) is None
    plain = ground(_variant(lambda wh: None).ir)
    assert order_bound(plain, analyse(plain)[0]) is not None
    wh = warehouse()
    p = wh.domain.problem("i2_anywhere")
    b1, b2 = p.objects(wh.Box, "b1", "b2")
    p.init(wh.handempty, wh.robot == [0.1, 0.1], wh.pose[b1] == [-1.0, -7.0], wh.pose[b2] == [-5.5, -2.0])
    p.goal(wh.handempty, wh.laid(b1), wh.laid(b2))
    p.when(wh.place, any_of(*[segment(wh.place.g, rows) for rows in LETTER_I]))
    p.minimize(sum_squares(delta(wh.robot)))
    anywhere = ground(p.ir)
    assert order_bound(anywhere, analyse(anywhere)[0]) is None


def test_a_cutoff_model_starts_again_only_when_at_most_half_of_its_orders_are_left(three_i):
    """Three boxes on the letter I, plans with one box handled twice: just above the cheapest order's
    own bound only that order is left, so a model over every order starts again, one over that order
    does not, and none does with the restriction off."""
    from gtpmip.solve.policy.free_order import fewer_orders

    task, comp, _, T = three_i
    floor = path_bound(task, comp, T)
    floor.orders = order_bound(task, comp)
    L = 8
    bounds = sorted((1 - SLACK) * floor.orders.costs.least_over(list(order), 1) ** 2 / (T - L)
                    for order in itertools.permutations(range(3)))
    assert bounds[0] < bounds[1]
    cost = bounds[0] * (1 + 1e-9)
    left = floor.orders.first_orders(L, T, cost)
    assert left is not None and len(left) == 1
    assert fewer_orders(floor, Options(), L, T, cost, None) == left  # the orders it starts again over
    assert fewer_orders(floor, Options(), L, T, cost, left) is None
    assert fewer_orders(floor, Options(first_orders=False), L, T, cost, None) is None
