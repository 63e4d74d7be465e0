"""Compressed motion: the same optimum as the unit-step encoding, plans expanded to unit steps, paper mode."""

from __future__ import annotations

import numpy as np
import pytest

import gtpmip
from gtpmip.dsl import Domain, delta, sum_squares
from gtpmip.examples.warehouse.tasks import LETTER_I, letter_task, paper_boxes, slots, two_boxes
from gtpmip.hfg.ground import ground
from gtpmip.hfg.landmarks import action_landmarks
from gtpmip.solve import options, solve
from gtpmip.solve.backend import scip_run
from gtpmip.solve.model.compress import budget_bounds, analyse, expand, length, runs_of, start_cost
from gtpmip.solve.policy import starts
from gtpmip.solve.policy.context import Budget, solve_context

from .conftest import shared_path
from .generators import compressible_seeds, random_hybrid


def _rel(a: float, b: float) -> float:
    return abs(a - b) / max(1.0, abs(b))


def test_warehouse_moves_compress_and_pick_place_do_not():
    task = ground(two_boxes().ir)
    comp, why = analyse(task)
    assert comp is not None, why
    names = {a.name for a, f in zip(task.actions, comp.compressible) if f}
    assert names == {"move", "move_holding(b1)", "move_holding(b2)"}
    assert comp.stage_rows.shape == (2, task.n_state)


def _line_domain(stage, jump: bool = False):
    """x moved by bounded steps; ``jump``: also an action that sets x to [9, 9] in one step."""
    d = Domain("line")
    x = d.variable("x", shape=2)
    ready = d.predicate("ready")

    @d.action
    def step(a):
        v = a.control("v", shape=2, lower=-1.0, upper=1.0)
        a.requires(ready)
        a.sets(x, x + v)

    if jump:
        @d.action
        def leap(a):
            a.requires(ready)
            a.sets(x, x * 0.0 + 9.0)

    p = d.problem("line")
    p.init(ready, x == [0.0, 0.0])
    p.goal(x == [3.0, 0.0])
    p.minimize(stage(x))
    return p


def test_stage_cost_on_the_state_turns_compression_off():
    comp, why = analyse(ground(_line_domain(lambda x: sum_squares(x)).ir))
    assert comp is None and "increments" in why


def test_a_run_costs_the_square_of_its_length_over_its_duration():
    problem = _line_domain(lambda x: sum_squares(delta(x)))
    for T in (3, 4, 6):
        plan = solve(problem, horizon=T)
        assert plan.status == "optimal" and plan.valid
        assert len(plan.steps) == T  # one run of T equal unit steps
        assert plan.objective == pytest.approx(9.0 / T, rel=1e-6)
    assert solve(problem).horizon == 3  # the fewest unit steps: |3| / 1 per step


HYBRID_SEEDS = compressible_seeds(14)
EXACT_SEEDS = HYBRID_SEEDS[:3]  # with as many runs as unit steps (slower), on a few


@pytest.mark.parametrize("seed", HYBRID_SEEDS)
def test_compressed_optimum_equals_unit_step_optimum(seed):
    """Same optimal objective (1e-5 relative: "optimal" is a proven 1e-5 gap) at the same horizons."""
    problem = random_hybrid(seed)
    unit = solve(problem, max_levels=8, backend="numpy", compress=False)
    if unit.objective is None:
        assert solve(problem, max_levels=8, backend="numpy").objective is None
        return
    assert solve(problem, max_levels=8, backend="numpy").horizon == unit.horizon  # the fewest unit steps
    slots = [0] + ([unit.horizon] if seed in EXACT_SEEDS else [])  # extra runs: >= T runs is exact
    for T in (unit.horizon, unit.horizon + 2):
        ref = solve(problem, horizon=T, max_levels=12, backend="numpy", compress=False)
        for extra in slots:
            plan = solve(problem, horizon=T, max_levels=12, backend="numpy", extra_slots=extra)
            assert plan.valid and plan.status == "optimal", plan.message
            assert _rel(plan.objective, ref.objective) <= 1e-5, (T, extra, plan.table(), ref.table())


def test_two_boxes_same_optimum_compressed_and_not():
    """The same optimum to 1e-6, as cvxpy re-optimises each plan's sequence (the exact value of the plan
    each encoding found); SCIP's own values differ by its tolerances: the compressed model's 7.49987 meets
    a guard to SCIP's feasibility tolerance, the unit one (on its skeleton of 8 actions) gives 7.5000006,
    the exact optimum being 7.4999976."""
    unit = solve(two_boxes(), compress=False)
    runs = solve(two_boxes())
    assert unit.horizon == runs.horizon == 8
    assert _rel(runs.checks["polish_objective"], unit.checks["polish_objective"]) <= 1e-6
    assert _rel(runs.objective, unit.objective) <= 1e-4


