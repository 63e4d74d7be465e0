"""Digit: the model in PlaCo, the whole-body IK check, the fitted stance regions, both examples
solved and IK-checked, the replay page rendered by a real (headless) browser."""

from __future__ import annotations

import copy
import json
import math
import shutil
import subprocess
from importlib import resources

import numpy as np
import pytest

from gtpmip.robots.digit import model
from gtpmip.robots.digit.check import IKCheckError, check_plan, require_realisable
from gtpmip.robots.digit.ik import (
    FEET_APART,
    Grasp,
    Stance,
    Tolerances,
    WholeBodyIK,
    default_ik,
    feet_frames,
    polygon_margin,
    support_polygon,
)
from gtpmip.robots.digit.regions import RegionError, ik_at, load_regions, relative

from .conftest import shared_path

FRAMES = ("trunk", "left_foot", "right_foot", "left_hand", "right_hand", "left_hip_yaw", "head_base", "head_pitch", "camera")


@pytest.fixture(scope="module")
def ik() -> WholeBodyIK:
    return default_ik()


# --------------------------------------------------------------------------- the model


def test_stored_urdf_is_what_the_generator_builds_and_is_package_data():
    assert model.URDF_PATH.read_text(encoding="utf-8") == model.urdf_text(), \
        "robots/digit/digit.urdf is stale: run 'python -m gtpmip.robots.digit.model'"
    assert resources.files("gtpmip.robots.digit").joinpath("digit.urdf").is_file()
    assert resources.files("gtpmip.robots.digit").joinpath("stance_regions.json").is_file()


def test_model_in_placo_joints_limits_frames(ik):
    rob = ik.robot
    names = list(rob.joint_names())
    assert len(names) == 22 and rob.model.nq == 7 + 22   # floating base + 11 joints per side
    assert names == model.actuated_joint_names()
    frames = set(rob.frame_names())
    assert set(FRAMES) <= frames
    for side in ("left", "right"):
        for j in model.joints(side):
            if j.axis:
                assert np.allclose(rob.get_joint_limits(f"{side}_{j.name}"), [j.lower, j.upper], atol=1e-9)
    # the right limits mirror the left ones exactly as the figures list them
    assert np.allclose(rob.get_joint_limits("right_hip_flexion"), [-1.5708, 1.0472])
    assert np.allclose(rob.get_joint_limits("right_knee"), [-0.8727, 1.2392])
    assert math.isclose(rob.total_mass(), sum(model.MASS.values()) * 2 - model.MASS["torso"], rel_tol=1e-9)


def _limits(cell: str) -> tuple[float, float]:
    cell = cell.strip()
    if cell.startswith("±"):
        return -float(cell[1:]), float(cell[1:])
    lo, hi = cell.split("…")
    return float(lo), float(hi)


def test_model_matches_the_figures_text():
    """The tables in robots/digit/model.py are the figures of ../shared/digit_kinematics.md."""
    text = shared_path("digit_kinematics.md").read_text(encoding="utf-8")
    rows = {line.split("|")[1].split()[0]: [c.strip() for c in line.split("|")[1:-1]]
            for line in text.splitlines() if line.startswith("| ") and "→" in line and "parent" not in line}
    assert len(rows) == len(model.LEFT)
    for j in model.LEFT:
        cells = rows[j.name]
        assert cells[1].replace(" ", "") == f"{j.parent}→{j.child}" or j.child in cells[1]
        assert np.allclose([float(x) for x in cells[2].split(",")], j.xyz)
        assert np.allclose([float(x) for x in cells[3].split(",")], j.rpy)
        if j.axis:
            assert (j.axis == -1) == (cells[4] == "-z")
            assert np.allclose(_limits(cells[5]), (j.lower, j.upper))
            right = model.joints("right")[model.LEFT.index(j)]
            assert np.allclose(_limits(cells[6]), (right.lower, right.upper))


