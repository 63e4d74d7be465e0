"""The Hybrid Funnel Graph: soundness on random problems, JAX == numpy, mutexes, termination.

Soundness is checked against ground truth made by simulation: random action
sequences with random controls, kept only while every precondition, guard,
action-conditioned union and 'always' constraint holds exactly.  Every such
trajectory is a prefix of a possible plan, so every one of its actions must
be in ``level(t).actions`` (controls within the level's control bounds),
every state inside the level's bounds, every true atom possible, every
false atom possibly false, and no two true atoms marked mutex.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest

import gtpmip
from gtpmip.dsl import Domain, Vec, any_of, between, norm, sum_squares
from gtpmip.dsl.expr import Expr, Sym
from gtpmip.hfg import build_graph
from gtpmip.hfg.ground import GroundTask, ground
from tests.conftest import shared_path
from tests.generators import random_hybrid, random_symbolic

PAPER = ["task1", "task2", "task3", "task4", "task5", "serve"]
EPS = 1e-9


# --------------------------------------------------------------------------- random problems


def _robot(i: int) -> Expr:
    return Expr.of(Sym("state", "robot", (), i, size=2))


def hybrid_problem(seed: int):
    """``random_hybrid(seed)``, with 'always' constraints added on some seeds (the generator has none)."""
    p = random_hybrid(seed)
    rng = np.random.default_rng(10_000 + seed)
    start = [p.ir.init_values[Sym("state", "robot", (), i)] for i in range(2)]
    if seed % 3 == 0:  # a half-plane containing the start
        ang = rng.uniform(0, 2 * np.pi)
        nx, ny = round(float(np.cos(ang)), 3), round(float(np.sin(ang)), 3)
        c = nx * start[0] + ny * start[1] + round(float(rng.uniform(0.3, 2.5)), 2)
        p.always(_robot(0) * nx + _robot(1) * ny <= c)
    if seed % 5 == 1:  # a union: left of a line or above another
        p.always(any_of(_robot(0) <= start[0] + round(float(rng.uniform(0.2, 1.5)), 2),
                        _robot(1) >= start[1] - round(float(rng.uniform(0.2, 1.5)), 2)))
    return p


def norm_problem(seed: int):
    """A robot stepping with a norm-bounded control to dock at stations (norm guards, equalities)."""
    rng = np.random.default_rng(seed)
    d = Domain(f"dock_{seed}")
    Station = d.type("station")
    free = d.predicate("free")
    docked = d.predicate("docked", Station)
    robot = d.variable("robot", shape=2)
    where = d.variable("site", Station, shape=2)
    speed = round(float(rng.uniform(0.5, 1.2)), 2)
    reach = round(float(rng.uniform(0.2, 0.6)), 2)

    @d.action
    def go(a):
        v = a.control("v", shape=2)
        a.requires(free, norm(v) <= speed)
        a.sets(robot, robot + v)

    @d.action
    def dock(a, s: Station):
        a.requires(free, norm(robot - where[s]) <= reach)
        a.causes(docked(s), ~free)

    @d.action
    def undock(a, s: Station):
        w = a.control("w", shape=2)
        a.requires(docked(s), w[0] == 0.5 * w[1], between(-1.0, w, 1.0))
        a.causes(free, ~docked(s))
        a.sets(robot, robot + w)

    p = d.problem(f"dock_{seed}")
    names = p.objects(Station, *[f"s{i}" for i in range(int(rng.integers(1, 3)))])
    p.init(free, robot == [round(float(v), 2) for v in rng.uniform(-1, 1, 2)])
    for s in names:
        p.init(where[s] == [round(float(v), 2) for v in rng.uniform(-2.5, 2.5, 2)])
    p.goal(*[docked(s) for s in names[:1]])
    if seed % 2:
        p.always(sum_squares(robot) <= 16.0)
    p.minimize(sum_squares(gtpmip.delta(robot)))
    return p


def mixed_problem(seed: int):
    """Random STRIPS atoms mixed with a 2-D point: guards on it, and actions that move, reset or
    ignore it (so atoms are added by actions that neither read nor write the point)."""
    rng = np.random.default_rng(seed)
    d = Domain(f"mixed_{seed}")
    n_atoms = int(rng.integers(3, 6))
    preds = [d.predicate(f"p{i}") for i in range(n_atoms)]
    x = d.variable("x", shape=2)
    for k in range(int(rng.integers(3, 7))):
        perm = rng.permutation(n_atoms)
        pos, neg = perm[:int(rng.integers(0, 2))], perm[2:2 + int(rng.integers(0, 2))]
        rest = rng.permutation(n_atoms)
        add, dele = rest[:int(rng.integers(0, 2))], rest[2:2 + int(rng.integers(0, 2))]
        kind = rng.choice(["none", "move", "reset", "place"])
        guard = rng.choice(["none", "box", "disc"], p=[0.4, 0.3, 0.3])
        centre = np.round(rng.uniform(-2, 2, 2), 2)
        radius = round(float(rng.uniform(0.5, 2.0)), 2)
        step = round(float(rng.uniform(0.5, 1.5)), 2)
        d.action(_mixed_action(f"a{k}", preds, x, pos, neg, add, dele, kind, guard, centre, radius, step))
    p = d.problem(f"mixed_{seed}")
    p.init(*[preds[i] for i in np.flatnonzero(rng.random(n_atoms) < 0.4)], x == [0.0, 0.0])
    p.goal(preds[int(rng.integers(n_atoms))])
    return p


def _mixed_action(name, preds, x, pos, neg, add, dele, kind, guard, centre, radius, step):
    """One action of :func:`mixed_problem` (a closure: the DSL reads object parameters from the signature)."""
    def body(a):
        a.requires(*[preds[i] for i in pos], *[~preds[i] for i in neg])
        if guard == "box":
            a.requires(between(list(centre - radius), x, list(centre + radius)))
        elif guard == "disc":
            a.requires(sum_squares(x - list(centre)) <= radius ** 2)
        a.causes(*[preds[i] for i in add], *[~preds[i] for i in dele if i not in add])
        if kind == "move":
            v = a.control("v", shape=2, lower=-step, upper=step)
            a.sets(x, x + v)
        elif kind == "reset":
            a.sets(x, Vec([float(c) for c in centre]))
        elif kind == "place":
            g = a.control("g", shape=2)
            a.requires(sum_squares(x - g) <= step ** 2)
            a.sets(x, g)

    body.__name__ = name
    return body


# --------------------------------------------------------------------------- trajectories


def _holds(gc, z) -> bool:
    return gc.holds(z, tol=EPS)


def _union_holds(union, z) -> bool:
    return any(all(_holds(c, z) for c in reg) for reg in union)


def _affine_u(gc, x: np.ndarray, n: int):
    """An affine constraint over z = [x, u] as ``a . u + b`` with x fixed (None if not affine)."""
    low = gc.lowered
    if not low.is_affine:
        return None
    nu = max([c - n + 1 for c in low.cols if c >= n] + [0])
    a, b = np.zeros(nu), low.const
    for c, k in zip(low.cols, low.lin):
        if c >= n:
            a[c - n] += k
        else:
            b += k * x[c]
    return a, b


def _sample_region(region, x, n, nu, rng) -> np.ndarray | None:
    """A point of a region of affine constraints on a 2-D control (a box or a segment)."""
    eqs, ineqs = [], []
    for gc in region:
        ab = _affine_u(gc, x, n)
        if ab is None:
            return None
        a = np.zeros(nu)
        a[:len(ab[0])] = ab[0]
        (eqs if gc.sense == "==" else ineqs).append((a, ab[1]))
    if eqs and nu == 2:
        a, b = eqs[0]
        u0 = -b * a / (a @ a)
        d = np.array([-a[1], a[0]]) / np.linalg.norm(a)
        s_lo, s_hi = -6.0, 6.0
        for c, e in ineqs:
            cd, rhs = c @ d, -(e + c @ u0)
            if abs(cd) > 1e-12:
                s_lo, s_hi = (max(s_lo, rhs / cd), s_hi) if cd < 0 else (s_lo, min(s_hi, rhs / cd))
        return u0 + rng.uniform(s_lo, s_hi) * d if s_lo <= s_hi else None
    lo, hi = np.full(nu, -6.0), np.full(nu, 6.0)
    for c, e in ineqs:
        nz = np.flatnonzero(c)
        if len(nz) == 1:
            k = nz[0]
            if c[k] > 0:
                hi[k] = min(hi[k], -e / c[k])
            else:
                lo[k] = max(lo[k], -e / c[k])
    return rng.uniform(lo, hi) if np.all(lo <= hi) else None


def _candidates(task: GroundTask, a, x, rng, targets) -> list[np.ndarray]:
    nu = a.n_controls
    if nu == 0:
        return [np.zeros(0)]
    lo, hi = a.control_lower, a.control_upper
    out = []
    robot = [i for i, s in enumerate(task.state_names) if s.startswith("robot") or s in ("xr", "yr")][:2]
    if np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)):
        out.append(rng.uniform(lo, hi))
        out.append(np.where(rng.random(nu) < 0.5, lo, hi))
        if nu == 2 and len(robot) == 2:
            for tgt in targets:
                out.append(np.clip(tgt - x[robot], lo, hi))
    else:
        for union in a.conditioned:
            for reg in union:
                u = _sample_region(reg, x, task.n_state, nu, rng)
                if u is not None:
                    out.append(u)
        if all(g.lowered.is_affine for g in a.guards) and a.guards:
            u = _sample_region(a.guards, x, task.n_state, nu, rng)  # on the guards' lines and boxes
            if u is not None:
                out.append(u)
        if nu == 2 and len(robot) == 2:
            for tgt in targets:  # toward a target, any length
                d = tgt - x[robot]
                out.append(d * rng.uniform(0, 1.2) / max(np.linalg.norm(d), 1e-9))
            for _ in range(4):  # near the robot (placement points, norm-bounded steps)
                ang, r = rng.uniform(0, 2 * np.pi), rng.uniform(0, 1.2)
                out.append(x[robot] + r * np.array([np.cos(ang), np.sin(ang)]))
                out.append(r * np.array([np.cos(ang), np.sin(ang)]))
            out.append(x[robot].copy())
        out.append(np.clip(rng.normal(0, 1.5, nu), lo, hi))
    rng.shuffle(out)
    return out


def _targets(task: GroundTask, x: np.ndarray, rng) -> list[np.ndarray]:
    """Points worth driving to: objects' positions and random points."""
    pts = []
    names = task.state_names
    for i, s in enumerate(names):
        if s.endswith("[0]") and not s.startswith("robot") and i + 1 < len(names):
            pts.append(x[[i, i + 1]])
        elif s.startswith("x") and s != "xr" and ("y" + s[1:]) in names:  # HPD objects: xb3, yb3
            pts.append(x[[i, names.index("y" + s[1:])]])
    pts.append(rng.uniform(-2.5, 2.5, 2))
    k = int(rng.integers(len(pts)))
    return [pts[k], pts[-1]]


