"""The paper's warehouse tasks as DSL problems, from the same figures as its HPD files.

A letter is a union of segments; each segment is a conjunction of rows
``lo <= a . g <= hi`` on the placement point ``g`` of ``place``.  Boxes must
end at least ``bdelta`` apart (infinity norm, see :class:`gtpmip.dsl.ir.Separation`).
"""

from __future__ import annotations

import numpy as np

from gtpmip.dsl import any_of, between, delta, sum_squares

from .domain import Warehouse, warehouse

Row = tuple[float, tuple[float, float], float]

# Initial box positions of the authors' task files, b1 first (task 3 uses the first 9).
BOXES_TASK3 = [(-1.0, -7.0), (-5.5, -2.0), (-8.0, -4.0), (-1.0, -6.0), (-1.5, -5.0), (-2.0, -7.0),
               (-1.0, -4.0), (-0.5, -1.0), (-1.0, -5.0)]
X, Y = (1.0, 0.0), (0.0, 1.0)


def _bar(x: tuple[float, float], y: tuple[float, float]) -> list[Row]:
    """An axis-aligned segment (or rectangle) ``x[0] <= gx <= x[1]``, ``y[0] <= gy <= y[1]``."""
    return [(x[0], X, x[1]), (y[0], Y, y[1])]


# The letters of the paper's tasks 1-5 (HPD ``:external_constraints``), one list of rows per segment.
LETTER_U = [_bar((0, 0), (0, 4)), _bar((0, 4), (0, 0)), _bar((4, 4), (0, 4))]
LETTER_M = [_bar((0, 0), (0, 5)), _bar((6, 6), (0, 5)),
            [(4.5, (1.6, 1.0), 5.0), (0.0, X, 3.0), (0.0, Y, 4.0)],
            [(-5.0, (-1.6, 1.0), -4.5), (3.0, X, 6.0), (0.0, Y, 4.0)]]
LETTER_I = [_bar((3, 3), (0, 5))]
LETTER_C = [_bar((0, 0), (0, 4)), _bar((0, 3), (4, 4)), _bar((0, 3), (0, 0))]
LETTER_H = [_bar((0, 0), (0, 5)), _bar((0, 3), (3, 3)), _bar((3, 3), (0, 5))]


def paper_boxes(n: int) -> list[tuple[float, float]]:
    """The authors' initial box positions: b1..b9 as in task 3, b10 at b1's spot, then repeating."""
    cycle = BOXES_TASK3 + [BOXES_TASK3[0]]
    return [cycle[i % len(cycle)] for i in range(n)]


def slots(letter: list[list[Row]], n: int, bdelta: float) -> list[tuple[float, float]]:
    """``n`` placement points on the letter, segment by segment, at least ``bdelta`` apart (inf-norm).

    The fixed-order baseline (the authors' setting) puts box i on slot i.  Each segment is walked
    along its long axis from one end, keeping points that satisfy its rows and are ``bdelta`` from
    every point kept so far.
    """
    out: list[np.ndarray] = []
    for rows in letter:
        a, b = _ends(rows)
        length = np.abs(b - a).max()
        for s in np.arange(0.0, 1.0 + 1e-9, bdelta / length) if length > 0 else [0.0]:
            p = np.round(a + s * (b - a), 9)
            if _inside(rows, p) and all(np.abs(p - q).max() >= bdelta - 1e-9 for q in out):
                out.append(p)
    if len(out) < n:
        raise ValueError(f"the letter has room for {len(out)} boxes {bdelta} apart, not {n}")
    return [(float(p[0]), float(p[1])) for p in out[:n]]


def _inside(rows: list[Row], p: np.ndarray) -> bool:
    return all(lo - 1e-9 <= ax * p[0] + ay * p[1] <= hi + 1e-9 for lo, (ax, ay), hi in rows)


