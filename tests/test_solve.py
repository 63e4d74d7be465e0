"""The MICP: optimal objectives against brute force, horizons, statuses, the paper's serve task, blocks."""

from __future__ import annotations

import csv
import dataclasses
import json
import re

import pytest

import gtpmip
from gtpmip.cli.main import main
from gtpmip.dsl.errors import GtpmipError, OptionError
from gtpmip.examples.warehouse.tasks import LETTER_I, letter_task, paper_boxes, paper_task, serve, two_boxes
from gtpmip.hfg.ground import ground
from gtpmip.solve import options, solve
from gtpmip.solve.backend import scip_run
from gtpmip.solve.options import OPTIMALITY_GAP
from gtpmip.solve.plan.plan import Plan
from gtpmip.solve.plan.validate import validate
from gtpmip.solve.policy import models, starts
from gtpmip.solve.policy.answer import model_or_start
from gtpmip.solve.policy.context import solve_context
from gtpmip.solve.policy.models import BUILD_GRACE, Guide, ModelSpec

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


@pytest.mark.parametrize("seed", range(50))  # 70 took 343 s of the suite's 1120 s on two workers (581 s)
def test_hybrid_optimum_equals_brute_force(seed):
    problem = random_hybrid(seed)
    plan = solve(problem, max_levels=8, backend="numpy")  # small graphs: no JAX compile per problem
    task = ground(problem.ir)
    if plan.objective is None:
        best = brute_force(task, 6).objective
        assert best is None, f"brute force found {best} but the solver said: {plan.message}"
        return
    assert plan.valid and plan.status == "optimal"
    best, seq, shortest = brute_force(task, plan.horizon)
    assert best is not None
    assert _rel(plan.objective, best) <= 1e-5, (plan.table(), best, seq)
    _polish_agrees(plan)
    assert shortest == plan.horizon  # the horizon is the smallest feasible one


@pytest.mark.parametrize("seed", range(50))
def test_symbolic_optimum_equals_breadth_first_search(seed):
    problem = random_symbolic(seed)
    task = ground(problem.ir)
    expected = shortest_symbolic(task, 12)
    plan = solve(problem, max_levels=12, backend="numpy")
    if expected is None:  # none within 12 levels: proven unsolvable, or the graph stopped at its limit
        assert plan.objective is None
        assert plan.status == "infeasible" or (plan.status == "error" and "max_levels=12" in plan.message)
        return
    assert plan.valid and plan.status == "optimal"
    assert len(plan.steps) == expected == plan.objective


def test_serve_task_of_the_paper():
    d = shared_path("hpd", "paper", "serve", "domain.hpd")
    plan = solve(gtpmip.load(str(d), str(d).replace("domain", "problem")))
    assert plan.status == "optimal" and plan.valid
    assert [s.action for s in plan.steps][:1] == ["move"]
    assert plan.final_state["xb1"] == pytest.approx(2.0, abs=1e-6)
    _polish_agrees(plan)


def test_dsl_serve_matches_hpd_serve():
    d = shared_path("hpd", "paper", "serve", "domain.hpd")
    hpd = solve(gtpmip.load(str(d), str(d).replace("domain", "problem")))
    mine = serve().solve()
    # the same IR; SCIP meets the tangent reach guards to 1e-8, which moves the optimum like sqrt(1e-8)
    assert mine.objective == pytest.approx(hpd.objective, rel=1e-4)
    assert mine.horizon == hpd.horizon


def test_two_box_warehouse_problem():
    plan = two_boxes().solve()
    # SCIP's gap limit: over the one order of first picks left, the root's bound is within it
    assert plan.status == "optimal" and plan.valid and plan.gap is not None and plan.gap <= OPTIMALITY_GAP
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
    plan = solve(gtpmip.load(str(domain), str(problem)), time_limit=120)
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


@pytest.mark.parametrize("T", [8, 11])
def test_a_fixed_horizon_is_solved_from_the_first_plan_with_the_order_search(T):
    """horizon=T gets the policy's first plan, order search and proof at T (it was one lone model:
    four boxes of task 2 at horizon 50 had no plan at time_limit=60); the optimum is the
    uncompressed model's at T, and one step below the fewest there is none."""
    plan = two_boxes().solve(horizon=T)
    ref = two_boxes().solve(horizon=T, compress=False)
    assert plan.status == "optimal" and plan.horizon == T and "first_plan" in plan.timing_s
    assert "order_search" in plan.checks and validate(two_boxes().ir, plan).valid
    # the unit-step model's optimum at horizon 11 lies 6e-5 above (SCIP's tolerances on 11 steps of cones)
    assert plan.objective == pytest.approx(ref.objective, rel=1e-4)
    below = two_boxes().solve(horizon=7)
    assert below.status == "infeasible" and "none within the horizon 7" in below.message


def test_a_fixed_horizon_the_goal_by_goal_plan_misses_starts_from_the_plan_in_the_goals_order():
    """Two boxes of task 2 at their fewest 22 steps: the goal-by-goal plan takes more, so the plan with
    the goal's order fixed is the start, without the count model proving its steps the fewest (four
    boxes at 46 spent the whole 60 s there)."""
    plan = solve(paper_task(2, boxes=2), horizon=22, time_limit=120)
    assert plan.status == "optimal" and plan.horizon == 22 and "the goal's order fixed does" in plan.horizon_reason
    assert "first_plan" in plan.timing_s and validate(paper_task(2, boxes=2).ir, plan).valid
    # the unit-step model (compress=False) at horizon 22 gives 45.71588 in 59 s: too slow to run here
    assert plan.objective == pytest.approx(45.71588, rel=1e-4)