def test_expand_and_runs_of_are_inverse():
    task = ground(two_boxes().ir)
    comp, _ = analyse(task)
    move = next(a.index for a in task.actions if a.name == "move")
    pick = next(a.index for a in task.actions if a.name == "pick(b2)")
    runs = [(0, move, np.array([0.0, 3.0]), 2), (1, pick, np.zeros(0), 1), (2, move, np.array([-1.0, 0.0]), 1)]
    states, steps = expand(task, task.init_state, runs)
    assert len(steps) == 4 and [t for t, _, _ in steps] == [0, 1, 2, 3]
    assert np.allclose(steps[0][2], [0.0, 1.5]) and np.allclose(states[2][:2], [0.0, 3.0])
    level_states, back = runs_of(task, comp, task.init_state, steps)
    assert [(a, k) for _, a, _, k in back] == [(move, 2), (pick, 1), (move, 1)]
    assert np.allclose(back[0][2], [0.0, 3.0])
    assert np.allclose(level_states[-1], states[-1])


def test_pick_and_place_of_every_box_are_landmarks():
    task = ground(two_boxes().ir)
    names = sorted(task.actions[a].name for a in action_landmarks(task))
    assert names == ["pick(b1)", "pick(b2)", "place(b1)", "place(b2)"]


def test_slots_lie_on_the_letter_and_apart():
    pts = slots(LETTER_I, 9, 0.5)
    assert all(p[0] == 3.0 and 0.0 <= p[1] <= 5.0 for p in pts)
    assert min(max(abs(a[0] - b[0]), abs(a[1] - b[1])) for i, a in enumerate(pts) for b in pts[i + 1:]) >= 0.5
    with pytest.raises(ValueError, match="room for 11"):
        slots(LETTER_I, 12, 0.5)


def test_paper_mode_orders_the_boxes_and_the_free_plan_is_never_worse():
    boxes = paper_boxes(3)
    paper = solve(letter_task("i3", boxes, LETTER_I, fixed_slots=True), order="fixed", time_limit=60)
    assert paper.status == "optimal" and paper.valid
    picks = [s.args[0] for s in paper.steps if s.action == "pick"]
    assert picks == ["b1", "b2", "b3"]
    final = np.array([paper.final_state[f"pose(b{i})"] for i in (1, 2, 3)])
    assert np.allclose(final, slots(LETTER_I, 3, 0.5), atol=1e-6)
    free = solve(letter_task("i3", boxes, LETTER_I), start=paper, time_limit=10)
    assert free.valid and free.horizon <= paper.horizon
    assert free.objective <= paper.objective + 1e-6


def test_goal_by_goal_plan_is_valid_and_fetches_the_boxes_in_order(monkeypatch):
    """Each box's stage needs only that box's actions: the boxes laid before are fixed, and apart
    within the validator's tolerance (a stage's plan leaves two boxes 0.5 - 1e-7 apart; a tighter
    test called them too close, and from the third box on every stage was solved again with every
    action, 41 s for the first 19 boxes of task 2 against 10 s)."""
    from gtpmip.solve.plan.plan import build_plan
    from gtpmip.solve.plan.validate import objective_value, validate

    stages = []

    def spy(ctx, sub, *args):
        stages.append((len(sub.actions), len(sub.separations[0][0]) if sub.separations else 0))
        return solve_stage(ctx, sub, *args)

    solve_stage = starts.solve_stage
    monkeypatch.setattr(starts, "solve_stage", spy)
    problem = letter_task("i4", paper_boxes(4), LETTER_I)
    task = ground(problem.ir)
    comp, _ = analyse(task)
    states, runs = starts.goal_by_goal(solve_context(problem.ir, task, options.Options(), comp=comp), None)
    x, steps = expand(task, states[0], runs)
    plan = build_plan(task, x, steps, status="feasible",
                      objective=objective_value(task, x, [(t, task.actions[a], u) for t, a, u in steps]))
    assert validate(problem.ir, plan).valid
    assert [s.args[0] for s in plan.steps if s.action == "pick"] == ["b1", "b2", "b3", "b4"]
    own = len([a for a in task.actions if a.args == ("b1",)]) + 1  # with move
    assert stages[:4] == [(own, 0), (own, 2), (own, 3), (own, 4)], stages  # one try each, own actions


