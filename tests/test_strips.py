"""The pure STRIPS path (solve/strips/search.py): each horizon's model against exhaustive search, the policy."""

from __future__ import annotations

import pytest

import gtpmip
from gtpmip.hfg.graph import build_graph
from gtpmip.hfg.ground import ground
from gtpmip.solve import solve
from gtpmip.solve.plan.validate import validate
from gtpmip.solve.strips.greedy import NoPlan, greedy_strips
from gtpmip.solve.strips.search import Steps, StripsModel, is_strips

from .brute import _applicable, _apply, _goal
from .conftest import shared_path
from .generators import random_hybrid, random_symbolic


def _exact_lengths(task, max_len: int) -> set[int]:
    """Every T <= max_len such that some plan has exactly T actions (states reachable in T steps)."""
    layer = {task.init_atoms.tobytes(): task.init_atoms}
    out = set()
    for T in range(max_len + 1):
        if any(_goal(task, s) for s in layer.values()):
            out.add(T)
        nxt = {}
        for s in layer.values():
            for a in _applicable(task, s):
                n = _apply(task, s, a)
                nxt[n.tobytes()] = n
        layer = nxt
    return out


@pytest.mark.parametrize("seed", range(40))
def test_each_horizon_is_feasible_exactly_when_a_plan_of_that_length_exists(seed):
    # every horizon, not just the first feasible one: the model must be neither too tight nor too
    # loose anywhere (negative preconditions, goals "not p", adds of atoms that may already hold)
    task = ground(random_symbolic(seed).ir)
    assert is_strips(task)
    graph = build_graph(task, max_levels=8, backend="numpy")
    lengths = _exact_lengths(task, 8)
    model = StripsModel(task, Steps(task, graph))  # grown one step per horizon, as the policy does
    for T in range(9):
        while model.T < T:
            model.extend()
        status, actions = model.solve(None)
        assert (status == "feasible") == (T in lengths), (seed, T, status, sorted(lengths))
        if actions is not None:
            s = task.init_atoms
            for a in actions:
                assert a in _applicable(task, s)
                s = _apply(task, s, a)
            assert _goal(task, s)


@pytest.mark.parametrize("seed", range(40))
def test_greedy_plan_reaches_the_goal_or_proves_there_is_none(seed):
    task = ground(random_symbolic(seed).ir)
    reachable = _exact_lengths(task, 2 ** 7)  # at most 2^7 states: every plan length within that
    try:
        plan = greedy_strips(task, None)
    except NoPlan:
        assert not reachable
        return
    assert plan is not None and reachable  # these problems are small: the search never runs out of budget
    s = task.init_atoms
    for a in plan:
        assert a in _applicable(task, s)
        s = _apply(task, s, a)
    assert _goal(task, s)


def test_hybrid_tasks_do_not_take_the_strips_path():
    assert not is_strips(ground(random_hybrid(0).ir))


def _blocks(name: str):
    domain = shared_path("benchmarks", "pddl", "blocks", "domain.pddl")
    return gtpmip.load(str(domain), str(shared_path("benchmarks", "pddl", "blocks", f"probBLOCKS-{name}.pddl")))


def test_policy_reports_its_proof():
    plan = solve(_blocks("7-1"), time_limit=120)
    assert plan.status == "optimal" and plan.valid and len(plan.steps) == 22 == plan.bound
    tests = plan.checks["feasibility_tests"]
    assert [T for T, _ in tests] == list(range(tests[0][0], 23))  # every horizon from the graph's bound
    assert all(s == "infeasible" for _, s in tests[:-1]) and tests[-1][1] == "feasible"
    assert "infeasible" in plan.horizon_reason


def test_time_limit_returns_the_greedy_plan_with_the_proven_bound():
    # gripper 4 (optimal 29) takes Fast Downward a second of search and this path far more than 2 s
    domain = shared_path("benchmarks", "pddl", "gripper", "domain.pddl")
    problem = gtpmip.load(str(domain), str(shared_path("benchmarks", "pddl", "gripper", "prob04.pddl")))
    plan = solve(problem, time_limit=2)
    assert plan.status == "time_limit" and plan.valid and validate(problem, plan).valid
    assert len(plan.steps) >= 29 and plan.bound is not None and plan.bound <= 29
    assert plan.gap is not None and plan.gap > 0