def trajectories(task: GroundTask, rng, count: int, length: int):
    """Random valid trajectories: lists of (atoms, state, step) per level, step = (action, u) or None."""
    out = []
    x0 = task.init_state.copy()
    if not all(_union_holds(u, x0) for u in task.always):
        return out
    for _ in range(count):
        x, atoms, traj = x0.copy(), task.init_atoms.copy(), []
        for _t in range(length):
            step = None
            if rng.random() > 0.1:
                ok = ~(task.pre_pos_mask & ~atoms).any(axis=1) & ~(task.pre_neg_mask & atoms).any(axis=1)
                acts = rng.permutation(np.flatnonzero(ok))
                targets = _targets(task, x, rng)
                for ai in acts[:6]:
                    a = task.actions[ai]
                    for u in _candidates(task, a, x, rng, targets)[:12]:
                        z = np.concatenate([x, u])
                        if not all(_holds(g, z) for g in a.guards):
                            continue
                        if not all(_union_holds(un, z) for un in a.conditioned):
                            continue
                        x2 = x.copy()
                        for col, low in a.effects:
                            x2[col] = low.value(z)
                        if not all(_union_holds(un, x2) for un in task.always):
                            continue
                        step = (int(ai), u, x2)
                        break
                    if step is not None:
                        break
            traj.append((atoms.copy(), x.copy(), None if step is None else step[:2]))
            if step is not None:
                a = task.actions[step[0]]
                atoms = atoms.copy()
                atoms[a.delete] = False
                atoms[a.add] = True
                x = step[2]
        traj.append((atoms.copy(), x.copy(), None))
        out.append(traj)
    return out


