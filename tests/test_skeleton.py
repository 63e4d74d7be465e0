"""Forced skeletons: found only where the symbols force one sequence, and exact where they are used."""

from __future__ import annotations

import pytest

from gtpmip.examples.warehouse.tasks import LETTER_I, letter_task, paper_boxes, two_boxes
from gtpmip.hfg.graph import build_graph
from gtpmip.hfg.ground import ground
from gtpmip.solve import solve
from gtpmip.solve.backend.scip import SCIP_PARAMSETTING
from gtpmip.solve.model.compress import analyse
from gtpmip.solve.model.encode import Encoding
from gtpmip.solve.model.skeleton import fewest_actions_skeleton, forced_skeleton, schema_skeletons
from gtpmip.solve.policy import answer

from .brute import symbolic_sequences
from .generators import compressible_seeds, corner, random_hybrid

HYBRID_SEEDS = compressible_seeds(14)


def _skeleton(problem, order):
    task = ground(problem.ir)
    comp, why = analyse(task)
    assert comp is not None, why
    return task, forced_skeleton(task, comp, order)


def test_paper_mode_forces_the_sequence_and_a_free_order_does_not():
    task, sk = _skeleton(two_boxes(), "fixed")
    assert [task.actions[a].name for a in sk.forced] == ["pick(b1)", "place(b1)", "pick(b2)", "place(b2)"]
    # an optional run of the one motion possible before each forced action and at the end
    assert [(task.actions[a].name, required) for a, required in sk.levels] == [
        ("move", False), ("pick(b1)", True), ("move_holding(b1)", False), ("place(b1)", True),
        ("move", False), ("pick(b2)", True), ("move_holding(b2)", False), ("place(b2)", True), ("move", False)]
    assert _skeleton(two_boxes(), "free")[1] is None  # two orders, and a laid box may be picked again


def test_two_motions_in_one_gap_are_not_forced():
    """Runs of two different motions may alternate any number of times: no bound on a gap's runs."""
    def motions(d, x, ready):
        @d.action
        def east(a):
            v = a.control("v", lower=0.0, upper=1.0)
            a.requires(ready)
            a.sets(x[0], x[0] + v)

        @d.action
        def north(a):
            v = a.control("v", lower=0.0, upper=1.0)
            a.requires(ready)
            a.sets(x[1], x[1] + v)

    p = corner(motions)
    assert _skeleton(p, "fixed")[1] is None
    plan = solve(p)
    assert plan.valid and [s.action for s in plan.steps][-1] == "finish"


@pytest.mark.parametrize("seed", HYBRID_SEEDS)
def test_forced_skeleton_gives_the_unit_step_optimum_in_paper_mode(seed):
    """Same smallest horizon and optimum (1e-5, the optimality gap) as the unit-step encoding, which the
    brute-force tests check; every one of these random problems has a forced skeleton in paper mode."""
    problem = random_hybrid(seed)
    assert _skeleton(problem, "fixed")[1] is not None
    ref = solve(problem, order="fixed", max_levels=12, backend="numpy", compress=False)
    plan = solve(problem, order="fixed", max_levels=12, backend="numpy")
    assert plan.horizon_reason.startswith("every plan takes")
    assert plan.valid and plan.status == ref.status == "optimal", plan.message
    assert plan.horizon == ref.horizon
    assert abs(plan.objective - ref.objective) <= 1e-5 * max(1.0, ref.objective), (plan.table(), ref.table())


def test_skeleton_and_full_paper_model_agree_on_three_boxes():
    problem = letter_task("i3", paper_boxes(3), LETTER_I, fixed_slots=True)
    full = solve(problem, order="fixed", skeleton=False, time_limit=60)
    plan = solve(problem, order="fixed", time_limit=60)
    assert plan.status == full.status == "optimal" and plan.valid
    assert plan.horizon == full.horizon
    assert abs(plan.objective - full.objective) <= 1e-5 * full.objective
    assert plan.model["binaries"] < full.model["binaries"] / 3


