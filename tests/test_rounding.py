"""Run lengths relaxed and rounded (solve/policy/rounding.py): the whole lengths within a total, and a start re-timed."""

from __future__ import annotations

import itertools
import threading

import numpy as np
import pytest

from gtpmip.examples.warehouse.tasks import LETTER_I, letter_task, paper_boxes, paper_task
from gtpmip.hfg.ground import ground
from gtpmip.solve.backend.interrupt import optimize
from gtpmip.solve.backend.scip_run import set_tolerances
from gtpmip.solve.model.compress import analyse, expand, length, start_cost, steps_cost
from gtpmip.solve.model.encode import Encoding
from gtpmip.solve.model.graphs import compressed_graph
from gtpmip.solve.model.skeleton import skeleton_along
from gtpmip.solve.options import Options
from gtpmip.solve.plan.plan import build_plan
from gtpmip.solve.plan.validate import validate
from gtpmip.solve.policy.context import solve_context
from gtpmip.solve.policy.free_order import sequence_model
from gtpmip.solve.policy.models import ModelSpec
from gtpmip.solve.policy.order_search import Sequence, sequence_of
from gtpmip.solve.policy.rounding import allocate_lengths, retimed
from gtpmip.solve.policy.starts import goal_by_goal


@pytest.mark.parametrize("seed", range(40))
def test_the_lengths_given_are_the_cheapest_whole_lengths_within_the_total(seed):
    """Against every vector of whole lengths at least ``least`` within the total (brute force)."""
    rng = np.random.default_rng(seed)
    runs = [(i, 0) for i in range(int(rng.integers(1, 5)))]
    least = {r: int(rng.integers(1, 4)) for r in runs}
    cost = {r: float(rng.choice([0.0, rng.uniform(0.1, 10.0)], p=[0.2, 0.8])) for r in runs}
    total = sum(least.values()) + int(rng.integers(-1, 6))
    got = allocate_lengths(least, cost, total)
    spare = total - sum(least.values())
    if spare < 0:
        assert got is None
        return
    assert all(got[r] >= least[r] for r in runs) and sum(got.values()) <= total

    def price(k):
        return sum(cost[r] / k[r] for r in runs)

    best = min(price(dict(zip(runs, ks))) for ks in itertools.product(
        *(range(least[r], least[r] + spare + 1) for r in runs)) if sum(ks) <= total)
    assert price(got) <= best + 1e-12


def _sequence_twin(task, comp, start, T):
    """The model of the start's own sequence at horizon T, its choices fixed as the start's, and the
    start laid out on its levels."""
    sk = skeleton_along(task, comp, sequence_of(comp, start))
    first = sk.place(*start)
    graph = compressed_graph(task, comp, T, Options())
    loose = ModelSpec(task, graph, T, "problem", comp, len(sk.levels), sk.levels).loose

    def twin():
        enc = Encoding(task, graph, T, "problem", comp, len(sk.levels), "free", None, sk.levels)
        enc.fix_choices(*first)
        set_tolerances(enc.model, loose, default_relax=True)  # a skeleton's twin
        return enc
    return twin, first


def _solved(enc):
    optimize(enc.model, threading.Event())
    assert enc.model.getStatus() == "optimal"
    return enc.model.getObjVal()


CASES = {"three boxes on the I": lambda: letter_task("i3", paper_boxes(3), LETTER_I),
         "four boxes of task 2": lambda: paper_task(2, boxes=4)}


@pytest.mark.parametrize("name", CASES)
def test_a_start_re_timed_keeps_its_actions_fits_the_horizon_and_nears_their_best_timing(name):
    """The goal-by-goal plan moves each stage in its fewest steps; at a horizon with room, the
    re-timed start (its actions and choices, the lengths relaxed and rounded within the relaxed
    total, then the continuous part solved with them fixed) is a valid plan, dearer than the
    relaxation (a bound on every timing of these actions), and here it is the best whole timing
    itself (SCIP branching on the lengths: three boxes 67.105, relaxed 66.870; four boxes 68.382,
    relaxed 68.295; the start's 87.46 and 87.64)."""
    problem = CASES[name]()
    task = ground(problem.ir)
    comp, _ = analyse(task)
    start = goal_by_goal(solve_context(problem.ir, task, Options(), comp=comp), None)
    T = length(start[1]) + 8
    twin, first = _sequence_twin(task, comp, start, T)
    got, relaxed = retimed(task, comp, twin, first, None, threading.Event())
    (states, runs) = got
    assert [a for _, a, _, _ in runs] == [a for _, a, _, _ in first[1]]  # the same actions, level by level
    assert length(runs) <= T and length(runs) > length(first[1])  # the room is used
    fixed = twin()
    fixed.fix_discrete(states, runs)
    cost = _solved(fixed)
    best = twin()
    best.fix_discrete(*first, lengths=False)
    exact = _solved(best)
    assert relaxed <= exact * (1 + 1e-6)
    assert abs(cost - exact) <= 1e-5 * exact, (cost, exact)
    assert cost < start_cost(task, start) - 1e-6
    states, runs = fixed.read_runs()
    x, steps = expand(task, states[0], runs)
    plan = build_plan(task, x, steps, status="feasible", objective=steps_cost(task, x, steps))
    assert validate(problem.ir, plan).valid and abs(plan.objective - cost) <= 1e-6 * cost


def test_the_start_s_own_sequence_model_starts_from_its_re_timing(caplog):
    """The model of a start's own sequence with its choices kept (the order search's first) is given
    the re-timed start, not the start's own timing: its completed start is that plan, cheaper."""
    problem = paper_task(2, boxes=4)
    task = ground(problem.ir)
    comp, _ = analyse(task)
    start = goal_by_goal(solve_context(problem.ir, task, Options(), comp=comp), None)
    T = length(start[1]) + 8
    ctx = solve_context(problem.ir, task, Options(), comp=comp)
    caplog.set_level("INFO", logger="gtpmip")
    got = sequence_model(ctx, T, Sequence(sequence_of(comp, start), around=start, start=start), None)
    assert "the start re-timed" in caplog.text
    completed = ctx.ledger[-1].completed
    assert completed is not None and start_cost(task, completed) < start_cost(task, start) - 1e-6
    assert start_cost(task, got) <= start_cost(task, completed) * (1 + 1e-6)