def check_sound(task: GroundTask, graph, trajs) -> int:
    """Assert every trajectory lies inside the graph; returns the number of real steps checked."""
    steps = 0
    for traj in trajs:
        for t, (atoms, x, step) in enumerate(traj):
            lv = graph.level(t)
            assert lv.t == t
            where = f"{task.problem.name} level {t}"
            assert np.all(lv.atoms[atoms]), f"{where}: a true atom is not possible"
            assert np.all(lv.atoms_false[~atoms]), f"{where}: a false atom is not possibly false"
            true = np.flatnonzero(atoms)
            if len(true) > 1:
                M = lv.mutex_matrix()
                assert not M[np.ix_(true, true)].any(), f"{where}: two co-occurring atoms marked mutex"
            bad = np.flatnonzero((x < lv.lower - EPS) | (x > lv.upper + EPS))
            assert not len(bad), (f"{where}: {task.state_names[bad[0]]} = {x[bad[0]]} outside "
                                  f"[{lv.lower[bad[0]]}, {lv.upper[bad[0]]}]")
            if step is None:
                continue
            a, u = step
            assert a in set(lv.actions.tolist()), f"{where}: {task.actions[a].name} pruned"
            lo, hi = lv.control_lower[a], lv.control_upper[a]
            assert np.all(u >= lo - EPS) and np.all(u <= hi + EPS), \
                f"{where}: {task.actions[a].name} controls {u} outside [{lo}, {hi}]"
            steps += 1
    return steps