def test_hpdjl_example_is_infeasible_with_a_reason():
    d = shared_path("hpd", "hpdjl-example", "domain.hpd")
    plan = solve(gtpmip.load(str(d), str(d).replace("domain", "problem")))
    assert plan.status == "infeasible" and plan.objective is None
    assert "6xr" in plan.message or "6*xr" in plan.message or "xr" in plan.message


@pytest.mark.parametrize("boxes", [0, 1])
def test_a_separation_over_fewer_than_two_objects_holds_no_pairs(boxes):
    """``--boxes 0`` ended in an IndexError in the cvxpy cross-check (a separation of no objects had no
    columns).  With no box the robot only goes from (0.1, 0.1) to (1, 6): 4 steps at 1.5 per axis,
    least cost |(0.9, 5.9)|^2 / 4."""
    plan = letter_task(f"i{boxes}", paper_boxes(boxes), LETTER_I).solve(time_limit=60)
    assert plan.valid and plan.status == "optimal"
    if boxes == 0:
        assert plan.horizon == 4 and plan.objective == pytest.approx((0.9 ** 2 + 5.9 ** 2) / 4, rel=1e-6)


def _far_box(x: float, y: float = 1.0, speed: float | None = None):
    """The README's one-box problem with the box at (x, y): the robot needs about x / 1.5 steps, or
    |(x, y)| / speed where its speed is bounded too."""
    wh = gtpmip.Domain("warehouse")
    Box = wh.type("box")
    handempty, holding = wh.predicate("handempty"), wh.predicate("holding", Box)
    robot, pose = wh.variable("robot", shape=2), wh.variable("pose", Box, shape=2)

    @wh.action
    def move(a):
        v = a.control("v", shape=2, lower=-1.5, upper=1.5)
        a.requires(handempty, *([] if speed is None else [gtpmip.sum_squares(v) <= speed ** 2]))
        a.sets(robot, robot + v)

    @wh.action
    def pick(a, b: Box):
        a.requires(handempty, gtpmip.sum_squares(robot - pose[b]) <= 0.25)
        a.causes(holding(b), ~handempty)

    p = wh.problem("far-box")
    b1, = p.objects(Box, "b1")
    p.init(handempty, robot == [0, 0], pose[b1] == [x, y])
    p.goal(holding(b1))
    p.minimize(gtpmip.sum_squares(gtpmip.delta(robot)))
    return p


def test_a_graph_stopped_at_max_levels_is_no_proof_and_says_how_to_search_further():
    short = solve(_far_box(30.0), max_levels=8, backend="numpy")
    assert short.objective is None and short.status == "error"
    assert "max_levels=8 (not proven unsolvable)" in short.message and "--max-levels" in short.message
    plan = solve(_far_box(30.0), backend="numpy")
    D = (30.0 ** 2 + 1) ** 0.5 - 0.5  # to the edge of the reach disc, in 20 equal steps of at most 1.5
    assert plan.status == "optimal" and plan.horizon == 21 and _rel(plan.objective, D ** 2 / 20) <= 1e-5


def test_no_plan_within_max_levels_steps_is_no_proof_where_the_graph_reached_the_goal_sooner():
    """The graph's boxes let the robot move 1.5 per axis, its speed is 1: the graph reaches the box at
    (30, 30) at level 20, a plan needs 42 steps.  With max_levels=35 the sequence's model at 35 steps
    has no plan, which was reported "infeasible"."""
    short = solve(_far_box(30.0, 30.0, speed=1.0), max_levels=35, backend="numpy")
    assert short.objective is None and short.status == "error"
    assert "up to 35 unit steps (not proven unsolvable" in short.message
    plan = solve(_far_box(30.0, 30.0, speed=1.0), backend="numpy")
    D = 30.0 * 2 ** 0.5 - 0.5
    assert plan.status == "optimal" and plan.horizon == 43 and _rel(plan.objective, D ** 2 / 42) <= 1e-5


def test_a_start_that_is_not_a_plan_of_the_problem_is_refused_with_its_errors():
    """A plan of another problem (task 3's first two boxes) given as two_boxes' start was read from its
    own initial state, and two_boxes was solved at its horizon without a word."""
    problem = two_boxes()
    plan = solve(problem, order="fixed", time_limit=30)
    other = plan.to_dict()
    other["initial_state"]["pose(b1)"] = [-1.0, -7.0]
    with pytest.raises(GtpmipError, match=r"not a valid plan of problem 'two_boxes':\n  initial state: "
                                          r"initial 'pose\(b1\)\[0\]' is -1, the problem gives 1"):
        solve(problem, start=other, time_limit=30)
    assert solve(problem, start=plan, time_limit=30).objective <= plan.objective * (1 + 1e-6)


