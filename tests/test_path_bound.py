"""The path bound (solve/bounds/path_bound.py): below every plan's cost, exact where it can be computed by hand,
strong enough on the paper's boxes to mean something, and carried into the free-order solve."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gtpmip.examples.warehouse.tasks import paper_task, two_boxes
from gtpmip.hfg.ground import ground
from gtpmip.hfg.landmarks import untouched_before
from gtpmip.solve import options, solve
from gtpmip.solve.bounds.chains import SLACK
from gtpmip.solve.bounds.path_bound import path_bound
from gtpmip.solve.model.compress import analyse
from gtpmip.solve.policy import free_order
from gtpmip.solve.policy.context import Budget, solve_context
from gtpmip.solve.policy.free_order import Proofs

from .brute import brute_force
from .generators import compressible_seeds, corner, random_hybrid

HYBRID_SEEDS = compressible_seeds(10)


def _bound(problem, T: int):
    task = ground(problem.ir)
    comp, why = analyse(task)
    assert comp is not None, why
    return task, path_bound(task, comp, T)


def _proof_inputs(problem, plan, T: int, halved: bool = False):
    """What the proof by lengths starts from at horizon T: the task, its compression, the plan as a
    start, the schema skeletons and the path bound (its length halved: no longer length covered)."""
    import dataclasses

    from gtpmip.solve.model.skeleton import schema_skeletons
    from gtpmip.solve.policy.starts import read_start

    task, floor = _bound(problem, T)
    comp, _ = analyse(task)
    start, _ = read_start(task, comp, plan)
    if halved:
        floor = dataclasses.replace(floor, length=0.5 * floor.length)
    return task, comp, start, schema_skeletons(task, comp, "free", T), floor


def test_a_box_keeps_its_initial_pose_until_its_first_pick():
    """Carrying re-adds ``holding`` but needs it: only the pick makes it true, so nothing else moves the
    box before the pick (the guard's disc is then around the box's initial position)."""
    task = ground(two_boxes().ir)
    names = {task.actions[a].name: a for a in range(len(task.actions))}
    assert [task.state_names[c] for c in sorted(untouched_before(task, names["pick(b1)"]))] == [
        "pose(b1)[0]", "pose(b1)[1]"]
    assert untouched_before(task, names["place(b1)"]) == set()  # the pick before it moves the box


@pytest.mark.parametrize("seed", HYBRID_SEEDS)
def test_path_bound_is_below_the_brute_force_optimum(seed):
    """Valid on random pick-and-place problems (one or two boxes, reach discs, regions, workspaces):
    at the smallest horizon the bound is positive and below the optimum over all plans."""
    problem = random_hybrid(seed)
    T = solve(problem, max_levels=8, backend="numpy").horizon
    task, found = _bound(problem, T)
    best = brute_force(task, T).objective
    assert best is not None
    assert found is not None and 0.0 < found.floor <= best * (1 + 1e-9), (found, best)


def test_without_a_pivot_one_landmark_is_reached_and_the_bound_is_exact_arithmetic():
    """One landmark (``finish`` within 0.5 of (2, 2)), no atom for a pivot: the path from (0, 0) is at
    least 2 sqrt 2 - 0.5 long, over the horizon's steps less the landmark's own one."""
    def motions(d, x, ready):
        @d.action
        def go(a):
            v = a.control("v", shape=2, lower=-1.0, upper=1.0)
            a.requires(ready)
            a.sets(x, x + v)

    p = corner(motions)
    plan = solve(p)
    _, found = _bound(p, plan.horizon)
    length = 2 * math.sqrt(2) - 0.5
    assert found.pivot is None and found.landmarks == 1
    assert found.length == pytest.approx(length, rel=1e-6)
    assert found.floor == pytest.approx((1 - SLACK) * length ** 2 / (plan.horizon - 1), rel=1e-6)
    assert found.floor <= plan.objective


def test_pivot_bound_on_the_paper_boxes_is_most_of_the_optimum():
    """Three boxes of task 2 onto the M at horizon 35: every plan meets each box's reach disc and then the
    letter before the next box.  The bound is 64.6 against 67.94 for the best plan known (the schema
    model's proven optimum over plans that move each box once is 67.96): within 5 % of the optimum."""
    task, found = _bound(paper_task(2, boxes=3), 35)
    assert found.pivot == "(handempty)" and found.landmarks == 3 and found.moving_steps == 35 - 6
    assert 64.0 < found.floor < 67.9


def test_free_order_plan_bound_is_at_least_the_floor():
    """A free-order plan's bound is at least the floor (lifted when SCIP's is lower), and the
    floor is recorded in the plan's checks; paper mode (whose relaxation needs no floor) has none."""
    plan = solve(two_boxes(), time_limit=60)
    record = plan.checks["path_bound"]
    assert plan.status == "optimal" and plan.valid
    assert 0.0 < record["floor"] <= plan.objective and plan.bound >= record["floor"] * (1 - 1e-9)
    assert "path_bound" not in solve(two_boxes(), order="fixed").checks
    assert np.isfinite(record["length"]) and record["moving_steps"] == plan.horizon - 4


@pytest.fixture(scope="module")
def three_m():
    """Three boxes of task 2 (onto the M): paper mode's plan, and the free solve from it."""
    paper = solve(paper_task(2, boxes=3, fixed_slots=True), order="fixed", time_limit=60)
    # the limit only guards against a hang: proven in seconds, it also holds on a loaded machine
    return paper, solve(paper_task(2, boxes=3), start=paper, time_limit=300)


def test_three_boxes_of_task_2_are_proven_optimal_by_lengths(three_m):
    """Free order, three boxes onto the M: the 6-action skeleton's optimum, and the path bound over
    35 - 8 steps above it for every longer plan, prove the whole problem (the full model's gap was
    0.9 after 60 s before the path bound, 0.05 with it as a floor).  The skeleton's model takes the
    orders of first picks the order bound leaves below the start's cost."""
    paper, plan = three_m
    proof = plan.checks["by_lengths"]
    assert plan.status == "optimal" and plan.valid and plan.objective < paper.objective
    assert [(L, how) for L, how, _ in proof["lengths"]] == [(6, "optimal"), (8, "path and order bounds")]
    assert proof["lengths"][1][2] > plan.objective and plan.gap <= 1e-5 and proof["exhaustive"]
    # the schema model took only the orders of first picks whose own bound is below the start's cost
    assert [L for L, _ in proof["first_orders"]] == [6] and 0 < proof["first_orders"][0][1] < 6


def test_the_last_skeleton_the_proof_needs_gets_all_the_time_left():
    """Three boxes: the path bound covers 8 non-motion actions and more at the optimum's cost, so the
    6-action skeleton's model is the last one needed and may use the whole time limit (a full model
    after it would hold nothing it misses); with the path bound halved it is not, and gets a share."""
    import dataclasses
    import time

    from gtpmip.solve.policy.free_order import last_modelled

    task, floor = _bound(paper_task(2, boxes=3), 35)
    assert last_modelled(floor, [8, 10], 67.96) and last_modelled(floor, [], 67.96)
    assert not last_modelled(dataclasses.replace(floor, length=0.5 * floor.length), [8, 10], 67.96)
    deadline = time.perf_counter() + 100.0
    assert Budget(deadline).share(0.5, True) == deadline and Budget(None).share(0.5, False) is None
    assert Budget(deadline).share(0.5, False) < deadline - 40.0


def test_skeletons_that_hold_every_plan_leave_nothing_to_the_full_model(three_m):
    """Three boxes with a time limit too short for the proof: the 6-action skeleton's model has the
    whole limit (the path bound covers every longer plan), and when it stops there no full model
    follows; the plan is the skeleton's best, with its bound.  (A fast machine may prove it.)

    From the optimum, with the cheapest-next plan, the order search and the order bound off, so the
    path bound alone covers the longer plans from the first second: from paper mode's plan, on a
    loaded machine (the suite on two cores), those took so much of the 2.5 s that the skeleton's
    model was built past the limit, with no bound, and the test failed."""
    _, best = three_m
    plan = solve(paper_task(2, boxes=3), start=best, time_limit=2.5, greedy_free=False, order_search=False,
                 order_bound=False)
    if "by_lengths" not in plan.checks and plan.checks.get("schema_skeleton", {}).get("bound") is None:
        pytest.skip("the skeleton's model was built past the 2.5 s limit (a loaded machine): nothing to check")
    proof = plan.checks["by_lengths"]
    assert plan.valid and plan.objective <= best.objective * (1 + 1e-9) and proof["exhaustive"]
    assert [how for _, how, _ in proof["lengths"]][1:] == ["path bound"]  # the skeleton's model had the whole limit
    if plan.status != "optimal":
        assert plan.status == "time_limit" and "time limit reached in the skeletons" in plan.message, plan.message
        assert plan.bound >= plan.checks["path_bound"]["floor"] and plan.bound <= plan.objective


def test_a_longer_skeleton_is_excluded_by_its_own_model_where_the_path_bound_is_too_weak():
    """With the path bound halved, the lengths after the shortest are not covered by it: each gets its
    skeleton's model with the incumbent as cutoff, SCIP finds nothing cheaper in any of them, and
    the bound still proves the incumbent, whose cost the full model (skeleton=False) confirms."""
    from gtpmip.solve.model.compress import start_cost
    from gtpmip.solve.options import Options
    from gtpmip.solve.policy.free_order import by_lengths

    problem = two_boxes()
    first = solve(problem)
    T = first.horizon + 4  # room for a box to be laid down and fetched again
    plan = solve(problem, start=first, horizon=T, time_limit=60)
    task, comp, start, sks, weak = _proof_inputs(problem, plan, T, halved=True)
    proofs = Proofs(floor=weak, record=plan.checks["schema_skeleton"])
    by_lengths(solve_context(problem.ir, task, Options(), comp=comp), T, start, sks, proofs)
    proof = proofs.proof
    cost = start_cost(task, start)
    assert [L for L, _, _ in proof["lengths"]] == sorted(sks)
    # every length got its model, but L = T: no step is left to move in, so the path bound is infinite
    assert all(how == "infeasible" for L, how, _ in proof["lengths"][1:] if L < T), proof
    assert max(sks) < T or proof["lengths"][-1][1:] == ["path bound", math.inf]
    assert proof["bound"] >= cost * (1 - 1e-5) and proof["exhaustive"]
    full = solve(problem, start=first, horizon=T, time_limit=120, skeleton=False)
    assert full.status == "optimal" and abs(full.objective - cost) <= 1e-4 * cost


def test_cutoff_models_beside_the_schema_model_follow_its_incumbent():
    """With two jobs the longer skeletons' cutoff models start at once, from the first plan's cost, in
    a second thread beside the schema model, and follow its incumbents: their bounds hold for the
    final plan, and the proof is the one made in turn (one job: they run after it)."""
    from gtpmip.solve.model.compress import start_cost
    from gtpmip.solve.options import Options
    from gtpmip.solve.policy.free_order import by_lengths, skeletons_solved

    problem = two_boxes()
    first = solve(problem)
    T = first.horizon + 4
    task, comp, start, sks, weak = _proof_inputs(problem, first, T, halved=True)  # every longer length modelled
    costs = []
    for jobs in (1, 2):
        ctx = solve_context(problem.ir, task, Options(jobs=jobs), comp=comp)
        proofs = Proofs(floor=weak)
        got, models = skeletons_solved(ctx, T, start, sks, proofs)
        assert (models is None) == (jobs == 1)
        got = by_lengths(ctx, T, got, sks, proofs, models)
        proof = proofs.proof
        cost = start_cost(task, got)
        assert [L for L, _, _ in proof["lengths"]] == sorted(sks) and proof["exhaustive"], proof
        # beside, a model may end before a cheaper incumbent reaches it: 'optimal' at its own best plan,
        # dearer than the final one; either way its bound holds for the final cost
        assert all(how in ("infeasible", "optimal") and b >= cost * (1 - 1e-5)
                   for L, how, b in proof["lengths"][1:] if L < T), proof
        assert proof["bound"] >= cost * (1 - 1e-5) and cost <= start_cost(task, start) + 1e-9
        costs.append(cost)
    assert abs(costs[0] - costs[1]) <= 1e-4 * costs[0]


def test_an_error_in_the_main_thread_stops_the_cutoff_model_beside_it(monkeypatch):
    """Four boxes: the 10-action cutoff model beside the schema model runs without a time limit.  When
    the main thread fails (here: the schema model raises after 2 s), the helper's model stops at its
    next LP or node (SCIP's 'userinterrupt', a 'time_limit' here, where there is no limit) and the
    error reaches the caller, instead of after that model has proven its length.  (The time it takes
    is no test: on a slow machine the stop came 23 s in, mostly building the models.)"""
    import time


    paper = solve(paper_task(2, boxes=4, fixed_slots=True), order="fixed", time_limit=60)
    T = paper.horizon
    task, comp, start, sks, floor = _proof_inputs(paper_task(2, boxes=4), paper, T)

    def failing(*args, **kwargs):
        time.sleep(2.0)
        raise RuntimeError("the schema model failed")

    monkeypatch.setattr(free_order, "_by_schemas", failing)
    ctx = solve_context(task.problem, task, options.Options(jobs=2), comp=comp)
    with pytest.raises(RuntimeError, match="the schema model failed"):
        free_order.skeletons_solved(ctx, T, start, sks, Proofs(floor=floor))
    helper = [run for run in ctx.ledger if run.cutoff is not None]  # the cutoff models' runs
    assert helper and helper[-1].status == "time_limit", [(run.status, run.cutoff) for run in helper]


def test_sets_that_pin_the_motion_differently_are_solved_apart():
    """Distances are shared between sets with equal keys; a set whose motion entry is fixed (the robot
    not yet moved) must not share the distance of one where it is free."""
    from gtpmip.solve.bounds.chains import ConvexSet as _Set

    pinned, free = _Set(2, (), ((0, 1.0),), ()), _Set(2, (), (), ())
    assert pinned.key({0, 1}) != free.key({0, 1})
    assert pinned.key({0, 1}) == _Set(2, (), ((0, 1.0),), ()).key({0, 1})