# --------------------------------------------------------------------------- soundness


@pytest.mark.parametrize("chunk", range(4))
def test_sound_on_random_hybrid_problems(chunk):
    """200 random pick-and-place problems (50 per chunk), 40 trajectories of 6 steps each."""
    total = 0
    for seed in range(chunk * 50, chunk * 50 + 50):
        task = ground(hybrid_problem(seed).ir)
        graph = build_graph(task, max_levels=6, backend="numpy")  # the JAX path: identical (tested below)
        trajs = trajectories(task, np.random.default_rng(seed), 40, 6)
        total += check_sound(task, graph, trajs)
        for t in range(1, 7):  # levels only grow
            a, b = graph.level(t - 1), graph.level(t)
            assert np.all(b.atoms[a.atoms]) and np.all(b.lower <= a.lower) and np.all(b.upper >= a.upper)
    assert total > 2000  # the check saw real actions, not only idle steps


def test_sound_with_norms_and_equalities():
    total = 0
    for seed in range(30):
        task = ground(norm_problem(seed).ir)
        graph = build_graph(task, max_levels=6, backend="numpy")
        total += check_sound(task, graph, trajectories(task, np.random.default_rng(seed), 30, 6))
    assert total > 300


def test_sound_on_mixed_problems():
    total = 0
    for seed in range(60):
        task = ground(mixed_problem(seed).ir)
        graph = build_graph(task, max_levels=6, backend="numpy")
        total += check_sound(task, graph, trajectories(task, np.random.default_rng(seed), 30, 6))
    assert total > 2000


def test_sound_on_random_symbolic_problems():
    for seed in range(100):
        task = ground(random_symbolic(seed).ir)
        graph = build_graph(task, max_levels=8, backend="numpy")
        check_sound(task, graph, trajectories(task, np.random.default_rng(seed), 30, 8))


@pytest.mark.parametrize("name", ["task3", "serve"])
def test_sound_on_paper_tasks(name):
    d = shared_path("hpd", "paper", name)
    task = ground(gtpmip.load(str(d / "domain.hpd"), str(d / "problem.hpd")))
    graph = build_graph(task, backend="numpy")
    assert check_sound(task, graph, trajectories(task, np.random.default_rng(1), 40, 10)) > 100


def test_pick_place_bounds_are_finite_and_tight():
    """place's point g has no bounds of its own: the guard and the letter's segment must bound it."""
    from gtpmip.examples.warehouse.tasks import task3

    task = ground(task3().ir)
    graph = build_graph(task, backend="numpy")
    for lv in graph.levels:
        assert np.all(np.isfinite(lv.lower)) and np.all(np.isfinite(lv.upper))
        for a in lv.actions:
            act = task.actions[a]
            assert np.all(np.isfinite(lv.control_lower[a])) and np.all(np.isfinite(lv.control_upper[a]))
            if act.schema.name == "place":  # the letter I: x = 3, 0 <= y <= 5
                assert lv.control_lower[a][0] >= 3 - 1e-4 and lv.control_upper[a][0] <= 3 + 1e-4
                assert lv.control_lower[a][1] >= -1e-4 and lv.control_upper[a][1] <= 5 + 1e-4