def test_start_sequence_is_reoptimised_never_dearer_and_keeps_its_actions():
    """Free order: the start's own sequence, re-optimised with its disjunctions fixed, is valid, keeps
    the start's non-motion actions in order and costs no more (here strictly less: placements move)."""
    from gtpmip.solve.model.compress import expand, start_cost, steps_cost
    from gtpmip.solve.options import Options
    from gtpmip.solve.plan.plan import build_plan
    from gtpmip.solve.plan.validate import validate
    from gtpmip.solve.policy.context import solve_context
    from gtpmip.solve.policy.free_order import sequence_optimised
    from gtpmip.solve.policy.starts import goal_by_goal

    problem = letter_task("i3", paper_boxes(3), LETTER_I)
    task = ground(problem.ir)
    comp, _ = analyse(task)
    start = goal_by_goal(solve_context(problem.ir, task, Options(), comp=comp), None)
    T = sum(k for *_, k in start[1])
    better = sequence_optimised(solve_context(problem.ir, task, Options(), comp=comp), T, start)
    assert start_cost(task, better) < start_cost(task, start) - 1e-6

    def sequence(runs):
        return [a for _, a, _, _ in sorted(runs, key=lambda r: r[0]) if not comp.compressible[a]]

    assert sequence(better[1]) == sequence(start[1])
    x, steps = expand(task, better[0][0], better[1])
    plan = build_plan(task, x, steps, status="feasible", objective=steps_cost(task, x, steps))
    assert len(plan.steps) <= T and validate(problem.ir, plan).valid



def test_fixed_horizon_in_paper_mode_matches_the_full_model():
    problem = two_boxes()
    T = solve(problem, order="fixed").horizon + 2
    full = solve(problem, order="fixed", horizon=T, skeleton=False)
    plan = solve(problem, order="fixed", horizon=T)
    assert plan.status == full.status == "optimal" and plan.valid
    assert "fixed by the caller" in plan.horizon_reason
    # the same optimum: compared after cvxpy's re-solve of each plan's own actions (the cross-check),
    # since SCIP meets the tangent place guards to its feasibility tolerance, and its two objectives
    # differed by 1.4e-5 (relative) where the polished ones were equal
    polished = plan.checks["polish_objective"], full.checks["polish_objective"]
    assert abs(polished[0] - polished[1]) <= 1e-5 * polished[1]
    assert abs(plan.objective - full.objective) <= 5e-5 * full.objective


def _names(task, group):
    return sorted(task.actions[a].name for a in group)


def test_schema_skeletons_of_a_free_order_group_the_boxes():
    """Two boxes, free order: every plan with 4 non-motion actions is pick, place, pick, place, boxes free;
    longer plans (a box laid and fetched again) have their own skeletons, 2 actions apart."""
    task = ground(two_boxes().ir)
    comp, _ = analyse(task)
    sks = schema_skeletons(task, comp, "free", 10)
    assert sorted(sks) == [4, 6, 8, 10]
    picks, carries, places = ["pick(b1)", "pick(b2)"], ["move_holding(b1)", "move_holding(b2)"], \
        ["place(b1)", "place(b2)"]
    assert [(_names(task, g), required) for g, required in sks[4].levels] == [
        (["move"], False), (picks, True), (carries, False), (places, True),
        (["move"], False), (picks, True), (carries, False), (places, True), (["move"], False)]
    assert schema_skeletons(task, comp, "free", 3) == {}  # no plan has 3 or fewer


def _skeleton_model(task, comp, T, levels, **kw):
    """The encoding of a skeleton's levels at horizon T, on the small numpy graph the random problems use."""
    from gtpmip.solve.model.encode import Encoding
    from gtpmip.solve.model.graphs import compressed_graph
    from gtpmip.solve.options import Options

    graph = compressed_graph(task, comp, T, Options(max_levels=12, backend="numpy"))
    return Encoding(task, graph, T, "problem", comp, len(levels), "free", None, levels, **kw)


def _skeleton_optimum(enc) -> float:
    """Its optimum, at the solver's feasibility tolerance (asserted optimal)."""
    from gtpmip.solve.backend.scip_run import SCIP_SETTINGS

    enc.model.setParam("numerics/feastol", SCIP_SETTINGS["numerics/feastol"])
    enc.model.optimize()
    assert enc.model.getStatus() == "optimal"
    return enc.model.getObjVal()


MULTI_BOX_SEEDS = [s for s in HYBRID_SEEDS if len(random_hybrid(s).ir.objects) > 1][:5]


@pytest.mark.parametrize("seed", MULTI_BOX_SEEDS)
def test_counted_groups_and_hull_cuts_keep_the_schema_optimum(seed):
    """The cuts are valid: the shortest schema skeleton's optimum is the same with and without them
    (1e-4: at SCIP's tolerance the two models' incumbents sit differently near tangent points), and
    never below the full problem's optimum (the skeleton is a restriction)."""
    problem = random_hybrid(seed)
    full = solve(problem, max_levels=12, backend="numpy")
    assert full.status == "optimal", full.message
    task = ground(problem.ir)
    comp, _ = analyse(task)
    sks = schema_skeletons(task, comp, "free", full.horizon)
    sk = sks[min(sks)]
    values = [_skeleton_optimum(_skeleton_model(task, comp, full.horizon, sk.levels, hull=hull))
              for hull in (True, False)]
    assert abs(values[0] - values[1]) <= 1e-4 * max(1.0, values[1]), values
    assert min(values) >= full.objective - 1e-5 * max(1.0, full.objective)