def test_standing_posture_is_flat_balanced_and_digit_sized(ik):
    ik.place_standing(Stance(0.3, -0.2, 0.7))
    left, right = feet_frames(Stance(0.3, -0.2, 0.7))
    r = ik.measure(left, right, Grasp((0.0, 0.0, 1.0), 0.0))
    assert r.foot_position_error < 1e-6 and r.foot_angle_error < 1e-6
    assert r.com_margin > 0.02 and r.trunk_tilt < 0.02
    trunk = ik.robot.get_T_world_frame("trunk")[:3, 3]
    assert 0.9 <= trunk[2] <= 1.0            # "torso origin about 0.9-1.0 m above the floor"
    feet = [ik.robot.get_T_world_frame(f)[:3, 3] for f in ("left_foot", "right_foot")]
    assert math.isclose(np.linalg.norm(feet[0] - feet[1]), FEET_APART, abs_tol=1e-6)


# --------------------------------------------------------------------------- the IK check


def test_reachable_target_succeeds(ik):
    r = ik.check(Stance(1.0, 2.0, math.pi / 2), Grasp((1.05, 2.4, 0.9), math.pi / 2 + 0.1))
    assert r.ok, r.failures
    assert r.hand_position_error < 0.002 and r.hand_angle_error < 0.01
    assert r.com_margin >= ik.tol.com_margin and r.joint_limit_excess == 0.0
    assert len(r.q) == 29


@pytest.mark.parametrize("where,grasp", [
    ("2 m away", Grasp((2.0, 0.0, 1.0), 0.0)),
    ("floor level behind", Grasp((-0.35, 0.0, 0.05), math.pi)),
    ("far to the side, grasp angle against the reach", Grasp((0.3, 0.45, 1.0), -0.35)),
])
def test_out_of_reach_is_refused(ik, where, grasp):
    r = ik.check(Stance(0.0, 0.0, 0.0), grasp)
    assert not r.ok, where
    assert r.failures and any("hand" in f or "forearm" in f or "torso" in f for f in r.failures)


def test_verdict_follows_the_tolerances(ik):
    strict = WholeBodyIK(Tolerances(hand_position=1e-7))
    args = (Stance(0, 0, 0), Grasp((0.55, 0.1, 0.83), 0.2))
    assert ik.check(*args).ok
    assert not strict.check(*args).ok


def test_support_polygon_and_margin():
    left, right = feet_frames(Stance(0, 0, 0))
    poly = support_polygon(left, right)
    assert math.isclose(polygon_margin(np.zeros(2), poly),
                        min(model.FOOT_SIZE[0] / 2, FEET_APART / 2 + model.FOOT_SIZE[1] / 2))
    assert len(poly) == 4
    assert polygon_margin(np.array([0.3, 0.0]), poly) < 0


# --------------------------------------------------------------------------- stance regions


def test_region_world_rows_agree_with_relative_coordinates():
    reg = load_regions().regions[0]
    rng = np.random.default_rng(5)
    for _ in range(200):
        yaw = rng.choice([0.0, math.pi / 2, math.pi, -math.pi / 2])
        st = Stance(*rng.uniform(-2, 2, 2), yaw)
        obj = np.array([st.x, st.y]) + rng.uniform(-0.8, 0.8, 2)
        theta = yaw + rng.uniform(-0.4, 0.4)
        M, k, c = reg.world_rows(yaw)
        inside_world = bool(np.all(M @ (obj - [st.x, st.y]) + k * theta <= c + 1e-9))
        assert inside_world == bool(reg.contains(relative(st, obj, theta))[0])


def test_regions_are_sound_on_fresh_samples(ik):
    """Every stance inside each fitted region passes the IK (default tolerances), 200 fresh poses per
    region, drawn with a seed the fit never used and placed at random world stances and headings."""
    rng = np.random.default_rng(20261213)
    regions = load_regions()
    assert len(regions.regions) >= 3
    for reg in regions.regions:
        assert reg.stats["volume_fraction"] > 0.25, "the region should not be trivially small"
        bad = []
        for r in reg.sample(200, rng):
            st = Stance(*rng.uniform(-3, 3, 2), rng.choice([0.0, math.pi / 2, math.pi, -math.pi / 2]))
            res = ik_at(ik, r, reg.z, reg.width, st)
            if not res.ok:
                bad.append((r.round(3).tolist(), res.failures))
        assert not bad, f"z={reg.z}: {len(bad)} of 200 fresh stances fail the IK, e.g. {bad[:3]}"