# --------------------------------------------------------------------------- JAX == numpy


def _same_graph(a, b) -> None:
    assert len(a.levels) == len(b.levels)
    assert a.first_goal_level == b.first_goal_level and a.leveled_off_at == b.leveled_off_at
    assert a.unsolvable_reason == b.unsolvable_reason
    for x, y in zip(a.levels, b.levels):
        assert x.same_as(y), f"level {x.t} differs"


@pytest.mark.parametrize("name", PAPER)
def test_jax_equals_numpy_on_paper_tasks(name):
    d = shared_path("hpd", "paper", name)
    task = ground(gtpmip.load(str(d / "domain.hpd"), str(d / "problem.hpd")))
    _same_graph(build_graph(task, backend="jax"), build_graph(task, backend="numpy"))


def test_jax_equals_numpy_on_random_problems():
    """The first 100 hybrid problems of the soundness test and 40 of each other family (a few
    compilations: problems of similar size share padded shapes)."""
    problems = [hybrid_problem(s) for s in range(100)]
    problems += [gen(s) for s in range(40) for gen in (random_symbolic, norm_problem, mixed_problem)]
    for p in problems:
        task = ground(p.ir)
        a, b = build_graph(task, max_levels=8, backend="jax"), build_graph(task, max_levels=8, backend="numpy")
        _same_graph(a, b)
        for t in range(len(a.levels), len(a.levels) + 2):  # on-demand levels too
            assert a.level(t).same_as(b.level(t))


def test_growing_graph_compiles_once():
    from gtpmip.hfg import levels_jax

    task = ground(hybrid_problem(7).ir)
    build_graph(task, max_levels=3)
    before = levels_jax.COMPILES["step"]
    g = build_graph(task, max_levels=40)
    g.level(45)
    assert levels_jax.COMPILES["step"] == before


def test_levels_asked_for_by_two_threads_at_once_are_built_once_and_in_order():
    """A solve may build two models at once (gtpmip.solve.policy.horizon._skeletons_solved), each asking the graph
    for levels past the built ones: both threads get the levels one thread alone builds."""
    import threading

    task = ground(hybrid_problem(7).ir)
    alone = build_graph(task, max_levels=3)
    expected = [alone.level(t) for t in range(40)]
    shared = build_graph(task, max_levels=3)
    got: dict[str, list] = {}

    def ask(name: str) -> None:
        got[name] = [shared.level(t) for t in range(40)]

    threads = [threading.Thread(target=ask, args=(name,)) for name in ("a", "b")]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert [lv.t for lv in shared.levels] == list(range(len(shared.levels)))
    for levels in got.values():
        assert all(a.same_as(b) and a.t == b.t for a, b in zip(levels, expected))


# --------------------------------------------------------------------------- mutexes (STRIPS)


def _blocks(name: str) -> GroundTask:
    d = shared_path("benchmarks", "pddl", "blocks")
    return ground(gtpmip.load(str(d / "domain.pddl"), str(d / name)))


def test_blocks_4_0_goal_level():
    graph = build_graph(_blocks("probBLOCKS-4-0.pddl"))
    assert graph.first_goal_level is not None and 0 < graph.first_goal_level <= 6
    # without mutexes every goal atom is present much earlier: the mutexes delay the goal test
    lv = graph.level(graph.first_goal_level - 1)
    gp = graph.task.goal_pos
    assert not (lv.atoms[gp].all() and not lv.mutex_matrix()[np.ix_(gp, gp)].any())


def test_blocks_goal_level_at_most_optimal():
    rows = list(csv.DictReader(open(shared_path("benchmarks", "optimal.csv"))))
    checked = 0
    for row in rows:
        inst = row["instance"]
        if not inst.startswith("blocks/") or int(inst.split("-")[1]) > 7:
            continue
        graph = build_graph(_blocks(inst.split("/")[1]), backend="numpy")
        assert graph.first_goal_level is not None
        assert 0 < graph.first_goal_level <= int(row["optimal_length"]), inst
        checked += 1
    assert checked >= 9


