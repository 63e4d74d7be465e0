"""The pymunk warehouse simulator: planner output executes within tolerance, broken plans are caught.

Plans come from the planner itself (``two_boxes``, and a three-box segment
made with ``letter_task``), from the HPD reader (a one-box problem on the
authors' ``serve`` domain), and from a small hand-written helper for the
physical cases the planner would never produce (a box set down onto
another, a robot driving through a box).  Renders are checked for frame
count and content, not looks.
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from PIL import Image

import gtpmip
from gtpmip.examples.warehouse.tasks import letter_task, two_boxes
from gtpmip.robots.warehouse import ExecutionFailed, PlanFormatError, SimConfig, execute, read_plan
from gtpmip.robots.warehouse.__main__ import main
from gtpmip.robots.warehouse.letter import LetterFormatError, is_thin, parse_letter, segment_polygon, thin_ends
from gtpmip.robots.warehouse.render import BOX_COLORS, ROBOT_COLOR, scene_of, render_gif, render_png

from .conftest import shared_path

TOL = 0.05
TWO_LETTER = [[(2.0, (1.0, 0.0), 2.0), (0.0, (0.0, 1.0), 2.0)]]           # two_boxes' segment x = 2
THREE_LETTER = [[(1.0, (1.0, 0.0), 1.0), (0.0, (0.0, 1.0), 1.5)]]         # x = 1, 0 <= y <= 1.5
THREE_BOXES = [(0.5, 0.0), (0.5, 0.6), (0.5, 1.2)]


@pytest.fixture(scope="module")
def two_plan() -> dict:
    plan = two_boxes().solve(time_limit=60)
    assert plan.status == "optimal"
    return plan.to_dict()


@pytest.fixture(scope="module")
def three_plan() -> dict:
    # horizon 9 is the policy's own answer for this task; fixing it skips ~5 s of horizon search
    p = letter_task("three_boxes", THREE_BOXES, THREE_LETTER, start=(0.0, 0.0), goal=(0.0, 0.0))
    plan = p.solve(time_limit=60, horizon=9)
    assert plan.status == "optimal"
    return plan.to_dict()


@pytest.fixture(scope="module")
def two_report(two_plan):
    return execute(two_plan, tolerance=TOL)


def _hpd_names(plan: dict) -> dict:
    """The same plan spelled with HPD scalar names (xr, yr, xb1, yb1; vx, vy; xg, yg)."""
    def state(s: dict) -> dict:
        out = {}
        for key, (x, y) in s.items():
            name = "r" if key == "robot" else key[len("pose("):-1]
            out[f"x{name}"], out[f"y{name}"] = x, y
        return out

    def params(p: dict) -> dict:
        return {f"{axis}{k}" if k == "g" else f"{k}{axis}": v
                for k, xy in p.items() for axis, v in zip("xy", xy)}

    hpd = copy.deepcopy(plan)
    hpd["initial_state"], hpd["final_state"] = state(plan["initial_state"]), state(plan["final_state"])
    for s in hpd["steps"]:
        s["before"], s["after"], s["params"] = state(s["before"]), state(s["after"]), params(s["params"])
    return hpd


def _handmade(robot, boxes: dict, actions: list[tuple]) -> dict:
    """A DSL-named plan from (action, ...) tuples, states computed by the domain's effects."""
    state = {"robot": list(robot), **{f"pose({b})": list(p) for b, p in boxes.items()}}
    initial, steps = copy.deepcopy(state), []
    for t, (action, *rest) in enumerate(actions):
        before, params, args = copy.deepcopy(state), {}, []
        if action in ("move", "move_holding"):
            target = rest[-1]
            params["v"] = [target[0] - state["robot"][0], target[1] - state["robot"][1]]
            state["robot"] = list(target)
            if action == "move_holding":
                args = [rest[0]]
                state[f"pose({rest[0]})"] = list(target)
        elif action == "pick":
            args = [rest[0]]
            state[f"pose({rest[0]})"] = list(state["robot"])
        else:
            args, params["g"] = [rest[0]], list(rest[1])
            state[f"pose({rest[0]})"] = list(rest[1])
        steps.append({"t": t, "action": action, "args": args, "params": params,
                      "before": before, "after": copy.deepcopy(state)})
    return {"domain": "westbrick", "problem": "handmade", "status": "optimal", "objective": 0.0,
            "initial_state": initial, "steps": steps, "final_state": copy.deepcopy(state)}