def test_cli_solve_writes_a_plan_that_validates(tmp_path, capsys):
    d = shared_path("hpd", "paper", "serve", "domain.hpd")
    p = str(d).replace("domain", "problem")
    out = tmp_path / "plan.json"
    assert main(["solve", str(d), p, "--json", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "optimal" in text and "horizon" in text
    plan = Plan.from_dict(json.loads(out.read_text()))
    assert validate(gtpmip.load(str(d), p), plan).valid
    assert main(["validate", str(d), p, str(out)]) == 0


def test_a_start_plan_is_read_from_its_json_file_by_the_cli_and_by_solve(tmp_path, capsys):
    """``gtpmip solve --start PLAN.json`` and ``solve(start=path)``: the plan's horizon, never a dearer plan;
    a file that cannot be read is refused by name before anything is solved."""
    from gtpmip.solve.plan.plan import PlanFormatError

    d = shared_path("hpd", "paper", "serve", "domain.hpd")
    p = str(d).replace("domain", "problem")
    first, again, missing = tmp_path / "plan.json", tmp_path / "again.json", tmp_path / "missing.json"
    assert main(["solve", str(d), p, "--json", str(first), "--quiet", "--time-limit", "30"]) == 0
    assert main(["solve", str(d), p, "--start", str(first), "--json", str(again), "--quiet"]) == 0
    a, b = json.loads(first.read_text()), json.loads(again.read_text())
    assert b["horizon"] == a["horizon"] and b["objective"] <= a["objective"] * (1 + 1e-9)
    assert solve(gtpmip.load(str(d), p), start=first).horizon == a["horizon"]
    with pytest.raises(PlanFormatError, match="missing.json: cannot read the plan"):
        solve(gtpmip.load(str(d), p), start=missing)
    capsys.readouterr()
    assert main(["solve", str(d), p, "--start", str(missing), "--quiet"]) == 2
    assert "missing.json: cannot read the plan" in capsys.readouterr().err


@pytest.mark.parametrize("problem", ["domain.hpd", None, 3])
def test_solve_names_what_it_takes_when_given_something_else(problem):
    """A file name was an AttributeError ('str' object has no attribute 'domain') from inside grounding."""
    with pytest.raises(GtpmipError, match=r"solve\(\) takes a DSL Problem or a ProblemIR \(gtpmip.load"):
        solve(problem)


def test_the_cli_solves_in_the_declared_order_with_order_fixed(tmp_path, capsys):
    d = shared_path("hpd", "paper", "serve", "domain.hpd")
    out = tmp_path / "plan.json"
    assert main(["solve", str(d), str(d).replace("domain", "problem"), "--order", "fixed", "--json", str(out),
                 "--quiet"]) == 0
    plan = json.loads(out.read_text())
    assert "in one order (pick(b1), place(b1), pick(b2), place(b2))" in plan["horizon_reason"]
    handled = [(s["action"], s["args"]) for s in plan["steps"] if s["action"] in ("pick", "place")]
    assert handled == [("pick", ["b1"]), ("place", ["b1"]), ("pick", ["b2"]), ("place", ["b2"])], handled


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


@pytest.mark.parametrize("option, value, fragment", [
    ("disc_sides", 2, "at least 3 sides"), ("jobs", 0, "at least one model"),
    ("time_limit", 0, "a number above 0 (None: no limit)"),  # was read as no limit
    ("time_limit", -5.0, "a number above 0"), ("horizon", -1, "an integer of at least 0"),
    ("horizon", 2.5, "an integer of at least 0"), ("extra_levels", -2, "an integer of at least 0"),
    ("threads", 0, "an integer of at least 1"), ("max_levels", 0, "an integer of at least 1"),
    ("gap", -1, "a number of at least 0"),  # was SCIP's own error, printed on stderr
    ("order", "random", "one of 'free', 'fixed'"),  # was solved as a free order
    ("backend", "torch", "one of 'auto', 'jax', 'numpy'")])
def test_an_option_out_of_range_is_refused_by_name_before_anything_is_solved(option, value, fragment):
    with pytest.raises(OptionError, match=f"^{option}={value!r}: .*" + re.escape(fragment)):
        two_boxes().solve(**{option: value})


@pytest.mark.parametrize("given, near", [("time_limt", "time_limit"), ("maxlevels", "max_levels"),
                                         ("handle_sigint_", "handle_sigint"), ("warp_speed", None)])
def test_a_misspelt_option_is_refused_with_the_nearest_name(given, near):
    """``solve(p, time_limt=60)`` was Python's ``TypeError: Options.__init__() got an unexpected keyword
    argument``; it is an OptionError naming the option, the nearest one, and the options there are."""
    with pytest.raises(OptionError) as raised:
        solve(two_boxes(), **{given: 60})
    text = str(raised.value)
    assert text.startswith(f"solve(): no option {given!r}") and "the options are horizon, " in text
    assert (f"did you mean {near!r}?" in text) if near else "did you mean" not in text


def test_the_cli_prints_an_option_error_without_a_traceback(capsys):
    d = shared_path("hpd", "paper", "serve", "domain.hpd")
    assert main(["solve", str(d), str(d).replace("domain", "problem"), "--gap", "-1"]) == 2
    assert capsys.readouterr().err.strip() == "error: gap=-1.0: a relative gap, a number of at least 0 (None: SCIP's own)"


@pytest.mark.parametrize("args, fragment", [
    (["--time-limit", "0"], "argument --time-limit: 0: a time limit is a positive number of seconds"),
    (["--time-limit", "inf"], "argument --time-limit: inf: a time limit is a positive number of seconds"),
    (["--json", "{missing}/plan.json"], "argument --json: no folder {missing} to write plan.json in"),
    (["--png", "{tmp}"], "argument --png: {tmp} is a folder, not a file")])
def test_the_cli_refuses_a_time_limit_or_an_output_path_before_reading_anything(args, fragment, tmp_path, capsys):
    """Before the files are read or a solve of minutes runs (a missing folder for --json ended in a
    traceback after the solve)."""
    fill = dict(missing=tmp_path / "missing", tmp=tmp_path)
    with pytest.raises(SystemExit) as stop:
        main(["solve", "nowhere.hpd", "nowhere.hpd", *[a.format(**fill) for a in args]])
    assert stop.value.code == 2 and fragment.format(**fill) in capsys.readouterr().err


@pytest.mark.parametrize("text, parsed, refused", [("2,3,9", [2, 3, 9], None), ("2,x", None, "'x' is not an integer"),
                                                   ("1,7", None, "7 is not one of 1 to 5")])
def test_a_list_of_choices_is_read_whole_or_refused_by_its_item(text, parsed, refused):
    """``--tasks``, ``--sizes`` of the benchmarks: a bad item named before the first run, not a traceback after it."""
    import argparse

    from gtpmip.cli.args import choices_of

    if refused is None:
        assert choices_of(range(1, 10))(text) == parsed
    else:
        with pytest.raises(argparse.ArgumentTypeError, match=refused):
            choices_of(range(1, 6))(text)


@pytest.mark.parametrize("args, fragment", [
    (["--task", "3", "--boxes", "0"], "--boxes 0: task 3 has 9 boxes; give 1 to 9"),
    (["--task", "2", "--boxes", "31"], "--boxes 31: task 2 has 30 boxes; give 1 to 30"),
    (["--task", "serve", "--boxes", "2"], "--boxes and --mode are for tasks 1-5, not serve"),
    (["--task", "two_boxes", "--mode", "paper"], "--boxes and --mode are for tasks 1-5, not two_boxes"),
    (["--time-limit", "-3"], "argument --time-limit: -3: a time limit is a positive number of seconds"),
    (["--gif", "{missing}/run.gif"], "argument --gif: no folder {missing} to write run.gif in")])
def test_the_warehouse_example_refuses_its_arguments_before_it_solves(args, fragment, tmp_path, capsys):
    from gtpmip.examples.warehouse.run import main as run_example

    with pytest.raises(SystemExit) as stop:
        run_example([a.format(missing=tmp_path / "missing") for a in args])
    assert stop.value.code == 2 and fragment.format(missing=tmp_path / "missing") in capsys.readouterr().err


def test_soplex_tolerance_lines_are_dropped_and_the_rest_of_stderr_kept(capfd):
    import os

    from gtpmip.solve.backend.stderr_filter import soplex_filtered

    with soplex_filtered():
        os.write(2, b"Cannot set feasibility tolerance to small value 1e-11 without GMP - using 1e-10.\n")
        os.write(2, b"incumbent 1.5\n")
        os.write(2, b"Cannot set optimality tolerance to small value 1e-12 without GMP - using 1e-10.\n")
    with soplex_filtered(active=False):
        os.write(2, b"Cannot set feasibility tolerance (verbose keeps it)\n")
    err = capfd.readouterr().err
    assert err == "incumbent 1.5\nCannot set feasibility tolerance (verbose keeps it)\n"


def test_overlapping_stderr_filters_share_one_and_the_last_out_restores_fd_2(capfd):
    """Two models solving in two threads each filter stderr (fd 2 is the process's): the first in
    sets the filter up, the main thread may leave first, and only the last one out takes it down."""
    import os
    import threading

    from gtpmip.solve.backend.stderr_filter import soplex_filtered

    before = os.fstat(2)
    inside, leave = threading.Event(), threading.Event()

    def other() -> None:
        with soplex_filtered():
            os.write(2, b"from the other thread\nCannot set feasibility tolerance to small value 1e-11\n")
            inside.set()
            leave.wait(10)
            os.write(2, b"after the main thread left\n")

    helper = threading.Thread(target=other)
    with soplex_filtered():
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


@pytest.fixture
def ctrl_c():
    """Ctrl-C (SIGINT) as at a terminal: delivered to the main thread, where SCIP and Python catch it,
    with Python's own handler.  A suite started in the background (``pytest &``) inherits SIGINT
    ignored, and there a test waiting for its KeyboardInterrupt waited for ever."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        pytest.skip("a SIGINT is handled in the main thread only, and this test runner is not in it")
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def _press_ctrl_c_in_the_schema_model(monkeypatch):
    """Send the process a real SIGINT from inside SCIP's solve of the schema skeleton's model (the
    main thread's model that offers to the proof's shared incumbent) at its first node after 0.5 s,
    as a user's Ctrl-C would arrive.
    Returns when each model the solve let SCIP solve was handed over (its call of
    :func:`gtpmip.solve.backend.interrupt.optimize`, kept where the call passed the stop's check), and when the solve
    had taken the press (its stop set: a model in the other thread may start between the signal and
    that, before any stop exists).  Not SCIP's own start of the model: one let through just before the
    stop may reach it after the press (a fresh-clone CI run, 12-23), to be stopped at its first event."""
    import os
    import signal
    import threading
    import time

    from gtpmip.solve.backend.scip import SCIP_EVENTTYPE


    started, pressed = [], []
    handed = scip_run.optimize

    def optimize(m, stop):
        t = time.perf_counter()
        let = handed(m, stop)
        if let:
            started.append(t)
        return let

    class Pressing(scip_run._Progress):
        def eventinit(self):
            super().eventinit()
            self.armed = (not pressed and self.live is not None
                          and threading.current_thread() is threading.main_thread())
            if self.armed:
                self.model.catchEvent(SCIP_EVENTTYPE.NODEFOCUSED, self)

        def eventexit(self):
            super().eventexit()
            if self.armed:
                self.model.dropEvent(SCIP_EVENTTYPE.NODEFOCUSED, self)

        def eventexec(self, event):
            if event.getType() != SCIP_EVENTTYPE.NODEFOCUSED:
                return super().eventexec(event)
            if not pressed and self.model.getSolvingTime() > 0.5:
                os.kill(os.getpid(), signal.SIGINT)
                taken = time.perf_counter() + 5.0
                while not self.live.halted and time.perf_counter() < taken:
                    time.sleep(0.001)  # until the solve has taken the press (its watcher thread sets the stop)
                pressed.append(time.perf_counter())

    monkeypatch.setattr(scip_run, "_Progress", Pressing)
    monkeypatch.setattr(scip_run, "optimize", optimize)
    return started, pressed


def test_ctrl_c_in_the_schema_model_ends_the_solve_with_the_best_plan_so_far(monkeypatch, ctrl_c):
    """Four boxes from paper mode's plan take about a minute: the schema model (main thread) beside the
    10-action cutoff model, then the start's own sequence.  A Ctrl-C in the schema model stops it and
    the cutoff model beside, starts no other model, and returns the best plan found by then, valid,
    with status time_limit and a message that says why."""
    import time

    from gtpmip.examples.warehouse.tasks import paper_task

    paper = solve(paper_task(2, boxes=4, fixed_slots=True), order="fixed", time_limit=60)
    started, pressed = _press_ctrl_c_in_the_schema_model(monkeypatch)
    t0 = time.perf_counter()
    plan = solve(paper_task(2, boxes=4), start=paper, time_limit=120, jobs=2, handle_sigint=True)
    # promptly: sooner after the press than the solve had run before it (a fixed 30 s failed at 30.3 s on
    # a slow machine: 22.2 s to the press, 8.1 s after it; without the stop the rest takes minutes there)
    assert pressed and time.perf_counter() - pressed[0] < pressed[0] - t0
    assert all(t < pressed[0] for t in started), "a model started after the Ctrl-C"
    assert plan.status == "time_limit" and "Ctrl-C" in plan.message, plan.message
    assert plan.validation["valid"] and plan.objective <= paper.objective + 1e-6
    assert plan.checks["schema_skeleton"]["status"] == "time_limit"


def test_once_stopped_a_model_is_not_solved_and_the_proof_models_see_it():
    """After a Ctrl-C (``Options.stop``) a model comes back unsolved at once, as at its time limit, and
    the proof's shared incumbent reads as halted, so the cutoff models stop at their next LP or node."""
    from gtpmip.hfg.ground import ground
    from gtpmip.solve.backend.scip_run import Incumbent
    from gtpmip.solve.model.compress import analyse
    from gtpmip.solve.options import Options

    problem = two_boxes()
    task = ground(problem.ir)
    comp, _ = analyse(task)
    opts = Options()
    live = Incumbent(10.0, opts.stop)
    assert not live.halted
    opts.stop.set()
    assert live.halted
    ctx = solve_context(problem.ir, task, opts, comp=comp)
    run = models.run(ctx, ModelSpec(task, ctx.compressed_graph(20), 20, "count", comp, 9), None)
    assert run.status == "time_limit" and run.objective is None and run.seconds == 0.0


def test_a_model_whose_stop_came_after_its_callers_last_look_is_not_started():
    """A Ctrl-C after a model's caller last looked at the stop (while the twin that completes its start
    solved, say) left it to start, for SCIP to stop it at its first event: the suite once saw a model
    start after the press.  ``optimize`` looks again under the lock that the press takes: the model
    is left unsolved (its handlers never initialised) and the caller is told."""
    import threading

    from gtpmip.solve.backend.interrupt import optimize
    from gtpmip.solve.backend.scip import SCIP_STAGE, Eventhdlr, Model

    def model(started: list):
        class Seen(Eventhdlr):
            def eventinit(self):
                started.append(True)

        m = Model()
        m.hideOutput()
        m.setObjective(m.addVar(lb=1.0, ub=2.0))
        m.includeEventhdlr(Seen(), "seen", "records that the solve started")
        return m

    stop = threading.Event()
    stop.set()
    started: list = []
    m = model(started)
    assert optimize(m, stop) is False and started == [] and m.getStage() == SCIP_STAGE.PROBLEM
    m = model(started)
    assert optimize(m, threading.Event()) is True and started == [True] and m.getObjVal() == 1.0


def test_ctrl_c_between_models_ends_the_solve_with_the_best_plan_so_far(monkeypatch, ctrl_c):
    """The order search builds a model in Python between SCIP's solves (three boxes from paper mode's
    plan: dozens of them).  A Ctrl-C there was a KeyboardInterrupt that lost the plans found; now it
    ends the solve as one inside SCIP does: no model is solved after it, and the best plan comes back."""
    import os
    import signal
    import threading
    import time

    from gtpmip.examples.warehouse.tasks import paper_task

    paper = solve(paper_task(2, boxes=3, fixed_slots=True), order="fixed", time_limit=60)
    runs, pressed = [], []

    def spy(ctx, spec, deadline, guide=Guide()):
        main = threading.current_thread() is threading.main_thread()
        if main and guide.live is not None and not pressed and len(runs) >= 3:
            pressed.append(time.perf_counter())
            os.kill(os.getpid(), signal.SIGINT)  # in Python, before the model is built
        entered = time.perf_counter()
        run = real(ctx, spec, deadline, guide)
        runs.append((entered, run.seconds))
        return run

    real = models.run
    monkeypatch.setattr(models, "run", spy)
    plan = solve(paper_task(2, boxes=3), start=paper, time_limit=120, handle_sigint=True)
    assert pressed and plan.stopped and plan.status == "time_limit", plan.message
    assert plan.message == "stopped by the user (Ctrl-C): the best plan found by then"
    assert plan.valid and plan.objective <= paper.objective + 1e-6
    assert all(seconds == 0.0 for entered, seconds in runs if entered > pressed[0]), runs


def test_a_second_ctrl_c_outside_scip_raises_keyboard_interrupt(ctrl_c):
    """The first Ctrl-C of a solve only sets its stop (it ends with its best plan); a user who will not
    wait presses again, and outside SCIP that is the usual KeyboardInterrupt."""
    import os
    import signal
    import threading

    from gtpmip.solve.backend.interrupt import stop_on_ctrl_c

    stop = threading.Event()
    with stop_on_ctrl_c(stop):
        os.kill(os.getpid(), signal.SIGINT)
        assert stop.is_set()
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(100):  # Python runs the handler at the next bytecode
                pass
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_ctrl_c_while_waiting_for_the_helper_stops_it_and_its_result_still_comes(ctrl_c):
    """The main thread may wait for the cutoff model beside it (four boxes: its own models end at about
    30 s, the helper's at 51 s).  A KeyboardInterrupt there (a second Ctrl-C: the first only sets the
    solve's stop) still stops the helper at its next check and uses its result, instead of leaving the
    helper solving on."""
    import os
    import signal
    import threading
    import time

    from gtpmip.solve.policy.free_order import Beside

    stop = threading.Event()

    def helper():  # a cutoff model: runs until the stop is set
        while not stop.wait(0.01):
            pass
        return "stopped"

    beside = Beside(helper)
    threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT)).start()
    t0 = time.perf_counter()
    assert beside.result(stop) == "stopped" and stop.is_set()
    assert time.perf_counter() - t0 < 5.0


def test_past_the_time_limit_with_no_goal_by_goal_plan_no_model_is_started(monkeypatch):
    """Where the goal-by-goal plans found none and the time limit has passed, the solve ends at once with
    no plan, saying what to do: 30 boxes with a free order at time_limit=60 went on to encode two count
    models for 44 s and ended at 132 s, with no plan either."""
    import time


    built = []

    def no_plan(*args, **kwargs):
        time.sleep(0.3)  # past the limit below, as the 30-box stages were
        return None

    def spy(ctx, spec, deadline, guide=Guide()):
        built.append(spec.objective)
        return run(ctx, spec, deadline, guide)

    run = models.run
    monkeypatch.setattr(starts, "goal_by_goal", no_plan)
    monkeypatch.setattr(models, "run", spy)
    plan = solve(two_boxes(), time_limit=0.2)
    assert built == [] and plan.status == "time_limit" and plan.objective is None and not plan.steps
    assert plan.message.startswith("no plan: the time limit was reached") and "start=" in plan.message


def test_the_time_limit_counts_from_the_public_call_the_import_of_the_solver_included(monkeypatch):
    """``gtpmip.solve.solve`` gives the solver the moment it was called: a process's first solve spends about
    2 s importing the solver (JAX, cvxpy, SCIP) before the solver's own clock would start, so that
    ``time_limit=10`` ended near 12 s.  Told that it started 100 s ago, with a limit of 50 s, the
    solver returns its first plan with SCIP never run, and counts its total from then."""
    import time

    from gtpmip.solve.policy import horizon as solver

    called = {}
    real = solver.solve

    def spy(problem, **kwargs):
        called.update(kwargs)
        return real(problem, **kwargs)

    monkeypatch.setattr(solver, "solve", spy)
    before = time.perf_counter()
    solve(two_boxes(), time_limit=30)
    assert before <= called["started"] <= time.perf_counter() and called["time_limit"] == 30
    late = real(two_boxes(), started=time.perf_counter() - 100.0, time_limit=50)
    assert late.status == "time_limit" and late.valid and late.timing_s["total"] >= 100.0
    assert late.timing_s["solve"] == 0.0  # every model's build stopped at the deadline: SCIP never ran


def _fixed_pair(gap: float):
    """A robot to move; two markers that no action moves, ``gap`` apart, to be kept 0.5 apart."""
    d = gtpmip.Domain("markers")
    Marker = d.type("marker")
    robot = d.variable("robot", shape=2)
    pose = d.variable("pose", Marker, shape=2)

    @d.action
    def move(a):
        v = a.control("v", shape=2, lower=-1.0, upper=1.0)
        a.sets(robot, robot + v)

    p = d.problem("fixed_pair")
    m1, m2 = p.objects(Marker, "m1", "m2")
    p.init(robot == [0, 0], pose[m1] == [0, 0], pose[m2] == [gap, 0.2])
    p.goal(robot == [2, 0])
    p.separate(pose, [m1, m2], 0.5)
    p.minimize(gtpmip.sum_squares(gtpmip.delta(robot)))
    return p


def test_fixed_objects_apart_within_the_validators_tolerance_are_apart():
    """Objects no action moves are apart as the validator counts it (1e-6): a goal-by-goal stage's
    plan left two boxes 0.5 - 1e-7 apart, and the next stage's model called them too close."""
    plan = solve(_fixed_pair(0.5 - 1e-7), time_limit=30)
    assert plan.status == "optimal" and plan.valid and abs(plan.objective - 2.0) <= 1e-5
    close = solve(_fixed_pair(0.49), time_limit=30)
    assert close.status == "infeasible" and close.objective is None
    assert "pose(m1)[0] and pose(m2)[0] are fixed closer than the separation 0.5" in close.message


def _two_boxes_from_paper_mode():
    """Two boxes with paper mode's plan read as a start of the free compressed model: the problem, that
    plan, a solve context of it, the start, its horizon, and the spec of the full model at that horizon."""
    from gtpmip.solve.model.compress import analyse

    problem = two_boxes()
    paper = solve(problem, order="fixed")
    task = ground(problem.ir)
    comp, _ = analyse(task)
    start, T = starts.read_start(task, comp, paper)
    ctx = solve_context(problem.ir, task, options.Options(), comp=comp)
    spec = ModelSpec(task, ctx.compressed_graph(T), T, "problem", comp, len(start[1]))
    return problem, paper, ctx, start, T, spec


def _slow_builds(monkeypatch):
    """Every model takes 1.3 s more to build (past ``BUILD_GRACE``); returns the real build, to set back."""
    import time

    fast = ModelSpec.encoding

    def slow(self, ctx, deadline):
        enc = fast(self, ctx, deadline)
        time.sleep(1.3)
        return enc

    monkeypatch.setattr(ModelSpec, "encoding", slow)
    return fast


def test_a_model_that_holds_a_start_does_not_round_at_random():
    """SCIP's randomized rounding does not watch the clock (one call took 59 s at the root of 19 boxes'
    full model, and that solve ended past its time limit); a model that holds a start has a plan, which
    is all that heuristic looks for, so it is off there and on elsewhere."""

    problem, paper, ctx, start, T, spec = _two_boxes_from_paper_mode()
    held = models.run(ctx, spec, None, Guide(start=start))
    assert held.objective is not None and held.objective <= paper.objective + 1e-6
    assert held.enc.model.getParam("heuristics/randrounding/freq") == -1
    bare = models.run(ctx, dataclasses.replace(spec, objective="count"), None)
    assert bare.enc.model.getParam("heuristics/randrounding/freq") > 0


def test_a_model_that_holds_a_start_is_not_solved_when_less_time_is_left_than_its_build(monkeypatch):
    """SCIP's presolve checks the clock rarely and takes about as long as the model's build: 30 boxes'
    full model (37 s to build) given its last 2 s ended the solve 4.5 s late.  With builds slowed to
    1.3 s and the deadline 1.5 s away, the full model is built but SCIP never starts on it, and the
    answer is the start it holds; a model that builds fast enough still gets its solve."""
    import time

    problem, paper, ctx, start, T, spec = _two_boxes_from_paper_mode()
    fast = _slow_builds(monkeypatch)
    late = models.run(ctx, spec, time.perf_counter() + 1.5, Guide(start=start))
    assert late.status == "time_limit" and late.objective is None and late.seconds == 0.0
    assert late.enc.model.getStatus() == "unknown"  # never optimised
    assert late.encode_seconds > BUILD_GRACE
    plan = model_or_start(ctx, start, late, T, "test")
    assert plan.valid and plan.objective == pytest.approx(paper.objective, rel=1e-6)
    monkeypatch.setattr(ModelSpec, "encoding", fast)
    timely = models.run(ctx, spec, time.perf_counter() + 60, Guide(start=start))
    assert timely.seconds > 0.0 and timely.objective is not None


def test_a_model_that_holds_a_start_is_neither_built_nor_solved_past_its_deadline(monkeypatch):
    """Task 3 (nine boxes) at time_limit=30 ended at 33.2 s: its full model, holding the search's
    plan, was built past the deadline and then given SCIP's least second.  Past its deadline a model
    holding a start stops being built (at its first level) and is not solved: the start is the
    answer; so does a cutoff model (a proof's).  One with neither still gets its least second of SCIP:
    it may be the only plan."""
    import time

    problem, paper, ctx, start, T, spec = _two_boxes_from_paper_mode()
    late = models.run(ctx, spec, time.perf_counter() - 0.1, Guide(start=start))
    assert late.enc.unfinished and late.status == "time_limit" and late.objective is None and late.seconds == 0.0
    plan = model_or_start(ctx, start, late, T, "test")
    assert plan.valid and plan.objective == pytest.approx(paper.objective, rel=1e-6)
    assert "no plan of its own" in plan.message and plan.model == {}  # not the size of a model never built
    real = models.complete_start
    monkeypatch.setattr(models, "complete_start", lambda *a, **k: (time.sleep(0.5), real(*a, **k))[1])
    slow = models.run(ctx, spec, time.perf_counter() + 0.3, Guide(start=start))  # its twin ends past the deadline
    assert slow.objective is None and slow.seconds == 0.0 and slow.enc.model.getStatus() == "unknown"
    # a proof's model: the solve holds its incumbent
    cut = models.run(ctx, spec, time.perf_counter() - 0.1, Guide(cutoff=paper.objective))
    assert cut.enc.unfinished and cut.objective is None and cut.seconds == 0.0
    bare = models.run(ctx, spec, time.perf_counter() - 0.1)
    # built whole and handed to SCIP for its least second (whether it finds a plan in it depends on the machine)
    assert not bare.enc.unfinished and bare.seconds > 0.0


def test_a_start_that_misses_a_row_by_solver_tolerance_is_repaired_when_it_is_the_answer():
    """19 boxes of task 1 at time_limit=10 from paper mode's plan ended in an error: the answer, the
    order search's plan read back from its model, put two boxes 0.499999 apart (separation 0.5, SCIP's
    1e-6 tolerance).  A start returned as the answer is repaired as the model's own plan is.  Here the
    two-box optimum (its boxes 0.5 apart) with one placement moved 2e-6 towards the other."""
    from gtpmip.solve.model.compress import expand, start_cost
    from gtpmip.solve.plan.plan import build_plan
    from gtpmip.solve.policy.answer import plan_of_start

    problem, paper, ctx, start, T, spec = _two_boxes_from_paper_mode()
    task = ctx.task
    states, runs = models.run(ctx, spec, None, Guide(start=start)).enc.read_runs()
    place = next(r for r, (_, a, _, _) in enumerate(runs) if task.actions[a].name == "place(b1)")
    level, a, U, k = runs[place]
    runs = [*runs[:place], (level, a, U + [0.0, 2e-6], k), *runs[place + 1:]]  # b1 is placed below b2
    x, steps = expand(task, states[0], runs)
    cost = start_cost(task, (states, runs))
    check = validate(problem.ir, build_plan(task, x, steps, status="feasible", objective=cost))
    assert [e.split(" are ")[0] for e in check.errors] == ["final state: separation 'b1' and 'b2'"]
    plan = plan_of_start(ctx, (states, runs), "time_limit", None, "test", "the start")
    assert plan.valid and plan.checks["repaired"] == list(check.errors) and plan.message == "the start"
    assert plan.objective == pytest.approx(cost, rel=1e-4)


def test_the_answer_is_never_dearer_than_the_start_its_model_was_given(monkeypatch):
    """Four boxes of task 2 once returned 81.04106 from a start of 81.04033: SCIP's value was within
    its gap of the start, the plan read back was not.  Here a run whose value is just below the
    start's cost reads back paper mode's plan (11.50, the start 7.50): the start is the answer, with
    the run's status and bound; a model declared infeasible although it holds its start (numerically
    off) answers with the start as a feasible plan, no bound."""
    from gtpmip.solve.model.compress import expand, start_cost

    problem, paper, ctx, start, T, spec = _two_boxes_from_paper_mode()
    task = ctx.task
    held = models.run(ctx, spec, None, Guide(start=start))
    best = held.enc.read_runs()
    cost = start_cost(task, best)
    assert cost < paper.objective * 0.9
    monkeypatch.setattr(held.enc, "read", lambda: expand(task, start[0][0], start[1]))  # paper mode's plan
    for status in ("time_limit", "optimal"):
        run = dataclasses.replace(held, status=status, objective=cost * (1 - 1e-7), bound=cost * (1 - 1e-6))
        plan = model_or_start(ctx, best, run, T, "test")
        assert plan.valid and plan.objective == pytest.approx(cost, rel=1e-9) and plan.status == status
        assert plan.bound == pytest.approx(cost * (1 - 1e-6)) and "as read back and validated" in plan.message
    run = dataclasses.replace(held, status="time_limit", objective=paper.objective * 0.5)  # its plan is read
    assert model_or_start(ctx, None, run, T, "test").objective == \
        pytest.approx(paper.objective, rel=1e-6)  # no start: SCIP's plan, whatever its value said
    run = dataclasses.replace(held, status="infeasible", objective=None, bound=None)
    plan = model_or_start(ctx, best, run, T, "test")
    assert plan.valid and plan.status == "feasible" and plan.bound is None and "numerically off" in plan.message


def test_a_large_model_whose_twin_runs_out_of_time_is_not_solved(monkeypatch):
    """SCIP completes a partial start itself before it searches (completesol), the twin's own search:
    30 boxes' full model, whose twin ran out of time, spent all its 101 s there, found nothing and
    ended the solve 2.1 s late.  With the twin given no time, a model slower to build than
    ``BUILD_GRACE`` is not solved and the answer is its start; one built fast still is."""
    import time

    problem, paper, ctx, start, T, spec = _two_boxes_from_paper_mode()
    solved = []
    real = scip_run.optimize

    def twin_out_of_time(m, stop):
        solved.append(m)
        if len(solved) == 1:  # a model holding a start solves its twin first (complete_start)
            m.setParam("limits/time", 0.0)
        return real(m, stop)

    monkeypatch.setattr(scip_run, "optimize", twin_out_of_time)
    fast = _slow_builds(monkeypatch)
    slow = models.run(ctx, spec, time.perf_counter() + 60, Guide(start=start))
    assert len(solved) == 1 and solved[0].getStatus() == "timelimit" and solved[0].getNSols() == 0
    assert slow.status == "time_limit" and slow.objective is None and slow.completed is None
    assert slow.enc.model.getStatus() == "unknown" and slow.encode_seconds > BUILD_GRACE
    plan = model_or_start(ctx, start, slow, T, "test")
    assert plan.valid and plan.objective == pytest.approx(paper.objective, rel=1e-6)
    monkeypatch.setattr(ModelSpec, "encoding", fast)
    solved.clear()
    quick = models.run(ctx, spec, time.perf_counter() + 60, Guide(start=start))
    assert len(solved) == 2 and quick.seconds > 0.0 and quick.objective is not None


def _two_waypoints():
    """A robot whose ``move`` control has no bounds, to visit two waypoints (``robot == wp[w]``), the
    distance driven its cost: optimal is the nearer one first, |(1, 2)| + |(3, 1) - (1, 2)| = 2 sqrt(5)."""
    d = gtpmip.Domain("waypoints")
    W = d.type("waypoint")
    robot = d.variable("robot", shape=2)
    wp = d.variable("wp", W, shape=2)
    visited = d.predicate("visited", W)

    @d.action
    def move(a):
        v = a.control("v", shape=2)  # no bounds
        a.sets(robot, robot + v)

    @d.action
    def visit(a, w: W):
        a.requires(robot == wp[w])
        a.causes(visited(w))

    p = d.problem("two_waypoints")
    w1, w2 = p.objects(W, "w1", "w2")
    p.init(robot == [0, 0], wp[w1] == [1, 2], wp[w2] == [3, 1])
    p.goal(visited(w1), visited(w2))
    p.minimize(gtpmip.norm(gtpmip.delta(robot)))
    return p


def test_a_control_without_bounds_and_a_switched_guard_solve_to_the_optimum():
    """The hull copies of the guard lived in ``w`` times an infinite box, and SCIP stopped with
    'coefficient ... is infinite' and ``error in input data``.  Such a level keeps its switched rows
    alone."""
    plan = _two_waypoints().solve(time_limit=60)
    assert plan.status == "optimal" and plan.valid
    assert abs(plan.objective - 2 * 5 ** 0.5) <= 1e-5
    assert [s.args for s in plan.steps if s.action == "visit"] == [["w1"], ["w2"]]


def test_the_count_models_plan_is_the_answer_where_the_objectives_model_has_none(monkeypatch):
    """The graph's first goal level (3) is infeasible; the count model finds the fewest actions (4) and its
    plan starts the objective's model.  Where that model ends with no plan of its own (its time limit: two
    robots sharing four tasks), the answer was 'no plan: the MICP at horizon 13 is time_limit' with the
    count model's plan in hand; it is that plan, validated, status time_limit."""
    real = models.run

    def no_plan_with_a_start(ctx, spec, deadline, guide=None):
        run = real(ctx, spec, deadline, guide or Guide())
        if guide is not None and guide.start is not None:
            return dataclasses.replace(run, status="time_limit", objective=None, bound=None)
        return run

    monkeypatch.setattr(models, "run", no_plan_with_a_start)
    plan = _two_waypoints().solve(time_limit=60)
    assert "is infeasible; feasible at" in plan.horizon_reason  # the count models' path
    assert plan.status == "time_limit" and plan.valid and len(plan.steps) == 4 and plan.objective is not None
    assert plan.message == "SCIP found no plan of its own within the time limit: the start plan is returned"