def test_serial_mutexes_small():
    """Two actions that each add one atom can never make both true in one step (serial semantics)."""
    d = Domain("two")
    p_, q_ = d.predicate("p"), d.predicate("q")

    @d.action
    def make_p(a):
        a.causes(p_)

    @d.action
    def make_q(a):
        a.causes(q_)

    prob = d.problem("two")
    prob.goal(p_, q_)
    task = ground(prob.ir)
    graph = build_graph(task)
    assert graph.first_goal_level == 2
    i, j = task.atom_id[p_.atom], task.atom_id[q_.atom]
    assert graph.level(1).mutex_matrix()[i, j] and not graph.level(2).mutex_matrix()[i, j]
    assert [tuple(x) for x in graph.level(1).atom_mutex] == [(min(i, j), max(i, j))]


# --------------------------------------------------------------------------- termination


def test_hpdjl_example_is_unsolvable_with_reason():
    d = shared_path("hpd", "hpdjl-example")
    graph = build_graph(ground(gtpmip.load(str(d / "domain.hpd"), str(d / "problem.hpd"))))
    assert graph.first_goal_level is None
    assert "6*xr + 7*yr <= 10" in graph.unsolvable_reason and "initial state" in graph.unsolvable_reason
    assert graph.level(5).t == 5


def test_goal_atom_never_added_is_named():
    d = Domain("stuck")
    p_, q_ = d.predicate("p"), d.predicate("q")
    robot = d.variable("robot", shape=2)

    @d.action
    def move(a):
        v = a.control("v", shape=2, lower=-1, upper=1)
        a.sets(robot, robot + v)

    @d.action
    def make_p(a):
        a.causes(p_)

    prob = d.problem("stuck")
    prob.init(robot == [0.0, 0.0])
    prob.goal(p_, q_)
    graph = build_graph(ground(prob.ir), max_levels=200)
    assert graph.first_goal_level is None
    assert "(q)" in graph.unsolvable_reason and "never" in graph.unsolvable_reason
    assert len(graph.levels) < 10  # proved, not looped to max_levels (the robot's box grows forever)


def test_goal_value_never_reached_levels_off():
    d = Domain("fenced")
    robot = d.variable("robot", shape=2)
    done = d.predicate("done")

    @d.action
    def move(a):
        v = a.control("v", shape=2, lower=-1, upper=1)
        a.sets(robot, robot + v)

    @d.action
    def finish(a):
        a.causes(done)

    prob = d.problem("fenced")
    prob.init(robot == [0.0, 0.0])
    prob.always(between(-2.0, robot, 2.0))
    prob.goal(done, robot == [5.0, 0.0])
    graph = build_graph(ground(prob.ir))
    assert graph.first_goal_level is None and len(graph.levels) < 10
    assert "'robot[0] == 5' is never reached" in graph.unsolvable_reason
    assert graph.level(50).t == 50 and np.allclose(graph.level(50).upper, 2.0, atol=1e-4)
    assert graph.leveled_off_at is not None  # building on demand found the fixed point


def test_mutex_goal_atoms_reason():
    d = Domain("either")
    p_, q_ = d.predicate("p"), d.predicate("q")

    @d.action
    def to_p(a):
        a.causes(p_, ~q_)

    @d.action
    def to_q(a):
        a.causes(q_, ~p_)

    prob = d.problem("either")
    prob.goal(p_, q_)
    graph = build_graph(ground(prob.ir))
    assert graph.first_goal_level is None and "mutex" in graph.unsolvable_reason
    assert graph.leveled_off_at is not None and "levelled off" in graph.unsolvable_reason


# --------------------------------------------------------------------------- inspection


def test_summary_and_plot(tmp_path):
    from gtpmip.examples.warehouse.tasks import serve

    graph = build_graph(ground(serve().ir))
    text = graph.summary()
    assert "first goal level" in text and text.count("\n|") >= len(graph.levels) + 1
    out = tmp_path / "serve.png"
    graph.plot(str(out))
    assert out.stat().st_size > 5000 and out.read_bytes()[:4] == b"\x89PNG"
