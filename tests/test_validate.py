"""The plan validator: known-good plans pass, and each kind of broken plan is caught with the right kind.

Good plans are built independently of the MICP: a hand-chosen action
sequence, its continuous part from ``polish`` and ``build_plan``.  Mutants
change one thing and, where the change is to a control, re-simulate the
trajectory so that only the intended condition breaks.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import json
import random

import numpy as np
import pytest

import gtpmip
from gtpmip.cli.main import main
from gtpmip.dsl import Domain, any_of, delta, sum_squares
from gtpmip.examples.warehouse.tasks import serve, two_boxes
from gtpmip.hfg.ground import ground
from gtpmip.solve.plan.plan import Plan, build_plan
from gtpmip.solve.plan.polish import polish
from gtpmip.solve.plan.validate import KINDS, simulate, validate

from .conftest import shared_path

SERVE = ["move", "pick(b1)", "move_holding(b1)", "place(b1)", "move", "pick(b2)", "move_holding(b2)",
         "place(b2)", "move"]
TWO_BOXES = ["move", "pick(b1)", "move_holding(b1)", "place(b1)", "move", "move", "pick(b2)",
             "move_holding(b2)", "move_holding(b2)", "place(b2)", "move", "move"]
BLOCKS_4_0 = [("pick-up", ["b"]), ("stack", ["b", "a"]), ("pick-up", ["c"]), ("stack", ["c", "b"]),
              ("pick-up", ["d"]), ("stack", ["d", "c"])]


def _good(problem, names: list[str]):
    """(ir, task, plan dict, polish result) for the action sequence ``names``."""
    ir = problem.ir
    task = ground(ir)
    index = {a.name: a.index for a in task.actions}
    seq = list(enumerate(index[s] for s in names))
    res = polish(task, len(seq), seq)
    assert res.status == "optimal"
    plan = build_plan(task, res.states, res.steps(seq), status="optimal", objective=res.objective)
    return ir, task, plan.to_dict(), res, seq


@pytest.fixture(scope="module")
def served():
    return _good(serve(), SERVE)


@pytest.fixture(scope="module")
def boxes():
    return _good(two_boxes(), TWO_BOXES)


@pytest.fixture(scope="module")
def blocks():
    folder = shared_path("benchmarks", "pddl", "blocks")
    ir = gtpmip.load(str(folder / "domain.pddl"), str(folder / "probBLOCKS-4-0.pddl"))
    steps = [{"t": t, "action": a, "args": args, "params": {}, "before": {}, "after": {}}
             for t, (a, args) in enumerate(BLOCKS_4_0)]
    plan = {"domain": "blocks", "problem": ir.name, "status": "optimal", "objective": 6.0, "bound": 6.0,
            "gap": 0.0, "horizon": 6, "initial_state": {}, "steps": steps, "final_state": {}}
    return ir, folder, plan


def _kinds(ir, plan) -> set[str]:
    v = validate(ir, plan)
    assert not v.valid and v.errors and len(v.kinds) == len(v.errors)
    for line, kind in zip(v.errors, v.kinds):
        assert f": {kind} " in line, line
    return set(v.kinds)


def _resimulated(task, res, seq, change):
    """A plan whose controls are changed by ``change(t, u)`` and whose states follow from them."""
    controls = {t: change(t, task.actions[a], res.controls[t].copy()) for t, a in seq}
    steps = [(t, task.actions[a], controls[t]) for t, a in seq]
    states = simulate(res.states[0], len(res.states) - 1, steps)
    plan = build_plan(task, states, [(t, a, controls[t]) for t, a in seq], status="feasible", objective=None)
    return plan.to_dict()


# --------------------------------------------------------------------------- good plans


@pytest.mark.parametrize("which", ["served", "boxes"])
def test_polished_plans_validate(which, request):
    ir, task, plan, res, _ = request.getfixturevalue(which)
    v = validate(ir, plan)
    assert v.valid, v.errors
    assert v.objective == pytest.approx(res.objective, rel=1e-9)
    assert validate(ir, Plan.from_dict(plan)).valid  # a Plan record reads the same as its JSON
    assert validate(ir, json.loads(json.dumps(plan))).valid


def test_a_plan_s_dict_is_dataclasses_asdict_with_every_container_its_own(boxes):
    _, _, d, _, _ = boxes
    plan = Plan.from_dict(d)
    plan.checks = {"pairs": [(1, 2.5)], "by": {"k": [np.float64(0.5), None]}, "size": np.int64(3)}
    got, expected = plan.to_dict(), json.dumps(dataclasses.asdict(plan), default=str)
    assert json.dumps(got, default=str) == expected
    assert type(got["checks"]["pairs"][0]) is tuple and type(got["checks"]["by"]["k"][0]) is np.float64
    got["steps"][1]["after"][next(iter(got["steps"][1]["after"]))] = "edited"  # the plan itself unchanged
    got["checks"]["by"]["k"].append(1)
    assert json.dumps(plan.to_dict(), default=str) == expected


def test_blocks_hand_written_plan_validates(blocks):
    ir, _, plan = blocks
    v = validate(ir, plan)
    assert v.valid, v.errors
    assert v.objective == 6.0


# --------------------------------------------------------------------------- mutants


def test_dropped_step_breaks_preconditions_and_goal(served, blocks):
    ir, _, plan, _, _ = served
    bad = copy.deepcopy(plan)
    del bad["steps"][1]  # never picks b1
    v = validate(ir, bad)
    assert v.errors[0] == "step 2 move_holding(b1): precondition (holding b1) does not hold", v.errors
    assert set(v.kinds) == {"precondition", "frame"}  # and b1 jumps to the robot unpicked
    ir, _, plan = blocks
    bad = copy.deepcopy(plan)
    del bad["steps"][-1]
    assert _kinds(ir, bad) == {"goal", "objective"}


def test_swapped_steps_break_preconditions(blocks, served):
    ir, _, plan = blocks
    bad = copy.deepcopy(plan)
    s = bad["steps"]
    s[0]["action"], s[0]["args"], s[1]["action"], s[1]["args"] = s[1]["action"], s[1]["args"], \
        s[0]["action"], s[0]["args"]
    v = validate(ir, bad)
    assert "precondition" in v.kinds
    assert any(line.startswith("step 0 stack(b, a): precondition (holding b)") for line in v.errors), v.errors
    ir, _, plan, _, _ = served
    bad = copy.deepcopy(plan)
    bad["steps"][1], bad["steps"][2] = bad["steps"][2], bad["steps"][1]
    bad["steps"][1]["t"], bad["steps"][2]["t"] = 1, 2
    assert "precondition" in _kinds(ir, bad)


def test_pick_out_of_reach_reports_guard_and_amount(served):
    ir, task, _, res, seq = served
    reach = 0.5
    t_pick, t_move = 1, 0
    box = res.states[t_pick][2:4]

    def change(t, action, u):
        if t == t_move:  # stop 0.1 further out than the reach along the same line
            r = res.states[t_pick][:2]
            target = box + (r - box) / np.linalg.norm(r - box) * (reach + 0.1)
            return target - res.states[0][:2]
        return u

    bad = _resimulated(task, res, seq, change)
    v = validate(ir, bad)
    guard = [line for line in v.errors if line.startswith("step 1 pick(b1): guard")]
    assert len(guard) == 1, v.errors
    expected = (reach + 0.1) ** 2 - reach ** 2
    assert float(guard[0].rsplit("violated by ", 1)[1]) == pytest.approx(expected, rel=1e-2)


def test_broken_dynamics_equation(boxes):
    ir, _, plan, _, _ = boxes
    bad = copy.deepcopy(plan)
    bad["steps"][0]["after"]["robot"][0] += 0.3  # the move's effect says otherwise
    bad["steps"][1]["before"]["robot"][0] += 0.3
    v = validate(ir, bad)
    assert v.kinds[0] == "dynamics" and v.errors[0].startswith("step 0 move: dynamics after: 'robot[0]'")
    assert "off by 0.3" in v.errors[0]
    bad = copy.deepcopy(plan)
    bad["steps"][0]["params"]["v"][1] -= 0.2  # claimed states unchanged: they no longer follow
    assert "dynamics" in _kinds(ir, bad)


def test_frame_violations(boxes):
    ir, _, plan, _, _ = boxes
    bad = copy.deepcopy(plan)
    bad["steps"][1]["after"]["pose(b2)"][1] += 0.5  # pick(b1) does not move b2
    bad["steps"][2]["before"]["pose(b2)"][1] += 0.5
    assert "frame" in _kinds(ir, bad)
    bad = copy.deepcopy(plan)
    bad["steps"][5]["before"]["robot"][0] += 0.4  # changed between two steps
    v = validate(ir, bad)
    assert v.kinds == ["frame"] * len(v.kinds) and "previous step left it at" in v.errors[0]


def test_place_outside_the_segment_violates_the_task_constraint(boxes):
    ir, task, _, res, seq = boxes
    t_place = TWO_BOXES.index("place(b1)")

    def change(t, action, u):
        return u + np.array([0.2, 0.0]) if t == t_place else u  # off the segment x = 2

    v = validate(ir, _resimulated(task, res, seq, change))
    assert "conditioned" in v.kinds
    line = v.errors[v.kinds.index("conditioned")]
    assert line.startswith(f"step {t_place} place(b1): conditioned") and "violated by 0.2" in line


def test_separation_and_goal_violations(boxes):
    ir, task, _, res, seq = boxes
    t1, t2 = TWO_BOXES.index("place(b1)"), TWO_BOXES.index("place(b2)")

    def change(t, action, u):
        return res.controls[t1] if t == t2 else u  # both boxes on the same point

    assert "separation" in _kinds(ir, _resimulated(task, res, seq, change))

    def stop_short(t, action, u):
        return u * 0.5 if t == len(seq) - 1 else u  # the last move does not get home

    kinds = _kinds(ir, _resimulated(task, res, seq, stop_short))
    assert kinds == {"goal"}


def test_control_bounds_initial_state_and_wrong_objective(boxes):
    ir, task, plan, res, seq = boxes
    bad = _resimulated(task, res, seq, lambda t, a, u: u * 4 if t == 0 else u)
    assert "bounds" in _kinds(ir, bad)
    bad = copy.deepcopy(plan)
    bad["initial_state"]["robot"] = [0.5, 0.0]
    assert "initial" in _kinds(ir, bad)
    bad = copy.deepcopy(plan)
    bad["objective"] += 1e-3
    v = validate(ir, bad)
    assert v.kinds == ["objective"] and "off by 0.001" in v.errors[0]
    bad["status"] = "infeasible"  # an objective is checked only where the status claims a solution
    assert validate(ir, bad).valid


def test_always_and_final_task_constraints():
    d = Domain("line")
    x = d.variable("x")
    ok = d.predicate("ok")

    @d.action
    def step(a):
        v = a.control("v", lower=-2.0, upper=2.0)
        a.sets(x, x + v)
        a.causes(ok)

    p = d.problem("line")
    p.init(x == 0.0)
    p.always(x <= 1.5)
    p.final(any_of(x >= 1.0, x <= -1.0))
    p.goal(ok)
    p.minimize(sum_squares(delta(x)))
    task = ground(p.ir)
    res = polish(task, 1, [(0, 0)])
    assert res.status == "optimal" and res.objective == pytest.approx(1.0, abs=1e-6)
    good = build_plan(task, res.states, res.steps([(0, 0)]), status="optimal", objective=res.objective)
    assert validate(p.ir, good).valid
    for v_new, kind in ((1.8, "always"), (0.5, "final")):
        states = np.array([[0.0], [v_new]])
        bad = build_plan(task, states, [(0, 0, np.array([v_new]))], status="feasible", objective=None)
        v = validate(p.ir, bad)
        assert v.kinds == [kind], v.errors
        where = "level 1" if kind == "always" else "final state"
        assert v.errors[0].startswith(f"{where}: {kind} ")


@pytest.mark.parametrize("mutate, fragment", [
    (lambda p: p.pop("steps"), "'steps' is missing"),
    (lambda p: p.update(horizon=-1), "horizon -1"),
    (lambda p: p.update(status="great"), "status 'great'"),
    (lambda p: p["steps"][0].update(action="fly"), "fly(): format the problem has no such action"),
    (lambda p: p["steps"][1].update(args=["b9"]), "pick(b9): format the problem has no such action"),
    (lambda p: p["steps"][0].pop("params"), "params are missing"),
    (lambda p: p["steps"][0]["params"].update(v=[1.0]), "'v' has 1 value(s), expected 2"),
    (lambda p: p["steps"][0]["params"].update(v="fast"), "format"),
    (lambda p: p["steps"][0]["before"].pop("robot"), "before: the value of 'robot' is missing"),
    (lambda p: p["steps"][1]["after"].update(robot=[float("nan"), 0.0]), "after: a value is not a finite number"),
    (lambda p: p["steps"][0]["params"].update(v=[float("inf"), 0.0]), "params: a value is not a finite"),
    (lambda p: p["steps"][0].update(t="zero"), "t 'zero' is not an integer"),
    (lambda p: p["steps"][2].update(t=1), "not in strictly increasing t"),
    (lambda p: p["steps"][-1].update(t=99), "outside [0, horizon"),
    (lambda p: p["initial_state"].update(robot=[0.0]), "'robot' has 1 value(s)"),
    (lambda p: p.update(steps={"t": 0}), "'steps' is not a list"),
    (lambda p: p["steps"].append(7), "a step must be a JSON object"),
])
def test_malformed_plans_give_format_errors(boxes, mutate, fragment):
    ir, _, plan, _, _ = boxes
    bad = copy.deepcopy(plan)
    mutate(bad)
    v = validate(ir, bad)
    assert not v.valid and set(v.kinds) == {"format"}, v.errors
    assert any(fragment in line for line in v.errors), v.errors


def test_not_an_object_is_a_format_error(boxes):
    ir = boxes[0]
    for plan in ([], "plan", None, 3):
        v = validate(ir, plan)
        assert not v.valid and v.kinds == ["format"]


def _leaves(o, path=()):
    """Every path into a plan's JSON: each key of an object, each item of a list."""
    yield path
    children = o.items() if isinstance(o, dict) else enumerate(o) if isinstance(o, list) else ()
    for k, v in children:
        yield from _leaves(v, path + (k,))