def test_free_order_start_goes_through_the_schema_skeleton():
    """Three boxes onto the I from paper mode's plan: the schema model (each box once, any order) is
    solved to optimality within the solve and the returned plan costs no more than its plan (up to
    1e-5: the full model, at a tighter feasibility tolerance, re-solves the start it is given)."""
    paper = solve(letter_task("i3", paper_boxes(3), LETTER_I, fixed_slots=True), order="fixed", time_limit=30)
    plan = solve(letter_task("i3", paper_boxes(3), LETTER_I), start=paper, time_limit=30)
    record = plan.checks["schema_skeleton"]
    assert record["non_motion_actions"] == 6 and record["status"] == "optimal"
    assert record["bound"] <= record["objective"] * (1 + 1e-5)
    assert plan.valid and plan.objective <= record["objective"] * (1 + 1e-5) <= paper.objective


def test_paper_mode_returns_the_count_models_plan_when_no_time_is_left_for_the_objective(monkeypatch):
    """Past the deadline after the count model, the objective's model (as large) is not even built:
    30 boxes at time_limit=10 spent 8.5 s more on it and then returned the count model's plan anyway.
    (Without the rounded plan or the goal-by-goal one, either of which would otherwise be the answer
    before the count model is solved.)"""
    from gtpmip.solve.policy import models
    from gtpmip.solve.policy import runs as solver
    from gtpmip.solve.policy.models import Guide

    objectives = []

    def spy(ctx, spec, deadline, guide=None):
        objectives.append(spec.objective)
        return run(ctx, spec, deadline, Guide() if guide is None else guide)

    run = models.run
    monkeypatch.setattr(models, "run", spy)
    monkeypatch.setattr(solver, "rounded_plan", lambda *args: None)
    monkeypatch.setattr(solver.starts, "goal_by_goal", lambda *args: None)
    problem = letter_task("i3", paper_boxes(3), LETTER_I, fixed_slots=True)
    plan = solve(problem, order="fixed", time_limit=0.01)  # SCIP still gets its one second: a plan
    assert objectives == ["count"]
    assert plan.valid and plan.status == "time_limit" and plan.steps
    assert plan.message.startswith("time limit reached before the objective"), plan.message
    full = solve(problem, order="fixed", time_limit=60)
    assert full.status == "optimal" and full.horizon == plan.horizon
    assert full.objective <= plan.objective


@pytest.mark.parametrize("fixed_slots", [False, True])
def test_without_a_rounded_plan_the_goal_by_goal_plan_starts_the_count_model(fixed_slots, monkeypatch):
    """Where the relaxed run lengths give no plan (slots free: which point of the letter each box goes
    to is still a choice there), the goal-by-goal plan is the first plan, and the count model is built
    again with it as its start; the answer is the same optimum as without that start, at the same
    horizon (30 boxes of task 2, slots free, had no plan at all at ``time_limit=60``)."""
    from gtpmip.solve.policy import models
    from gtpmip.solve.policy import runs as solver
    from gtpmip.solve.policy.models import Guide

    problem = letter_task("i3", paper_boxes(3), LETTER_I, fixed_slots=fixed_slots)
    plain = solve(problem, order="fixed", time_limit=60)
    calls = []

    def spy(ctx, spec, deadline, guide=None):
        guide = Guide() if guide is None else guide
        if not guide.small:  # not a goal-by-goal stage
            calls.append((spec.objective, guide.start is not None))
        return run(ctx, spec, deadline, guide)

    run = models.run
    monkeypatch.setattr(models, "run", spy)
    monkeypatch.setattr(solver, "rounded_plan", lambda *args: None)
    plan = solve(problem, order="fixed", time_limit=60)
    assert calls[:2] == [("count", False), ("count", True)] and calls[2][1], calls
    assert plan.valid and plan.status == "optimal" == plain.status and plan.horizon == plain.horizon
    assert plan.objective == pytest.approx(plain.objective, rel=1e-6)


