"""Seeded random small problems for property tests (graph soundness, polish vs. brute force).

Both generators return a :class:`gtpmip.dsl.Problem` (``.ir`` is the
:class:`gtpmip.dsl.ir.ProblemIR` that grounding takes), the same seed always giving
the same problem.  They are sized for exhaustive checks: a brute force over
horizons up to 6 (``tests.brute``) finishes in about a second.

- :func:`random_hybrid`: the warehouse in miniature.  A 2-D robot, one or two
  boxes; ``move`` / ``move_holding`` with a random velocity bound per axis;
  ``pick`` with a disc guard of random radius; ``place`` with a placement
  point ``g`` that must lie in a random union of 1-3 regions (axis-aligned
  boxes or line segments, a task constraint conditioned on ``place``);
  optionally extra linear guards (a workspace box on moves, a half-plane on
  ``pick``), a goal position for the robot, and a separation between boxes.
  Objective: ``sum_squares(delta(robot))``.
- :func:`random_symbolic`: pure STRIPS over 4-7 nullary fluents and 3-6
  actions with random preconditions (positive and negative), adds and
  deletes, the first few passing a token along a chain of atoms so that some
  plans are long.  The goal is usually a state at the largest breadth-first
  depth within 6 steps (all its atoms, or some of the changed ones: a plan of
  length <= 6 exists; shortest lengths 0-6 occur) and sometimes drawn at
  random (possibly unsolvable).  Objective: the number of actions.
- :func:`corner`: a point from (0, 0) to a ``finish`` within 0.5 of (2, 2), with
  the motions the caller defines.
"""

from __future__ import annotations

import numpy as np

from gtpmip.dsl import Domain, Problem, any_of, between, delta, sum_squares
from gtpmip.hfg.ground import ground
from gtpmip.solve.model.compress import analyse


def random_hybrid(seed: int) -> Problem:
    """A small random pick-and-place problem (see the module docstring)."""
    rng = np.random.default_rng(seed)
    d = Domain(f"hybrid_{seed}")
    Box = d.type("box")
    handempty = d.predicate("handempty")
    holding = d.predicate("holding", Box)
    placed = d.predicate("placed", Box)
    robot = d.variable("robot", shape=2)
    pose = d.variable("pose", Box, shape=2)

    vmax = np.round(rng.uniform(0.6, 1.5, size=2), 2)
    reach = round(float(rng.uniform(0.3, 0.7)), 2)
    workspace = round(float(rng.uniform(2.5, 4.0)), 2) if rng.random() < 0.4 else None
    approach = None
    if rng.random() < 0.3:
        ang = rng.uniform(0, 2 * np.pi)
        approach = (round(float(np.cos(ang)), 3), round(float(np.sin(ang)), 3))

    @d.action
    def pick(a, b: Box):
        a.requires(handempty, sum_squares(robot - pose[b]) <= reach ** 2)
        if approach is not None:  # approach the box from one side only
            a.requires(approach[0] * (robot[0] - pose[b][0]) + approach[1] * (robot[1] - pose[b][1]) <= 0.1)
        a.causes(holding(b), ~handempty, ~placed(b))
        a.sets(pose[b], robot)

    @d.action
    def place(a, b: Box):
        g = a.control("g", shape=2)
        a.requires(holding(b), sum_squares(robot - g) <= reach ** 2)
        a.causes(handempty, placed(b), ~holding(b))
        a.sets(pose[b], g)

    @d.action
    def move(a):
        v = a.control("v", shape=2, lower=-vmax, upper=vmax)
        a.requires(handempty)
        if workspace is not None:
            a.requires(between(-workspace, robot + v, workspace))
        a.sets(robot, robot + v)

    @d.action
    def move_holding(a, b: Box):
        v = a.control("v", shape=2, lower=-vmax, upper=vmax)
        a.requires(holding(b))
        if workspace is not None:
            a.requires(between(-workspace, robot + v, workspace))
        a.sets(robot, robot + v)
        a.sets(pose[b], robot + v)

    p = d.problem(f"hybrid_{seed}")
    n_boxes = 1 if rng.random() < 0.6 else 2
    boxes = p.objects(Box, *[f"b{i + 1}" for i in range(n_boxes)])
    start = np.array(_point(rng, 1.0))
    p.init(handempty, robot == list(start))
    spread = 2.0 if n_boxes == 1 else 1.2  # two boxes take 4 of the 6 steps: keep them close
    for b in boxes:
        ang, r = rng.uniform(0, 2 * np.pi), rng.uniform(0.3, spread)
        p.init(pose[b] == _round([start[0] + r * np.cos(ang), start[1] + r * np.sin(ang)]))
    p.goal(handempty, *[placed(b) for b in boxes])
    if rng.random() < 0.5:
        p.goal(robot == _round(start + rng.uniform(-spread, spread, size=2)))
    n_regions = int(rng.integers(1, 4 if n_boxes == 1 else 3))
    p.when(place, any_of(*[_region(rng, place.g, start + rng.uniform(-spread, spread, size=2))
                           for _ in range(n_regions)]))
    if n_boxes > 1:
        p.separate(pose, boxes, round(float(rng.uniform(0.2, 0.6)), 2))
    p.minimize(sum_squares(delta(robot)))
    return p


def compressible_seeds(count: int) -> list[int]:
    """The first ``count`` seeds (of 40) whose :func:`random_hybrid` problem has compressible motion:
    the problems on which the compressed encoding is compared with the unit-step one."""
    return [s for s in range(40) if analyse(ground(random_hybrid(s).ir))[0] is not None][:count]