def test_any_edit_of_a_plan_is_reported_never_raised(boxes):
    """Seeded edits of a good plan's JSON (a value replaced by another JSON value, a key or item
    removed): the validator answers each with a verdict, its errors of known kinds."""
    ir, _, plan, _, _ = boxes
    rng = random.Random(11)
    paths = list(_leaves(plan))[1:]
    values = [None, "zz", -1, 0, 2.5, 1e308, float("nan"), [], {}, [1, 2, 3], {"t": 0}, True]
    invalid = 0
    for _ in range(400):
        bad = copy.deepcopy(plan)
        *head, key = rng.choice(paths)
        parent = functools.reduce(lambda o, k: o[k], head, bad)
        if rng.random() < 0.25:
            del parent[key]
        else:
            parent[key] = copy.deepcopy(rng.choice(values))
        v = validate(ir, bad)  # an exception here fails the test
        assert set(v.kinds) <= set(KINDS) and len(v.kinds) == len(v.errors)
        invalid += not v.valid
    assert invalid > 250


# --------------------------------------------------------------------------- the CLI verb


def test_cli_validate_exit_codes(blocks, tmp_path, capsys):
    ir, folder, plan = blocks
    dom, prob = str(folder / "domain.pddl"), str(folder / "probBLOCKS-4-0.pddl")
    good = tmp_path / "good.json"
    good.write_text(json.dumps(plan))
    assert main(["validate", dom, prob, str(good)]) == 0
    assert capsys.readouterr().out.startswith("VALID")
    bad_plan = copy.deepcopy(plan)
    bad_plan["steps"].pop(0)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(bad_plan))
    assert main(["validate", dom, prob, str(bad)]) == 1
    out = capsys.readouterr().out
    assert out.startswith("INVALID") and "step 1 stack(b, a): precondition (holding b) does not hold" in out
    broken = tmp_path / "broken.json"
    broken.write_text("{\"steps\": [")
    assert main(["validate", dom, prob, str(broken)]) == 2
    assert "not JSON" in capsys.readouterr().err
    assert main(["validate", dom, prob, str(tmp_path / "missing.json")]) == 2
    assert "cannot read the plan" in capsys.readouterr().err