def _seven_faked_boxes(monkeypatch, fails=lambda achieved, b: False, clock: list | None = None):
    """Seven boxes of the I, the cheapest-next plan's stages faked: box i costs i + 1, and has no plan
    where ``fails(goal atoms achieved, i)``; each stage moves ``clock[0]`` on by a second.  Returns
    the task and the list of (goal atoms achieved, box priced or None for the last stage) it fills."""
    from gtpmip.solve.policy import greedy

    task = ground(letter_task("i7", paper_boxes(7), LETTER_I).ir)
    box = {int(f): int(task.atoms[f].args[0][1:]) for f in task.goal_pos if not task.init_atoms[f]}
    priced: list[tuple[int, int | None]] = []

    def fake_stage(stages, at, g, deadline):
        if clock is not None:
            clock[0] += 1.0
        priced.append((len(at.achieved), None if g is None else box[g]))
        if g is not None and fails(len(at.achieved), box[g]):
            return None
        return (np.array([at.x]), [], 0.0 if g is None else box[g] + 1.0), None, [], g

    monkeypatch.setattr(greedy, "_stage", fake_stage)
    return task, priced


def _rounds(priced: list) -> list[list]:
    """The boxes priced in each round of a faked seven-box plan (the last round's None: the whole goal)."""
    return [[b for r, b in priced if r == k] for k in range(8)]


def test_the_cheapest_next_plan_prices_every_goal_atom_first_then_the_cheapest_few(monkeypatch):
    """Round one prices all seven boxes; each later round only the CHEAPEST_TRIED (5) cheapest when
    last priced, and more when none of those has a plan.  Stages are faked: box i costs i + 1 each
    time, except that in round two the four cheapest left have no plan."""
    from gtpmip.solve.policy import greedy

    task, priced = _seven_faked_boxes(monkeypatch, lambda achieved, b: achieved == 1 and b <= 5)
    greedy.greedy_plan(task, None, None, None, cheapest=True)
    rounds = _rounds(priced)
    assert rounds[0] == [1, 2, 3, 4, 5, 6, 7]
    assert rounds[1] == [2, 3, 4, 5, 6]  # 2-5 fail, 6 is the first with a plan: 7 is not priced
    assert rounds[2] == [7, 2, 3, 4, 5]  # 7 at its round-one cost, then 2-5, which had no plan last
    assert rounds[3:] == [[3, 4, 5, 7], [4, 5, 7], [5, 7], [7], [None]]
    assert len(priced) == 7 + 5 + 5 + 4 + 3 + 2 + 1 + 1


def test_the_cheapest_next_plan_projects_its_stages_left_from_the_recent_mean():
    """With m goal atoms to go past its first round, pricing c a round, it has min(m, c) +
    min(m - 1, c) + ... + 1 stages and the last one left; it prices as many a round, up to five, as
    end by the deadline at the given mean time (0: not even one a round)."""
    import time

    from gtpmip.solve.policy.greedy import stages_left, tried_within

    assert [stages_left(m) for m in (0, 1, 2, 5, 7)] == [1, 2, 4, 16, 26]
    assert [stages_left(5, c) for c in (1, 2, 3, 4)] == [6, 10, 13, 15]
    now = time.perf_counter()
    # stages of 0.1 s, five goal atoms to go
    assert [tried_within(0.1, 5, now + s) for s in (3.0, 1.55, 1.35, 1.05, 0.7, 0.5)] == [5, 4, 3, 2, 1, 0]
    assert tried_within(0.0, 5, now + 0.1) == 5  # nothing solved yet: nothing to project from
    assert tried_within(0.1, 5, None) == 5


@pytest.mark.parametrize("finish", [True, False])
def test_the_cheapest_next_plan_prices_fewer_a_round_to_end_by_its_deadline(monkeypatch, finish):
    """Each stage takes one second of a fake clock.  Round one prices all seven boxes (7 s); with a
    deadline at 19 s the six left fit at two a round (12 stages), not three (16): each later round
    prices the two cheapest, and the plan ends on time.  With the deadline at 12 s not even one a
    round fits (7 stages, to 14 s): it goes on one a round, within the grace of 20 % (to 14.4 s).
    With the deadline at 11 s (13.2 s) a caller with a start gives it up there; one without goes on."""
    import types

    from gtpmip.solve.policy import greedy

    clock = [0.0]
    task, priced = _seven_faked_boxes(monkeypatch, clock=clock)

    def plan(deadline):
        priced.clear()
        clock[0] = 0.0
        found = greedy.greedy_plan(task, None, None, deadline, cheapest=True, finish=finish)
        return found, _rounds(priced)

    monkeypatch.setattr(greedy, "time", types.SimpleNamespace(perf_counter=lambda: clock[0]))
    found, rounds = plan(19.0)
    assert found is not None and clock[0] <= 19.0
    assert rounds == [[1, 2, 3, 4, 5, 6, 7], [2, 3], [3, 4], [4, 5], [5, 6], [6, 7], [7], [None]]
    one_a_round = [[2], [3], [4], [5], [6], [7], [None]]
    found, rounds = plan(12.0)
    assert found is not None and rounds[1:] == one_a_round and clock[0] == 14.0
    found, rounds = plan(11.0)
    if finish:
        assert found is not None and rounds[1:] == one_a_round
    else:
        assert found is None and len(priced) == 7