def _color_pixels(img: Image.Image, color: str, within: float = 30.0) -> int:
    rgb = np.asarray(img.convert("RGB"), dtype=float)
    target = np.array([int(color[i:i + 2], 16) for i in (1, 3, 5)], dtype=float)
    return int((np.linalg.norm(rgb - target, axis=2) < within).sum())


# -- executing planner output -----------------------------------------------------------------

def test_two_boxes_executes_within_tolerance(two_plan, two_report):
    r = two_report
    assert r.ok, r.message
    wp = read_plan(two_plan)
    assert [b.name for b in r.boxes] == list(wp.boxes) == ["b1", "b2"]
    for b, start, planned in zip(r.boxes, wp.boxes_initial, wp.boxes_final):
        assert b.error <= TOL and b.place_error is not None and b.place_error <= TOL
        assert np.linalg.norm(np.array(b.simulated) - start) > 0.5  # the simulator really moved it
        assert np.allclose(b.planned, planned)
    assert r.robot_error <= TOL
    # one sample at the start, 60 substeps per plan step, one second of settling
    assert len(r.trajectory) == 1 + 60 * len(two_plan["steps"]) + 60
    assert (r.trajectory.status[-1] == 2).all()
    r.raise_for_failure()  # a plan that worked raises nothing
    assert json.loads(json.dumps(r.to_dict()))["ok"] is True


def test_three_boxes_onto_a_segment(three_plan):
    r = execute(three_plan, tolerance=TOL)
    assert r.ok, r.message
    sim = np.array([b.simulated for b in r.boxes])
    assert len(sim) == 3
    assert np.allclose(sim[:, 0], 1.0, atol=TOL) and (sim[:, 1] > -TOL).all() and (sim[:, 1] < 1.5 + TOL).all()
    spacing = np.abs(sim[:, None] - sim[None]).max(axis=2) + np.eye(3) * 9
    assert spacing.min() >= 0.5 - 2 * TOL


def test_hpd_names_execute_like_dsl_names(two_plan, two_report):
    r = execute(_hpd_names(two_plan), tolerance=TOL)
    assert read_plan(_hpd_names(two_plan)).naming == "hpd"
    assert r.ok, r.message
    assert np.allclose([b.simulated for b in r.boxes], [b.simulated for b in two_report.boxes], atol=1e-9)


def test_hpd_plan_from_the_reader(tmp_path):
    domain = shared_path("hpd", "paper", "serve", "domain.hpd")
    problem = tmp_path / "problem.hpd"
    problem.write_text("""(define (problem serve_one) (:domain real) (:objects b1) (:init (handempty))
    (:goal (and (handempty) (stocked b1)))
    (:continuous_inits (math (xr==0.1) (yr==0.1) (xg==0.0) (yg==0.0) (xb1==0.9) (yb1==0.6)
                             (vxmin==-1.5) (vxmax==1.5) (vymin==-1.5) (vymax==1.5)
                             (xbmin==0.0) (xbmax==20.0) (ybmin==0.0) (ybmax==20.0) (bdelta==0.05)))
    (:continuous_goals (math (xr==0.0) (yr==0.0) (xb1==1.5) (yb1==-0.2)))
    (:external_constraints (math (x==0) ))
    (:objective_function (math (xr**2+yr**2))))""")
    plan = gtpmip.solve.solve(gtpmip.load(str(domain), str(problem)), time_limit=60).to_dict()
    assert "xb1" in plan["initial_state"]
    r = execute(plan, tolerance=TOL)
    assert r.ok, r.message
    assert np.allclose(r.boxes[0].simulated, (1.5, -0.2), atol=TOL)


# -- catching plans that do not work ----------------------------------------------------------

def test_place_moved_in_after_only_fails_naming_the_box(two_plan):
    bad = copy.deepcopy(two_plan)
    step = next(s for s in bad["steps"] if s["action"] == "place")
    box = step["args"][0]
    step["after"][f"pose({box})"][0] += 1.0
    r = execute(bad, tolerance=TOL)
    assert not r.ok
    assert any(f.startswith(f"{box}: 1.000 m from where step t={step['t']} place({box})") for f in r.failures), r.failures
    with pytest.raises(ExecutionFailed, match=rf"{box}: 1\.000 m"):
        r.raise_for_failure()


