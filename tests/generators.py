"""Seeded random small problems for property tests (graph soundness, polish vs. brute force).

Both generators return a :class:`dsl.Problem` (``.ir`` is the
:class:`dsl.ir.ProblemIR` that grounding takes), the same seed always giving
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
  deletes; the goal is usually taken from a random walk of length <= 6 (so a
  plan of length <= 6 exists) and sometimes drawn at random (possibly
  unsolvable).  Objective: the number of actions.
"""

from __future__ import annotations

import numpy as np

from dsl import Domain, Problem, any_of, between, delta, sum_squares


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
    specs = []
    for k in range(int(rng.integers(3, 7))):
        atoms = rng.permutation(n_atoms)
        n_pos, n_neg = int(rng.integers(0, 3)), int(rng.integers(0, 2))
        pos, neg = atoms[:n_pos], atoms[n_pos:n_pos + n_neg]
        rest = rng.permutation(n_atoms)
        n_add, n_del = int(rng.integers(1, 3)), int(rng.integers(0, 3))
        add, dele = rest[:n_add], rest[n_add:n_add + n_del]
        specs.append((pos, neg, add, dele))
        _strips_action(d, f"a{k}", [preds[i] for i in pos], [preds[i] for i in neg],
                       [preds[i] for i in add], [preds[i] for i in dele])

    init = {int(i) for i in np.flatnonzero(rng.random(n_atoms) < 0.4)}
    p = d.problem(f"strips_{seed}")
    p.init(*[preds[i] for i in sorted(init)])
    if rng.random() < 0.2:  # a random goal: possibly unsolvable
        goal_true = {int(i) for i in rng.choice(n_atoms, size=int(rng.integers(1, 3)), replace=False)}
        goal_false: set[int] = set()
    else:
        state = set(init)
        for _ in range(int(rng.integers(1, 7))):
            usable = [s for s in specs if set(s[0]) <= state and not set(s[1]) & state]
            if not usable:
                break
            pos, neg, add, dele = usable[int(rng.integers(len(usable)))]
            state = (state - set(int(i) for i in dele)) | set(int(i) for i in add)
        changed_true = sorted(state - init) or sorted(state)
        changed_false = sorted(init - state)
        goal_true = set(changed_true[:int(rng.integers(1, 3))]) if changed_true else set()
        goal_false = set(changed_false[:int(rng.integers(0, 2))])
        if not goal_true and not goal_false:
            goal_false = set(range(n_atoms)) - state
    p.goal(*[preds[i] for i in sorted(goal_true)], *[~preds[i] for i in sorted(goal_false)])
    return p


def _strips_action(d: Domain, name: str, pos, neg, add, dele) -> None:
    """Declare one nullary STRIPS action (the DSL names an action after its function)."""
    def body(a):
        a.requires(*pos, *[~q for q in neg])
        a.causes(*add, *[~q for q in dele if q not in add])

    body.__name__ = name
    d.action(body)
