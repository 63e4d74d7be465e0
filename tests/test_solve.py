"""The MICP: optimal objectives against brute force, horizons, statuses, the paper's serve task, blocks."""

from __future__ import annotations

import csv
import json

import pytest

import dsl
from examples.warehouse.tasks import serve, two_boxes
from hfg.ground import ground
from solve import solve
from solve.cli import main
from solve.plan import Plan
from solve.validate import validate

from .brute import brute_force, shortest_symbolic
from .conftest import shared_path
from .generators import random_hybrid, random_symbolic


def _rel(a: float, b: float) -> float:
    return abs(a - b) / max(1.0, abs(b))


def _polish_agrees(plan) -> None:
    """cvxpy's re-optimisation of the plan's sequence is never cheaper than the MICP (beyond 1e-5), and
    at most slightly dearer: the MICP meets tangent guards only to SCIP's tolerance (sqrt sensitivity)."""
    diff = plan.checks["polish_relative_difference"]
    assert -1e-5 <= diff <= 1e-3, diff


@pytest.mark.parametrize("seed", range(100))
def test_hybrid_optimum_equals_brute_force(seed):
    problem = random_hybrid(seed)
    plan = solve(problem, max_levels=8, backend="numpy")  # small graphs: no JAX compile per problem
    task = ground(problem.ir)
    if plan.objective is None:
        best, _ = brute_force(task, 6)
        assert best is None, f"brute force found {best} but the solver said: {plan.message}"
        return
    assert plan.valid and plan.status == "optimal"
    best, seq = brute_force(task, plan.horizon)
    assert best is not None
    assert _rel(plan.objective, best) <= 1e-5, (plan.table(), best, seq)
    _polish_agrees(plan)
    if plan.horizon > 1:  # the horizon is the smallest feasible one
        assert brute_force(task, plan.horizon - 1)[0] is None


@pytest.mark.parametrize("seed", range(50))
def test_symbolic_optimum_equals_breadth_first_search(seed):
    problem = random_symbolic(seed)
    task = ground(problem.ir)
    expected = shortest_symbolic(task, 12)
    plan = solve(problem, max_levels=12, backend="numpy")
    if expected is None:
        assert plan.objective is None and plan.status == "infeasible"
        return
    assert plan.valid and plan.status == "optimal"
    assert len(plan.steps) == expected == plan.objective


def test_serve_task_of_the_paper():
    d = shared_path("hpd", "paper", "serve", "domain.hpd")
    plan = solve(dsl.load(str(d), str(d).replace("domain", "problem")))
    assert plan.status == "optimal" and plan.valid
    assert [s.action for s in plan.steps][:1] == ["move"]
    assert plan.final_state["xb1"] == pytest.approx(2.0, abs=1e-6)
    _polish_agrees(plan)


def test_dsl_serve_matches_hpd_serve():
    d = shared_path("hpd", "paper", "serve", "domain.hpd")
    hpd = solve(dsl.load(str(d), str(d).replace("domain", "problem")))
    mine = serve().solve()
    # the same IR; SCIP meets the tangent reach guards to 1e-8, which moves the optimum like sqrt(1e-8)
    assert mine.objective == pytest.approx(hpd.objective, rel=1e-4)
    assert mine.horizon == hpd.horizon


def test_two_box_warehouse_problem():
    plan = two_boxes().solve()
    assert plan.status == "optimal" and plan.valid and plan.gap is not None and plan.gap <= 1e-6
    picks = [s for s in plan.steps if s.action == "pick"]
    assert len(picks) == 2
    _polish_agrees(plan)


def _optimal_lengths():
    path = shared_path("benchmarks", "optimal.csv")
    with open(path) as fh:
        return {row["instance"]: int(row["optimal_length"]) for row in csv.DictReader(fh)}


SYMBOLIC = [f"blocks/probBLOCKS-{n}-{k}.pddl" for n in (4, 5, 6) for k in (0, 1, 2)] + [
    "gripper/prob01.pddl", "gripper/prob02.pddl"]


@pytest.mark.parametrize("instance", SYMBOLIC)
def test_competition_plans_have_the_optimal_length(instance):
    optimal = _optimal_lengths()[instance]
    domain = shared_path("benchmarks", "pddl", instance.split("/")[0], "domain.pddl")
    problem = shared_path("benchmarks", "pddl", *instance.split("/"))
    plan = solve(dsl.load(str(domain), str(problem)), time_limit=120)
    assert plan.valid and plan.status == "optimal"
    assert len(plan.steps) == optimal