def test_final_pose_off_fails_naming_only_that_box(two_plan):
    bad = copy.deepcopy(two_plan)
    bad["final_state"]["pose(b1)"][1] += 0.3
    r = execute(bad, tolerance=TOL)
    assert not r.ok
    assert [b.name for b in r.boxes if not b.ok] == ["b1"]
    assert r.boxes[0].error == pytest.approx(0.3, abs=1e-3)
    assert "b1: 0.300 m from its planned final pose" in r.message


def test_box_set_down_onto_another_is_pushed_and_caught():
    plan = _handmade((0.0, 0.0), {"b1": (0.3, 0.0), "b2": (0.0, 0.3)}, [
        ("pick", "b1"), ("place", "b1", (0.0, -0.4)),
        ("pick", "b2"), ("place", "b2", (0.1, -0.4)),   # 0.1 m beside b1: the squares overlap by 0.2 m
    ])
    r = execute(plan, tolerance=TOL)
    assert not r.ok
    assert {b.name for b in r.boxes if not b.ok} >= {"b2"}
    ok_plan = _handmade((0.0, 0.0), {"b1": (0.3, 0.0), "b2": (0.0, 0.3)}, [
        ("pick", "b1"), ("place", "b1", (0.0, -0.4)), ("pick", "b2"), ("place", "b2", (0.4, -0.1))])
    assert execute(ok_plan, tolerance=TOL).ok


def test_solid_robot_pushes_a_box_in_its_way():
    plan = _handmade((0.0, 0.0), {"b1": (1.0, 0.05)}, [("move", (1.5, 0.0)), ("move", (2.0, 0.0))])
    assert execute(plan, tolerance=TOL).ok  # by default the robot passes over boxes, like the planner's point
    r = execute(plan, tolerance=TOL, config=SimConfig(solid_robot=True))
    assert not r.ok and "b1:" in r.message and r.boxes[0].error > 0.3


def test_pick_out_of_reach_is_reported():
    plan = _handmade((0.0, 0.0), {"b1": (0.45, 0.0)}, [("pick", "b1"), ("move_holding", "b1", (1.0, 0.0)),
                                                       ("place", "b1", (1.2, 0.0))])
    plan["initial_state"]["pose(b1)"] = [0.9, 0.0]  # the box is really 0.9 m away
    r = execute(plan, tolerance=TOL)
    assert not r.ok
    assert "step t=0 pick(b1): b1 is 0.900 m from the robot" in r.message


@pytest.mark.parametrize("edit, expected", [
    (lambda p: p["steps"][3].pop("params"), "step 3: missing key 'params'"),
    (lambda p: p["steps"][1]["after"].pop("pose(b2)"), "step 1 (t=1, pick) 'after': missing key 'pose(b2)'"),
    (lambda p: p["steps"][0].update(action="jump"), "step 0 (t=0, jump): unknown action 'jump'"),
    (lambda p: p["steps"][3]["params"].pop("g"), "step 3 (t=3, place): params has no 'g'"),
    (lambda p: p["initial_state"].pop("robot"), "initial_state has neither 'robot'"),
    (lambda p: p.pop("steps"), "plan: missing key 'steps'"),
])
def test_malformed_plan_names_key_and_step(two_plan, edit, expected):
    bad = copy.deepcopy(two_plan)
    assert bad["steps"][3]["action"] == "place" and bad["steps"][1]["args"] == ["b2"]
    edit(bad)
    with pytest.raises(PlanFormatError) as e:
        execute(bad)
    assert expected in str(e.value)


def test_bad_tolerance_and_letter_are_refused(two_plan):
    with pytest.raises(ValueError, match="tolerance must be positive"):
        execute(two_plan, tolerance=0)
    with pytest.raises(LetterFormatError, match="segment 0 row 1"):
        parse_letter([[(0.0, (1.0, 0.0), 1.0), (0.0, 1.0)]])


# -- letters and pictures ---------------------------------------------------------------------