def _round(v) -> list[float]:
    return [round(float(e), 3) for e in v]


def _point(rng: np.random.Generator, radius: float) -> list[float]:
    return _round(rng.uniform(-radius, radius, size=2))


def _region(rng: np.random.Generator, g, centre: np.ndarray) -> list:
    """An axis-aligned box or a line segment around ``centre`` for the placement point ``g``."""
    if rng.random() < 0.5:
        half = rng.uniform(0.1, 0.6, size=2)
        return list(between(_round(centre - half), g, _round(centre + half)))
    ang = rng.uniform(0, np.pi)
    u = np.array([np.cos(ang), np.sin(ang)])
    normal = _round([-u[1], u[0]])
    length = round(float(rng.uniform(0.3, 1.5)), 3)
    p0 = _round(centre - u * (length / 2))
    u = _round(u)
    along = u[0] * (g[0] - p0[0]) + u[1] * (g[1] - p0[1])
    across = normal[0] * (g[0] - p0[0]) + normal[1] * (g[1] - p0[1])
    return [across == 0.0, *between(0.0, along, length)]


def random_symbolic(seed: int) -> Problem:
    """A small random STRIPS problem over nullary fluents (see the module docstring)."""
    rng = np.random.default_rng(seed)
    d = Domain(f"strips_{seed}")
    n_atoms = int(rng.integers(4, 8))
    preds = [d.predicate(f"p{i}") for i in range(n_atoms)]
    specs: list[tuple[frozenset, frozenset, frozenset, frozenset]] = []
    # the first actions pass a token along a chain of atoms (a_k needs c_k, deletes it, adds
    # c_{k+1}), so that some plans are long; every action has random side conditions and effects
    chain = [int(i) for i in rng.permutation(n_atoms)]
    n_actions = int(rng.integers(3, 7))
    n_chain = min(n_actions, n_atoms - 1, int(rng.integers(1, 7)))
    for k in range(n_actions):
        others = [int(i) for i in rng.permutation(n_atoms)]
        pos, neg, add, dele = set(others[:int(rng.integers(0, 2))]), set(), set(), set()
        if rng.random() < 0.4:
            neg.add(others[-1])
        add.update(others[2:2 + int(rng.integers(1, 3))])
        dele.update(others[4:4 + int(rng.integers(0, 2))])
        if k < n_chain:
            pos.add(chain[k])
            dele.add(chain[k])
            add.add(chain[k + 1])
        neg -= pos
        dele -= add
        specs.append((frozenset(pos), frozenset(neg), frozenset(add), frozenset(dele)))
        _strips_action(d, f"a{k}", [preds[i] for i in sorted(pos)], [preds[i] for i in sorted(neg)],
                       [preds[i] for i in sorted(add)], [preds[i] for i in sorted(dele)])

    # the first action is applicable initially; the other atoms are random
    init = frozenset((set(int(i) for i in np.flatnonzero(rng.random(n_atoms) < 0.3)) | specs[0][0]) - specs[0][1])
    p = d.problem(f"strips_{seed}")
    p.init(*[preds[i] for i in sorted(init)])
    depth = _depths(init, specs, 6)
    deep = [s for s, k in depth.items() if k == max(depth.values())]
    if rng.random() < 0.15 or len(depth) == 1:  # a random goal: possibly unsolvable
        goal = rng.choice(n_atoms, size=int(rng.integers(1, 4)), replace=False)
        goal_true, goal_false = {int(i) for i in goal}, set()
    else:  # a state at the largest depth within 6 steps, given in full or in part
        target = deep[int(rng.integers(len(deep)))]
        changed = sorted(target ^ init)
        keep = range(n_atoms) if rng.random() < 0.7 else changed[:max(1, len(changed) // 2)]
        goal_true = {i for i in keep if i in target}
        goal_false = {i for i in keep if i not in target}
    p.goal(*[preds[i] for i in sorted(goal_true)], *[~preds[i] for i in sorted(goal_false)])
    return p


def _depths(init: frozenset, specs, limit: int) -> dict[frozenset, int]:
    """Breadth-first depth of every state reachable from ``init`` in at most ``limit`` steps."""
    depth = {init: 0}
    frontier = [init]
    for k in range(1, limit + 1):
        nxt = []
        for state in frontier:
            for pos, neg, add, dele in specs:
                if pos <= state and not neg & state:
                    new = (state - dele) | add
                    if new not in depth:
                        depth[new] = k
                        nxt.append(new)
        frontier = nxt
    return depth


def _strips_action(d: Domain, name: str, pos, neg, add, dele) -> None:
    """Declare one nullary STRIPS action (the DSL names an action after its function)."""
    def body(a):
        a.requires(*pos, *[~q for q in neg])
        a.causes(*add, *[~q for q in dele])

    body.__name__ = name
    d.action(body)


def corner(motions) -> Problem:
    """A point ``x`` from (0, 0) must ``finish`` within 0.5 of (2, 2), least squared steps; its motions
    come from ``motions(domain, x, ready)`` (one 2-D move, or one per axis)."""
    d = Domain("corner")
    x = d.variable("x", shape=2)
    ready, done = d.predicate("ready"), d.predicate("done")
    motions(d, x, ready)

    @d.action
    def finish(a):
        a.requires(ready, sum_squares(x - [2.0, 2.0]) <= 0.25)
        a.causes(done, ~ready)

    p = d.problem("corner")
    p.init(ready, x == [0.0, 0.0])
    p.goal(done)
    p.minimize(sum_squares(delta(x)))
    return p