def _rounded_plans(monkeypatch):
    """Every plan :func:`gtpmip.solve.policy.rounding.rounded_plan` gives during the solves that follow (None where it
    gives none), with the runs it rounded."""
    from gtpmip.solve.policy import runs as solver

    got = []

    def spy(*args):
        result = rounded(*args)
        got.append(result)
        return result

    rounded = solver.rounded_plan
    monkeypatch.setattr(solver, "rounded_plan", spy)
    return got


ROUNDED_CASES = [(f"hybrid {s}", lambda s=s: random_hybrid(s), dict(max_levels=12, backend="numpy"))
                 for s in HYBRID_SEEDS[:8]] + [
    ("two boxes", two_boxes, {}),
    ("three boxes on the I", lambda: letter_task("i3", paper_boxes(3), LETTER_I, fixed_slots=True), {})]


@pytest.mark.parametrize("name, make, options", ROUNDED_CASES, ids=[c[0] for c in ROUNDED_CASES])
def test_rounded_run_lengths_give_a_valid_plan_no_shorter_than_the_fewest_steps(name, make, options, monkeypatch):
    """The first plan of a forced sequence (its count model with continuous run lengths, each rounded up)
    validates on its own, and its horizon lies between the fewest unit steps and that plus one per run
    (the relaxed optimum is at most the fewest, and rounding adds less than one step to a run).  With
    lengths rounded to the nearest integer instead, the plans of hybrid 24 and of three boxes break
    a velocity bound and none is given."""
    from gtpmip.solve.plan.validate import validate

    got = _rounded_plans(monkeypatch)
    problem = make()
    fewest = solve(problem, order="fixed", **options)  # its horizon: the fewest unit steps
    assert fewest.status == "optimal" and len(got) == 1 and got[0] is not None, "the relaxation gave no plan"
    (_, runs), plan = got[0]
    assert validate(problem.ir, plan).valid
    comp, _ = analyse(ground(problem.ir))
    moves = sum(1 for _, a, _, _ in runs if comp.compressible[a])
    assert fewest.horizon <= plan.horizon <= fewest.horizon + moves, (plan.horizon, fewest.horizon, moves)


def test_paper_mode_returns_the_rounded_plan_when_the_count_model_gives_none(monkeypatch):
    """A solve stopped (here: the stop a Ctrl-C sets) after the rounded plan and before the count model
    has one returns the rounded plan, valid, never shorter than the optimum's horizon."""
    from gtpmip.solve.policy import runs as solver

    def stopped(task, ir, enc, deadline, stop):
        result = rounded(task, ir, enc, deadline, stop)
        stop.set()
        return result

    rounded = solver.rounded_plan
    monkeypatch.setattr(solver, "rounded_plan", stopped)
    problem = letter_task("i3", paper_boxes(3), LETTER_I, fixed_slots=True)
    plan = solve(problem, order="fixed", time_limit=60)
    assert plan.valid and plan.status == "time_limit" and plan.steps and plan.bound is None
    assert plan.message == "stopped by the user (Ctrl-C): the best plan found by then", plan.message
    assert "rounded up" in plan.horizon_reason
    monkeypatch.undo()
    full = solve(problem, order="fixed", time_limit=60)
    assert full.status == "optimal" and full.horizon <= plan.horizon


def test_past_the_time_limit_the_rounded_plan_is_the_answer_and_the_count_model_is_not_solved():
    """30 boxes at time_limit=3 returned at 4.9 s: the rounded plan came at 3.9 s, and SCIP still had
    its one second on the count model, which found nothing in it."""
    problem = letter_task("i3", paper_boxes(3), LETTER_I, fixed_slots=True)
    plan = solve(problem, order="fixed", time_limit=0.01)
    assert plan.valid and plan.status == "time_limit" and plan.steps and plan.bound is None
    assert plan.message.startswith("time limit reached before the count model found a plan"), plan.message
    assert plan.timing_s["solve"] == 0.0  # SCIP never ran on the count model