def test_goal_by_goal_stages_stop_at_the_stage_gap(monkeypatch):
    """A stage only ranks goal atoms: its models stop within STAGE_GAP (0.1 %), not the optimality
    gap, which took two stages of task 4 from about 1 s to 21 and 24 s.  The plan still validates."""
    from gtpmip.solve.plan.plan import build_plan
    from gtpmip.solve.plan.validate import validate

    gaps = []
    optimize = scip_run.optimize

    def spy(m, stop):
        gaps.append(m.getParam("limits/gap"))
        return optimize(m, stop)

    monkeypatch.setattr(scip_run, "optimize", spy)
    problem = letter_task("i3", paper_boxes(3), LETTER_I)
    task = ground(problem.ir)
    comp, _ = analyse(task)
    found = starts.goal_by_goal(solve_context(problem.ir, task, options.Options(gap=0.0), comp=comp), None,
                                cheapest=True)
    assert gaps and set(gaps) == {scip_run.STAGE_GAP}, gaps
    x, steps = expand(task, found[0][0], found[1])
    plan = build_plan(task, x, steps, status="feasible", objective=start_cost(task, found))
    assert validate(problem.ir, plan).valid


def test_the_cheapest_next_plan_is_given_up_at_its_deadline_only_where_a_start_exists():
    """Past its time share the cheapest-next plan of a caller that holds a start ends at once (None);
    without a start it is finished (past the deadline in the listed order), since it may be the
    only plan there is."""
    import time

    from gtpmip.solve.model.compress import start_cost
    from gtpmip.solve.options import Options
    from gtpmip.solve.plan.plan import build_plan
    from gtpmip.solve.plan.validate import validate
    from gtpmip.solve.policy.starts import better_start, goal_by_goal

    problem = letter_task("i3", paper_boxes(3), LETTER_I)
    task = ground(problem.ir)
    comp, _ = analyse(task)
    start = goal_by_goal(solve_context(problem.ir, task, Options(), comp=comp), None)
    over = time.perf_counter() - 1.0  # the deadline (and so the share) has passed
    late = solve_context(problem.ir, task, Options(), comp=comp)
    late.budget = Budget(over)
    assert goal_by_goal(late, over, cheapest=True, finish=False) is None
    kept, runner_up = better_start(late, start, 10_000)
    assert kept is start and runner_up is None
    finished, runner_up = better_start(late, None, 10_000)
    assert finished is not None and runner_up is None
    x, steps = expand(task, finished[0][0], finished[1])
    plan = build_plan(task, x, steps, status="feasible", objective=start_cost(task, finished))
    assert validate(problem.ir, plan).valid


def test_a_cheapest_next_plan_too_long_for_the_horizon_is_re_timed_into_it():
    """Four boxes of task 3 (the I) goal by goal: 55 unit steps, one past paper mode's horizon of 54.
    Re-timed in its own sequence's model it fits, keeps its non-motion actions and beats paper mode
    (103.33 against 112.81), so it is the free solve's start; the plan validates."""
    from gtpmip.examples.warehouse.tasks import paper_task
    from gtpmip.solve.model.compress import start_cost
    from gtpmip.solve.options import Options
    from gtpmip.solve.plan.plan import build_plan
    from gtpmip.solve.plan.validate import validate
    from gtpmip.solve.policy.order_search import sequence_of
    from gtpmip.solve.policy.starts import better_start, goal_by_goal, read_start

    paper = solve(paper_task(3, boxes=4, fixed_slots=True), order="fixed", time_limit=60)
    problem = paper_task(3, boxes=4)
    task = ground(problem.ir)
    comp, _ = analyse(task)
    start, T = read_start(task, comp, paper)
    alt = goal_by_goal(solve_context(problem.ir, task, Options(), comp=comp), None, cheapest=True)
    assert length(alt[1]) > T
    got, runner_up = better_start(solve_context(problem.ir, task, Options(), comp=comp), start, T, retime=True)
    assert got is not start and length(got[1]) <= T
    assert runner_up is start  # the order search goes on from paper mode's plan where time is left
    assert sequence_of(comp, got) == sequence_of(comp, alt)
    assert start_cost(task, got) < paper.objective - 1e-6
    x, steps = expand(task, got[0][0], got[1])
    assert validate(problem.ir, build_plan(task, x, steps, status="feasible", objective=start_cost(task, got))).valid