def test_fixed_horizon_and_infeasible_status():
    problem = random_hybrid(3)
    best = solve(problem)
    assert best.objective is not None
    short = solve(problem, horizon=best.horizon - 1)
    assert short.status == "infeasible" and short.objective is None
    longer = solve(problem, horizon=best.horizon + 2)
    assert longer.objective <= best.objective + 1e-6


def test_hpdjl_example_is_infeasible_with_a_reason():
    d = shared_path("hpd", "hpdjl-example", "domain.hpd")
    plan = solve(dsl.load(str(d), str(d).replace("domain", "problem")))
    assert plan.status == "infeasible" and plan.objective is None
    assert "6xr" in plan.message or "6*xr" in plan.message or "xr" in plan.message


def test_cli_solve_writes_a_plan_that_validates(tmp_path, capsys):
    d = shared_path("hpd", "paper", "serve", "domain.hpd")
    p = str(d).replace("domain", "problem")
    out = tmp_path / "plan.json"
    assert main(["solve", str(d), p, "--json", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "optimal" in text and "horizon" in text
    plan = Plan.from_dict(json.loads(out.read_text()))
    assert validate(dsl.load(str(d), p), plan).valid
    assert main(["validate", str(d), p, str(out)]) == 0


def test_inscribed_polygons_give_valid_plans_never_cheaper_than_the_exact_discs():
    exact = two_boxes().solve(horizon=11)
    inner = two_boxes().solve(horizon=11, disc_sides=16)
    assert exact.status == "optimal" and inner.valid and validate(two_boxes().ir, inner).valid
    # SCIP's optimum with polygons certifies nothing about the discs: feasible, no bound
    assert inner.status == "feasible" and inner.bound is None and inner.checks["polygon"]["sides"] == 16
    polygon = inner.checks["polygon"]["objective"]
    # polygons inside the discs: their optimum is dearer; the exact re-optimisation of its sequence
    # lies between the two
    assert exact.objective <= inner.objective + 1e-6 and inner.objective <= polygon + 1e-6
    with pytest.raises(ValueError, match="at least 3 sides"):
        two_boxes().solve(disc_sides=2)
    with pytest.raises(ValueError, match="jobs=0: at least one model"):
        two_boxes().solve(jobs=0)


def test_soplex_tolerance_lines_are_dropped_and_the_rest_of_stderr_kept(capfd):
    import os

    from solve.solver import _soplex_filtered

    with _soplex_filtered():
        os.write(2, b"Cannot set feasibility tolerance to small value 1e-11 without GMP - using 1e-10.\n")
        os.write(2, b"incumbent 1.5\n")
    with _soplex_filtered(active=False):
        os.write(2, b"Cannot set feasibility tolerance (verbose keeps it)\n")
    err = capfd.readouterr().err
    assert err == "incumbent 1.5\nCannot set feasibility tolerance (verbose keeps it)\n"


def test_overlapping_stderr_filters_share_one_and_the_last_out_restores_fd_2(capfd):
    """Two models solving in two threads each filter stderr (fd 2 is the process's): the first in
    sets the filter up, the main thread may leave first, and only the last one out takes it down."""
    import os
    import threading

    from solve.solver import _soplex_filtered

    before = os.fstat(2)
    inside, leave = threading.Event(), threading.Event()

    def other() -> None:
        with _soplex_filtered():
            os.write(2, b"from the other thread\nCannot set feasibility tolerance to small value 1e-11\n")
            inside.set()
            leave.wait(10)
            os.write(2, b"after the main thread left\n")

    helper = threading.Thread(target=other)
    with _soplex_filtered():
        helper.start()
        assert inside.wait(10)
        os.write(2, b"from the main thread\n")
    assert os.fstat(2).st_ino != before.st_ino  # the other thread is still inside: still filtered
    leave.set()
    helper.join(10)
    after = os.fstat(2)
    assert (after.st_dev, after.st_ino) == (before.st_dev, before.st_ino)
    err = capfd.readouterr().err
    assert sorted(err.splitlines()) == ["after the main thread left", "from the main thread", "from the other thread"]