def test_a_cheaper_polish_of_the_same_actions_replaces_the_plan(monkeypatch, caplog):
    """The cross-check returns cvxpy's plan where it is cheaper beyond POLISH_TOL (paper mode on 19 and
    30 boxes: SCIP's optimum was 2.6e-5 and 1.5e-5 dearer): the same actions, validated, its bound
    lowered to its cost, and a warning where it lies below the MICP's bound.  The rounded plan, whose
    continuous part minimised the steps and not the cost, stands in for a MICP plan short of its optimum."""
    import logging

    from gtpmip.solve.plan.validate import validate

    got = _rounded_plans(monkeypatch)
    problem = letter_task("i3", paper_boxes(3), LETTER_I, fixed_slots=True)
    solve(problem, order="fixed", time_limit=60)
    plan = got[0][1]
    plan.status, plan.bound = "optimal", plan.objective  # as if SCIP had proven it
    task = ground(problem.ir)
    with caplog.at_level(logging.WARNING, logger="gtpmip"):
        better = answer.cross_check(task, problem.ir, plan)
    assert better is not plan and better.objective < plan.objective * (1 - 1e-3)
    assert validate(problem.ir, better).valid and better.valid
    assert [s.action for s in better.steps] == [s.action for s in plan.steps] and better.horizon == plan.horizon
    assert better.status == "optimal" and better.bound == better.objective and better.gap == 0
    assert better.checks["polished_from"] == plan.objective
    assert "SCIP's bound" in caplog.text and "numerically off" in caplog.text


@pytest.mark.parametrize("seed", MULTI_BOX_SEEDS[:3])
def test_a_sequence_model_has_constant_atoms_and_the_brute_force_optimum_of_its_sequence(seed):
    """A sequence's model fixes every atom (each level's action is forced, or a motion that keeps its
    atoms), so it has no atom binaries; its optimum is brute force's where the sequence is the one
    brute force's optimum takes (the model is then a restriction that holds the optimum)."""
    from gtpmip.solve.model.skeleton import skeleton_along

    from .brute import brute_force

    problem = random_hybrid(seed)
    full = solve(problem, max_levels=12, backend="numpy")
    assert full.status == "optimal", full.message
    task = ground(problem.ir)
    comp, _ = analyse(task)
    best, seq, _ = brute_force(task, full.horizon)
    sk = skeleton_along(task, comp, [a for _, a in seq if not comp.compressible[a]])
    enc = _skeleton_model(task, comp, full.horizon, sk.levels)
    assert not [v.name for v in enc.model.getVars() if v.name.startswith("p_")]
    value = _skeleton_optimum(enc)
    assert abs(value - best) <= 1e-5 * max(1.0, best), (value, best, seq)


def _digit_task(name):
    from gtpmip.examples.digit.tasks import TASKS

    return TASKS[name]().problem


@pytest.mark.parametrize("make", [lambda s=s: random_hybrid(s) for s in range(12)] + [
    lambda: _digit_task("table_serving")])
@pytest.mark.parametrize("at_least", [0, 3])
def test_the_fewest_actions_skeleton_holds_every_sequence_of_its_length_and_no_more(make, at_least):
    """Against every symbolically valid sequence (brute force): the skeleton's length is the fewest
    actions of any of them from ``at_least`` on, and level i's group is exactly their i-th actions."""
    task = ground(make().ir)
    sk = fewest_actions_skeleton(task, "free", at_least, 7)
    seqs = [seq for seq in symbolic_sequences(task, 7) if len(seq) >= at_least]
    if not seqs:
        assert sk is None
        return
    fewest = min(len(seq) for seq in seqs)
    assert sk is not None and len(sk.levels) == fewest
    shortest = [seq for seq in seqs if len(seq) == fewest]
    for i, (group, required) in enumerate(sk.levels):
        assert required and set(group) == {seq[i] for seq in shortest}


def test_a_digit_task_is_solved_on_its_fewest_actions_skeleton_with_the_full_model_s_optimum():
    """The skeleton's model (groups, each item's pick counted once, each group's hull with its
    effects) has the full model's optimum, and its root bound is most of it: without the effects in
    the hull the stance after a fractional pick stayed where it was (root bound 0.66 of 5.65)."""
    problem = _digit_task("shelf_stocking")
    plan = solve(problem, time_limit=60)
    full = solve(problem, time_limit=60, skeleton=False)
    assert plan.status == full.status == "optimal" and plan.valid
    assert plan.objective == pytest.approx(full.objective, rel=1e-6)
    assert plan.horizon == full.horizon == 8
    assert "the fewest of any path over the task's atoms" in plan.horizon_reason
    task = ground(problem.ir)
    sk = fewest_actions_skeleton(task, "free", 0, 8)
    enc = Encoding(task, build_graph(task, max_levels=8, backend="numpy"), 8, skeleton=sk.levels)
    enc.model.setParam("limits/nodes", 1)
    enc.model.setHeuristics(SCIP_PARAMSETTING.OFF)
    enc.model.optimize()
    assert enc.model.getDualbound() >= 0.9 * plan.objective, enc.model.getDualbound()