def _ends(rows: list[Row]) -> tuple[np.ndarray, np.ndarray]:
    """The two ends of a segment's centre line: the mid-points of its polygon's two short sides."""
    lines = [(np.array(a, float), v) for lo, a, hi in rows for v in (lo, hi)]
    corners = []
    for i in range(len(lines)):
        for j in range(i + 1, len(lines)):
            A = np.array([lines[i][0], lines[j][0]])
            if abs(np.linalg.det(A)) > 1e-12:
                p = np.linalg.solve(A, [lines[i][1], lines[j][1]])
                if _inside(rows, p):
                    corners.append(p)
    pts = np.unique(np.round(corners, 9), axis=0)
    centre = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - centre) if len(pts) > 1 else (None, None, np.eye(2))
    axis = vt[0]
    proj = (pts - centre) @ axis
    lo_end = pts[proj <= proj.min() + 1e-9].mean(axis=0)
    hi_end = pts[proj >= proj.max() - 1e-9].mean(axis=0)
    return lo_end, hi_end


def segment(g, rows: list[Row]) -> list:
    """The constraints of one segment on the 2-vector ``g``."""
    out = []
    for lo, (ax, ay), hi in rows:
        out.extend(between(lo, ax * g[0] + ay * g[1], hi))
    return out


def letter_task(name: str, boxes: list[tuple[float, float]], letter: list[list[Row]],
                start=(0.1, 0.1), goal=(1.0, 6.0), bdelta: float = 0.5, wh: Warehouse | None = None,
                fixed_slots: bool = False):
    """A letter-building problem: every box laid on the letter, robot at ``goal``, least squared steps.

    ``fixed_slots``: box i must end on :func:`slots` point i (with ``solve(order="fixed")``, the
    authors' setting, the baseline the free problem is compared with).
    """
    wh = wh or warehouse()
    p = wh.domain.problem(name)
    names = p.objects(wh.Box, *[f"b{i + 1}" for i in range(len(boxes))])
    p.init(wh.handempty, wh.robot == list(start), *[wh.pose[b] == list(xy) for b, xy in zip(names, boxes)])
    p.goal(wh.handempty, *[wh.laid(b) for b in names], wh.robot == list(goal))
    if fixed_slots:
        p.goal(*[wh.pose[b] == list(xy) for b, xy in zip(names, slots(letter, len(names), bdelta))])
    p.when(wh.place, any_of(*[segment(wh.place.g, rows) for rows in letter]))
    p.separate(wh.pose, names, bdelta)
    p.minimize(sum_squares(delta(wh.robot)))
    return p


# The paper's five tasks: (HPD problem name, letter, boxes, bdelta).
PAPER_TASKS = {1: ("build_u", LETTER_U, 19, 0.5), 2: ("build_m", LETTER_M, 30, 0.5), 3: ("build_i", LETTER_I, 9, 0.5),
               4: ("build_c", LETTER_C, 19, 0.5), 5: ("build_h", LETTER_H, 19, 0.6)}


def paper_task(number: int, boxes: int | None = None, fixed_slots: bool = False):
    """Task 1-5 of the paper (U, M, I, C, H), optionally with only the first ``boxes`` boxes."""
    name, letter, n, bdelta = PAPER_TASKS[number]
    n = n if boxes is None else boxes
    return letter_task(name if n == PAPER_TASKS[number][2] else f"{name}_{n}", paper_boxes(n), letter,
                       bdelta=bdelta, fixed_slots=fixed_slots)


def task3():
    """The letter I with 9 boxes (the paper's task 3, ``build_i``)."""
    return paper_task(3)


def serve():
    """The paper's ``serve`` task: two items to fixed places on a table, robot back at the origin."""
    wh = warehouse("real", laid="stocked")
    p = wh.domain.problem("serve")
    b1, b2 = p.objects(wh.Box, "b1", "b2")
    p.init(wh.handempty, wh.robot == [0.1, 0.1], wh.pose[b1] == [1.3, 0.6], wh.pose[b2] == [1.1, 0.6])
    p.goal(wh.handempty, wh.laid(b1), wh.laid(b2), wh.robot == [0.0, 0.0],
           wh.pose[b1] == [2.0, -0.2], wh.pose[b2] == [2.0, -0.4])
    p.separate(wh.pose, [b1, b2], 0.05)
    p.minimize(sum_squares(delta(wh.robot)))
    return p


def two_boxes():
    """A small two-box problem: both boxes onto one segment, the robot back home."""
    segment_x2: list[list[Row]] = [[(2.0, (1.0, 0.0), 2.0), (0.0, (0.0, 1.0), 2.0)]]
    return letter_task("two_boxes", [(1.0, 1.0), (-0.5, 1.5)], segment_x2, start=(0.0, 0.0), goal=(0.0, 0.0))