def test_dsl_and_hpd_task3_build_the_same_goal_by_goal_plan():
    """The DSL and HPD versions of task 3 are one model: the same deterministic first plan and cost."""
    from gtpmip.examples.warehouse.tasks import paper_task
    from gtpmip.solve.model.compress import start_cost
    from gtpmip.solve.options import Options
    from gtpmip.solve.policy.starts import goal_by_goal

    folder = shared_path("hpd", "paper", "task3")
    costs = []
    for ir in (paper_task(3).ir, gtpmip.load(str(folder / "domain.hpd"), str(folder / "problem.hpd"))):
        task = ground(ir)
        comp, _ = analyse(task)
        start = goal_by_goal(solve_context(ir, task, Options(), comp=comp), None)
        costs.append((length(start[1]), start_cost(task, start)))
    assert costs[0][0] == costs[1][0]
    assert _rel(costs[0][1], costs[1][1]) <= 1e-6, costs


@pytest.mark.parametrize("seed", HYBRID_SEEDS[:12])
def test_budget_bounds_hold_after_any_k_unit_steps(seed):
    """Every entry the compressed graph's state bounds cap for a budget of K unit steps stays inside
    them along random sequences of K steps of any actions (preconditions ignored: a superset of plans),
    controls drawn from their boxes with their ends favoured, where every increment is largest."""
    task = ground(random_hybrid(seed).ir)
    comp, _ = analyse(task)
    K = 7
    lower, upper = budget_bounds(task, comp, K)
    capped = np.flatnonzero(np.isfinite(lower) & ~np.isfinite(task.state_lower)
                            | np.isfinite(upper) & ~np.isfinite(task.state_upper))
    assert capped.size, "a compressible motion leaves some entry capped"
    rng = np.random.default_rng(seed)
    for _ in range(200):
        x = task.init_state.copy()
        for _ in range(K):
            act = task.actions[rng.integers(len(task.actions))]
            lo, hi = np.maximum(act.control_lower, -10.0), np.minimum(act.control_upper, 10.0)  # unbounded: any
            ends = rng.random(act.n_controls) < 0.5
            u = np.where(ends, np.where(rng.random(act.n_controls) < 0.5, lo, hi), rng.uniform(lo, hi))
            z = np.concatenate([np.nan_to_num(x), u])
            nxt = x.copy()
            for col, eff in act.effects:
                nxt[col] = eff.value(z)
            x = nxt
            assert np.all(lower[capped] - 1e-9 <= x[capped]) and np.all(x[capped] <= upper[capped] + 1e-9)


def test_budget_bounds_cap_the_robot_at_k_steps_of_motion():
    """The warehouse robot moves 1.5 per axis per step: within K steps it stays within 1.5 K of its start;
    the boxes, set down where the robot stands, keep their (infinite) bounds."""
    task = ground(two_boxes().ir)
    comp, _ = analyse(task)
    lower, upper = budget_bounds(task, comp, 40)
    robot = [i for i, name in enumerate(task.state_names) if name.startswith("robot")]
    assert np.allclose(lower[robot], task.init_state[robot] - 60) and np.allclose(upper[robot],
                                                                                   task.init_state[robot] + 60)
    boxes = [i for i in range(task.n_state) if i not in robot]
    assert np.all(np.isinf(lower[boxes])) and np.all(np.isinf(upper[boxes]))


def test_an_entry_another_action_also_sets_keeps_its_bounds():
    """A jump (``x := 0 x + 9``, not an increment) takes x far in one step: no budget caps it."""
    p = _line_domain(lambda x: sum_squares(delta(x)), jump=True)
    task = ground(p.ir)
    comp, why = analyse(task)
    assert comp is not None and comp.compressible.tolist() == [True, False], why
    lower, upper = budget_bounds(task, comp, 4)
    assert np.all(np.isinf(lower)) and np.all(np.isinf(upper))