def test_letter_segments_become_clipped_polygons():
    thin = segment_polygon(TWO_LETTER[0], (-1.0, 3.0, -1.0, 3.0))
    assert is_thin(thin)
    assert np.allclose(sorted(thin_ends(thin)[:, 1]), [0.0, 2.0], atol=1e-6)
    assert np.allclose(thin_ends(thin)[:, 0], 2.0, atol=1e-6)
    band = segment_polygon([(1.0, (1.0, 1.0), 2.0)], (0.0, 2.0, 0.0, 2.0))  # 1 <= x + y <= 2 in the 2 m window
    assert not is_thin(band) and len(band) == 4
    area = 0.5 * abs(np.dot(band[:, 0], np.roll(band[:, 1], 1)) - np.dot(band[:, 1], np.roll(band[:, 0], 1)))
    assert area == pytest.approx(2.0 - 0.5)  # the triangle below x + y = 2 less the one below x + y = 1
    assert len(segment_polygon([(5.0, (1.0, 0.0), 6.0)], (0.0, 2.0, 0.0, 2.0))) == 0


def test_gif_has_the_expected_frames_and_shows_the_robot(two_report, tmp_path):
    path = tmp_path / "two.gif"
    n = render_gif(two_report, path, letter=TWO_LETTER, fps=10, max_frames=24)
    expected = two_report.trajectory.frame_indices(24)
    assert n == len(expected) == 24 and expected[0] == 0 and expected[-1] == len(two_report.trajectory) - 1
    assert (np.diff(expected) > 0).all()
    gif = Image.open(path)
    assert gif.n_frames == 24
    frames = []
    for i in (0, 12, 23):
        gif.seek(i)
        frames.append(gif.convert("RGB"))
    for f in frames:
        assert np.asarray(f, dtype=float).std() > 10          # not blank
        assert _color_pixels(f, ROBOT_COLOR) > 250            # the disc, even under a held box (legend dot < 100)
    assert _color_pixels(frames[0], BOX_COLORS[0]) > 1000     # boxes waiting at the start
    assert _color_pixels(frames[-1], BOX_COLORS[2]) > 1000    # and placed at the end
    assert not np.array_equal(np.asarray(frames[0]), np.asarray(frames[1]))


def test_a_blitted_frame_is_the_frame_drawn_afresh(two_report):
    """Frames after the first restore the static background and draw the moving artists over it: the
    picture must be the one a new figure draws for that sample (no trail of earlier frames)."""
    n = len(two_report.trajectory)
    scene = scene_of(two_report, TWO_LETTER)
    try:
        for k in (0, n // 3, n - 1):
            scene.show(k)
            blitted = np.asarray(scene.image())
            fresh = scene_of(two_report, TWO_LETTER)
            try:
                fresh.show(k)
                assert np.array_equal(blitted, np.asarray(fresh.image())), k
            finally:
                fresh.close()
    finally:
        scene.close()


def test_png_shows_the_final_scene(two_report, tmp_path):
    path = render_png(two_report, tmp_path / "two.png", letter=TWO_LETTER)
    img = Image.open(path)
    assert np.asarray(img.convert("RGB"), dtype=float).std() > 10
    assert _color_pixels(img, ROBOT_COLOR) > 1000 and _color_pixels(img, BOX_COLORS[2]) > 1000


def test_cli_prints_the_report_and_writes_pictures(two_plan, tmp_path, capsys):
    plan, letter = tmp_path / "plan.json", tmp_path / "letter.json"
    plan.write_text(json.dumps(two_plan))
    letter.write_text(json.dumps(TWO_LETTER))
    gif, png = tmp_path / "o.gif", tmp_path / "o.png"
    assert main([str(plan), "--gif", str(gif), "--png", str(png), "--letter", str(letter), "--frames", "8"]) == 0
    out = capsys.readouterr().out
    assert "b1" in out and "b2" in out and "ok: 2 box(es) within 0.05 m" in out
    assert Image.open(gif).n_frames == 8 and png.stat().st_size > 0
    bad = copy.deepcopy(two_plan)
    bad["final_state"]["pose(b2)"][0] += 0.5
    plan.write_text(json.dumps(bad))
    assert main([str(plan), "--tolerance", "0.05"]) == 1
    assert "FAILED: b2: 0.500 m" in capsys.readouterr().out
    assert main([str(tmp_path / "missing.json")]) == 2
    assert "cannot read the plan" in capsys.readouterr().err