def test_region_excludes_what_ik_refuses(ik):
    reg = load_regions().at(1.13)
    assert not reg.contains(np.array([2.0, 0.0, 0.0]))[0]
    assert not reg.contains(np.array([0.05, 0.0, 0.0]))[0]
    with pytest.raises(RegionError, match="no stance region for an object at z=0.5"):
        load_regions().at(0.5)


# --------------------------------------------------------------------------- the examples


@pytest.fixture(scope="module")
def plans():
    import time

    from gtpmip.examples.digit.run import plan_task

    out = {}
    for name in ("shelf_stocking", "table_serving"):
        t0 = time.perf_counter()
        plan, check = plan_task(name, time_limit=60)
        out[name] = (plan, check, time.perf_counter() - t0)
    return out


@pytest.mark.parametrize("name,items", [("shelf_stocking", 4), ("table_serving", 3)])
def test_examples_solve_validate_and_pass_the_ik(plans, name, items):
    plan, check, wall = plans[name]
    assert plan.status == "optimal" and plan.valid, plan.message
    assert len(plan.steps) == 2 * items
    assert len(check.steps) == 2 * items and check.ok, [s.line() for s in check.failures]
    heights = {round(s.grasp.center[2], 2) for s in check.steps}
    assert heights == {0.8, 0.83, 1.13}     # table, low and high shelf boards
    for s in check.steps:   # the grasp-angle constraint of the domain
        assert abs(math.remainder(s.grasp.angle - s.stance.yaw, 2 * math.pi)) <= 0.35 + 1e-6
    print(f"\n{name}: solve {plan.timing_s['solve']:.2f} s (total {plan.timing_s['total']:.2f} s), "
          f"{len(check.steps)} IK checks in {check.time_s:.3f} s, wall {wall:.1f} s")


def test_plan_stances_lie_in_the_fitted_regions(plans):
    """The pick and place guards are the regions: every planned stance and grasp angle is inside."""
    regions = load_regions()
    for name, (plan, check, _) in plans.items():
        for s in check.steps:
            reg = regions.at(round(s.grasp.center[2], 6))
            r = relative(s.stance, s.grasp.center[:2], s.grasp.angle)
            assert reg.contains(r, tol=1e-6)[0], (name, s.line())


def test_tasks_refuse_items_off_their_surfaces():
    from gtpmip.examples.digit.scene import stocking_room
    from gtpmip.examples.digit.tasks import transfer_task

    with pytest.raises(ValueError, match=r"task 'bad': the target \(0.5, 0.0\) of item 'x' is not on surface "
                                         r"'shelf_low'"):
        transfer_task("bad", stocking_room(), [("x", "side_table", (1.8, 0.0), "shelf_low", (0.5, 0.0))])
    with pytest.raises(KeyError, match="scene 'stocking_room' has no surface 'attic'"):
        transfer_task("bad", stocking_room(), [("x", "attic", (1.8, 0.0), "shelf_low", (-0.1, 0.0))])


def test_ik_check_is_an_error_for_an_unreachable_step(plans):
    plan, _, _ = plans["table_serving"]
    bad = copy.deepcopy(plan.to_dict())
    step = bad["steps"][1]
    step["after"]["robot"] = [step["after"]["robot"][0], step["after"]["robot"][1] - 0.8]
    with pytest.raises(IKCheckError, match=r"1 of 6 plan steps fail the whole-body IK:\n  t=1 "):
        require_realisable(bad)
    del bad["steps"][2]["params"]["theta"]
    with pytest.raises(IKCheckError, match=r"plan step 2 \(pick_shelf_\w+\): needs robot, heading"):
        check_plan(bad)


# --------------------------------------------------------------------------- replay


@pytest.mark.parametrize("name", ["shelf_stocking", "table_serving"])
def test_replay_walks_balanced_and_delivers_the_items(plans, ik, name):
    """Every frame: a foot flat on the floor, the CoM over the feet on the floor; feet lift while
    walking; the items end where the plan puts them and the robot at its last stance."""
    from gtpmip.robots.digit.replay import build_timeline

    plan = json.loads(plans[name][0].to_json())
    timeline, ik = build_timeline(plan, ik)
    rob, lifted = ik.robot, 0
    for frame in timeline.frames:
        rob.state.q = frame.q
        rob.update_kinematics()
        feet = [rob.get_T_world_frame(f) for f in ("left_foot", "right_foot")]
        down = [T for T in feet if T[2, 3] < 1e-4]
        assert down, "both feet in the air"
        assert all(abs(T[2, 2] - 1) < 1e-4 for T in down), "a foot on the floor is not flat"
        poly = support_polygon(down[0], down[-1])
        assert polygon_margin(rob.com_world(), poly) > 0.0, "CoM outside the support"
        lifted += len(down) == 1
    assert lifted > 100
    final = timeline.frames[-1]
    for name, value in plan["final_state"].items():
        if name.startswith("pose("):
            assert np.allclose(final.items[name[5:-1]][:3, 3], value, atol=1e-9)
    last = plan["steps"][-1]["after"]["robot"]
    mid = (feet[0][:2, 3] + feet[1][:2, 3]) / 2
    assert np.allclose(mid, last, atol=1e-3)


def test_live_view_serves_the_replay(plans):
    from gtpmip.robots.digit.replay import view_live

    plan = _short(plans["table_serving"][0])
    vis, url = view_live(plan)
    try:
        assert url.startswith("http://") and "/static/" in url
    finally:
        vis.window.server_proc.kill()
        vis.window.server_proc.wait()


def _short(plan) -> dict:
    d = json.loads(plan.to_json())
    d["steps"] = d["steps"][:1]
    return d


def test_view_cli_writes_the_page_and_reports_bad_input(plans, tmp_path, capsys):
    from gtpmip.cli.main import main

    path = tmp_path / "plan.json"
    path.write_text(json.dumps(_short(plans["table_serving"][0])))
    out = tmp_path / "replay.html"
    assert main(["view", str(path), "--html", str(out)]) == 0
    html = out.read_text(encoding="utf-8")
    assert "MeshCat.Viewer" in html and html.count("handle_command_bytearray") > 40
    assert main(["view", str(tmp_path / "missing.json")]) == 2
    assert "missing.json: cannot read the plan" in capsys.readouterr().err
    d = json.loads(path.read_text())
    del d["checks"]["scene"]
    path.write_text(json.dumps(d))
    assert main(["view", str(path), "--html", str(out)]) == 2
    assert "no checks.scene" in capsys.readouterr().err


def _set(d: dict, path: tuple, value) -> None:
    for key in path[:-1]:
        d = d[key]
    if value is DELETE:
        del d[path[-1]]
    else:
        d[path[-1]] = value


DELETE = object()
MALFORMED = [  # (field, value, what the error says): each ended in a traceback inside the replay
    (("checks", "scene", "blocks", 0, "color"), DELETE, "checks.scene.blocks[0]: has no 'color'"),
    (("checks", "scene", "blocks", 0, "size"), -1, "checks.scene.blocks[0].size: -1, not 3 numbers"),
    (("checks", "scene", "start", 1), None, "checks.scene.start: None, not a finite number"),
    (("steps", 0, "action"), 3, "steps[0].action: an int, not a name"),
    (("steps", 0, "t"), "x", "steps[0].t: 'x', not a step number"),
    (("steps", 0, "after", "robot", 1), 1e308, "steps[0].after.robot: 1e+308, more than 1000 from zero"),
    (("steps", 0, "before", "pose(jam)", 2), "x", "steps[0].before.pose(jam): 'x', not a finite number"),
    (("initial_state", "pose(juice)"), None, "initial_state.pose(juice): None, not 3 numbers"),
    (("steps",), [], "steps: the plan has no steps to replay"),
    ((), [1, 2], "the plan JSON is a list, not an object")]


@pytest.mark.parametrize("field, value, message", MALFORMED, ids=[m[2].split(":")[0] for m in MALFORMED])
def test_the_replay_names_the_field_a_malformed_plan_breaks(plans, field, value, message, tmp_path, capsys):
    from gtpmip.cli.main import main

    d = _short(plans["table_serving"][0])
    d = value if field == () else d
    if field:
        _set(d, field, value)
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(d))
    assert main(["view", str(path), "--html", str(tmp_path / "replay.html")]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("name", ["shelf_stocking", "table_serving"])
def test_the_replay_reads_a_plan_as_the_example_hands_it_over_and_as_json(plans, name):
    """``examples/digit/run.py --html`` passes ``Plan.to_dict()``, whose scene holds tuples (a first
    version of the format check refused them); ``gtpmip view`` reads the JSON, all lists."""
    from gtpmip.robots.digit.plan_format import check_replay_plan

    check_replay_plan(plans[name][0].to_dict())
    check_replay_plan(json.loads(plans[name][0].to_json()))


def _screen(point, target, offset, size=(800, 600), fov=75.0):
    """Pixel of a world point for meshcat's default camera at target + offset looking at target."""
    eye = target + offset
    f = (target - eye) / np.linalg.norm(target - eye)
    r = np.cross(f, [0, 0, 1.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = point - eye
    t = math.tan(math.radians(fov) / 2)
    x, y = (d @ r) / ((d @ f) * t * size[0] / size[1]), (d @ u) / ((d @ f) * t)
    return np.array([(x + 1) / 2 * size[0], (1 - y) / 2 * size[1]])


def test_replay_page_renders_the_robot_in_headless_chromium(plans, tmp_path):
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        pytest.skip("needs Debian's 'chromium' (apt-get install chromium; .ci/run installs it)")
    from PIL import Image

    from gtpmip.robots.digit.replay import build_timeline, camera_pose, export_html

    plan = _short(plans["table_serving"][0])
    timeline, ik = build_timeline(plan)
    shots = {}
    for show in (True, False):
        page = export_html(plan, tmp_path / f"replay_{show}.html", play=False, ik=ik, show_robot=show,
                           timeline=timeline)
        png = tmp_path / f"shot_{show}.png"
        subprocess.run([browser, "--headless", "--no-sandbox", "--enable-unsafe-swiftshader",
                        "--use-angle=swiftshader", "--window-size=800,600", "--virtual-time-budget=5000",
                        f"--screenshot={png}", page.as_uri()], check=True, capture_output=True, timeout=120)
        shots[show] = np.asarray(Image.open(png).convert("RGB"), dtype=int)
    diff = np.abs(shots[True] - shots[False]).max(axis=2) > 30
    ys, xs = np.nonzero(diff)
    assert len(xs) > 800, f"only {len(xs)} pixels differ: the robot is not drawn"
    target, offset = camera_pose(plan["checks"]["scene"])
    x, y = plan["initial_state"]["robot"]
    head, feet = (_screen(np.array([x, y, z]), target, offset) for z in (1.45, 0.0))
    lo, hi = np.minimum(head, feet) - 40, np.maximum(head, feet) + 40
    inside = (xs >= lo[0]) & (xs <= hi[0]) & (ys >= lo[1]) & (ys <= hi[1])
    assert inside.mean() > 0.95, f"robot pixels around {xs.mean():.0f},{ys.mean():.0f}, expected in {lo}-{hi}"
    assert shots[True].std() > 10   # a rendered scene, not a blank page
